//! What the application commands (`crowd`, `inbetween`, `expand`, `compose`, `harmonize`)
//! share: loading the model and a reference clip for it, a sampling progress bar, writing the
//! results with their JSON sidecar, and the summary line.
//!
//! A reference is read with the command's `ClipArgs`, except that the settings left on `auto`
//! (unit scale, up axis, joint translation mode) default to what the model's training clip used:
//! a reference on the same skeleton is normally in the same units and axes, and auto-detection on
//! a short or unusual clip could decide differently.

use crate::args::{ClipArgs, Format, SampleArgs};
use crate::clip;
use crate::commands::generate::{sampler_of, write_clips, write_sidecar};
use crate::commands::{convert::output_format, device_of};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use sinmdm::Generator;
use sinmdm::apps::{Reference, Sampling};
use sinmdm::motion::Clip;
use sinmdm_motion::TranslationMode;
use std::path::{Path, PathBuf};

/// A loaded model with the sampling settings of the command line.
pub struct Session {
    /// The model.
    pub generator: Generator,
    /// The output format.
    pub format: Format,
    /// Seed and sampler (count 1; commands set their own).
    pub sampling: Sampling,
}

/// Loads the model and resolves `--format`, `--sampler`, `--steps`, `--seed`, `--device`.
pub fn open(model: &Path, output: &Path, args: &SampleArgs) -> Result<Session> {
    let format = output_format(output, args.format)?;
    let sampler = sampler_of(args.sampler, args.steps)?;
    let device = device_of(args.device)?;
    let mut generator =
        Generator::load(model, &device).with_context(|| format!("loading {}", model.display()))?;
    generator.set_project(!args.no_project);
    Ok(Session {
        generator,
        format,
        sampling: Sampling {
            count: 1,
            seed: args.seed,
            sampler,
        },
    })
}

/// Reads `path` as a reference for the model (see the module header for the defaults).
pub fn load_reference(generator: &Generator, path: &Path, args: &ClipArgs) -> Result<Reference> {
    let conv = &generator.meta().conversion;
    let mut args = args.clone();
    if args.up_axis == "auto" {
        args.up_axis = conv.up_axis.name().to_string();
    }
    if args.unit_scale.is_none() {
        args.unit_scale = Some(conv.unit_scale);
    }
    if args.joint_translation == "auto" {
        args.joint_translation = match conv.translation_mode {
            TranslationMode::Absolute => "absolute",
            TranslationMode::Delta => "delta",
        }
        .to_string();
    }
    let loaded = clip::load(path, &args)?;
    for w in &loaded.warnings {
        note!("warning: {}: {w}", path.display());
    }
    let reference = Reference::new(generator.meta(), &loaded.clip)
        .with_context(|| format!("using {} as the reference", path.display()))?;
    if !reference.report.unrepresented_translations.is_empty() {
        let names: Vec<&str> = reference
            .report
            .unrepresented_translations
            .iter()
            .map(|&j| loaded.clip.skeleton.joint(j).name.as_str())
            .collect();
        note!(
            "warning: {} translates joint(s) {} that the model does not animate; they are held at \
             rest",
            path.display(),
            names.join(", ")
        );
    }
    note!(
        "reference {}: {} frames at {} fps → {} frames at the model's {} fps",
        path.display(),
        reference.source_frames,
        reference.source_fps,
        reference.frames(),
        generator.fps()
    );
    Ok(reference)
}

/// A progress bar for the sampling loop and the callback that drives it.
pub fn progress_bar() -> ProgressBar {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("sampling {bar:30} {pos}/{len} steps [{elapsed_precise}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// Writes `clips` in `format` and the sidecar `<output>.json` with `command`, the model, the
/// seed, the sampler, the outputs, the timing and `parameters`; prints a summary. Returns the
/// written paths.
pub fn finish(
    session: &Session,
    command: &str,
    model: &Path,
    clips: &[Clip],
    output: &Path,
    parameters: serde_json::Value,
    sampling_seconds: f64,
) -> Result<Vec<PathBuf>> {
    let paths = write_clips(&session.generator, clips, output, session.format)?;
    report(
        session,
        command,
        model,
        clips,
        output,
        &paths,
        parameters,
        sampling_seconds,
    )?;
    Ok(paths)
}

/// Writes the sidecar and prints the summary for outputs already written to `paths`.
#[allow(clippy::too_many_arguments)]
pub fn report(
    session: &Session,
    command: &str,
    model: &Path,
    clips: &[Clip],
    output: &Path,
    paths: &[PathBuf],
    parameters: serde_json::Value,
    sampling_seconds: f64,
) -> Result<()> {
    let fps = session.generator.fps();
    let frames = clips.first().map_or(0, |c| c.frame_count());
    write_sidecar(
        output,
        &serde_json::json!({
            "command": command,
            "model": model.display().to_string(),
            "seed": session.sampling.seed,
            "count": clips.len(),
            "frames": frames,
            "fps": fps,
            "sampler": format!("{:?}", session.sampling.sampler),
            "parameters": parameters,
            "outputs": paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "sampling_seconds": sampling_seconds,
        }),
    )?;
    note!(
        "{command}: wrote {} motion(s) of {frames} frames at the model's {fps} fps ({:.2} s each) \
         in {sampling_seconds:.2} s: {}",
        clips.len(),
        frames as f64 / fps,
        paths
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

/// Half-open model-frame ranges as JSON `[[start, end], …]`.
pub fn ranges_json(ranges: &[std::ops::Range<usize>]) -> serde_json::Value {
    serde_json::json!(ranges.iter().map(|r| [r.start, r.end]).collect::<Vec<_>>())
}

/// Joint names of indices, for sidecars and messages.
pub fn joint_names(generator: &Generator, joints: &[usize]) -> Vec<String> {
    let skeleton = &generator.meta().representation.skeleton;
    joints
        .iter()
        .map(|&j| skeleton.joint(j).name.clone())
        .collect()
}
