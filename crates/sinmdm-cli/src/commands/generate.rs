//! `sinmdm generate`: model file → N new motions → BVH (source layout) or glTF, plus a JSON
//! sidecar with the seed, model and parameters.

use crate::args::{Format, GenerateArgs, SamplerArg};
use crate::commands::{convert::output_format, device_of};
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use sinmdm::model::sampler::SamplerKind;
use sinmdm::motion::gltf::{self, ExportClip, ExportOptions};
use sinmdm::motion::{Clip, bvh};
use sinmdm::{GenerateOptions, Generator};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Respaced ancestral steps when `--sampler ddpm` comes without `--steps`
/// (`bench/results/sampling_curve.md`).
pub const DEFAULT_DDPM_STEPS: usize = 100;

/// Steps of `--sampler ddim` without `--steps`. `--sampler dpm2m-sde` (the default) without
/// `--steps` is the library's [`SamplerKind::FAST`].
pub const DEFAULT_DDIM_STEPS: usize = 50;

/// The sampler the flags ask for.
pub fn sampler_of(kind: SamplerArg, steps: Option<usize>) -> Result<SamplerKind> {
    Ok(match (kind, steps) {
        (SamplerArg::Ddpm, Some(1000)) => SamplerKind::Ddpm,
        (SamplerArg::Ddpm, k) => SamplerKind::RespacedDdpm {
            steps: k.unwrap_or(DEFAULT_DDPM_STEPS),
        },
        (SamplerArg::Ddim, k) => SamplerKind::Ddim {
            steps: k.unwrap_or(DEFAULT_DDIM_STEPS),
        },
        (SamplerArg::Dpm2mSde, None) => SamplerKind::FAST,
        (SamplerArg::Dpm2mSde, Some(steps)) => SamplerKind::Dpm2mSde { steps },
    })
}

/// `out.bvh` → `out_03.bvh` for member `i` of a set (`out` → `out_03`).
pub fn numbered(path: &Path, i: usize) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match path.extension() {
        Some(ext) => path.with_file_name(format!("{stem}_{i:02}.{}", ext.to_string_lossy())),
        None => path.with_file_name(format!("{stem}_{i:02}")),
    }
}

/// Writes clips as BVH files (numbered when several) or one glTF scene; returns the paths.
pub fn write_clips(
    generator: &Generator,
    clips: &[Clip],
    output: &Path,
    format: Format,
) -> Result<Vec<PathBuf>> {
    if let Some(dir) = output.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    match format {
        Format::Bvh => {
            let mut paths = vec![];
            for (i, clip) in clips.iter().enumerate() {
                let path = if clips.len() == 1 {
                    output.to_path_buf()
                } else {
                    numbered(output, i)
                };
                let motion = generator.to_motion(clip)?;
                bvh::write_file(&motion, &path)?;
                paths.push(path);
            }
            Ok(paths)
        }
        Format::Glb | Format::Gltf => {
            let names: Vec<String> = (0..clips.len()).map(|i| format!("sample_{i:02}")).collect();
            let export: Vec<ExportClip> = clips
                .iter()
                .zip(&names)
                .map(|(c, n)| ExportClip {
                    clip: c,
                    name: n.clone(),
                    root_offset: Default::default(),
                })
                .collect();
            let opts = ExportOptions::default();
            if format == Format::Glb {
                gltf::write_glb(output, &export, &opts)?;
            } else {
                gltf::write_gltf(output, &export, &opts)?;
            }
            Ok(vec![output.to_path_buf()])
        }
    }
}

/// Writes `<output>.json` atomically.
pub fn write_sidecar(output: &Path, value: &serde_json::Value) -> Result<()> {
    let mut name = output.as_os_str().to_owned();
    name.push(".json");
    let path = PathBuf::from(name);
    let mut tmp = path.clone().into_os_string();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, serde_json::to_string_pretty(value)? + "\n")
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Runs `sinmdm generate`.
pub fn run(args: GenerateArgs) -> Result<()> {
    let format = output_format(&args.output, args.format)?;
    let device = device_of(args.device)?;
    let mut generator = Generator::load(&args.model, &device)
        .with_context(|| format!("loading {}", args.model.display()))?;
    generator.set_project(!args.no_project);
    let fps = generator.fps();
    let frames = match (args.seconds, args.frames) {
        (Some(s), _) => {
            if !(s.is_finite() && s > 0.0) {
                bail!("--seconds: expected a positive duration, found {s}");
            }
            (s * fps).floor() as usize
        }
        (None, Some(f)) => f,
        (None, None) => generator.meta().frames,
    };
    if frames == 0 {
        bail!("the requested length is 0 frames at {fps} fps");
    }
    if args.count == 0 {
        bail!("--count: expected at least 1");
    }
    let sampler = sampler_of(args.sampler, args.steps)?;
    let opts = GenerateOptions {
        sampler,
        ..GenerateOptions::new(frames, args.count, args.seed)
    };
    let started = Instant::now();
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("sampling {bar:30} {pos}/{len} steps [{elapsed_precise}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let clips = generator.generate_with_progress(&opts, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let sample_s = started.elapsed().as_secs_f64();
    let paths = write_clips(&generator, &clips, &args.output, format)?;
    write_sidecar(
        &args.output,
        &serde_json::json!({
            "command": "generate",
            "model": args.model.display().to_string(),
            "seed": args.seed,
            "count": args.count,
            "frames": frames,
            "fps": fps,
            "sampler": format!("{sampler:?}"),
            "outputs": paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "sampling_seconds": sample_s,
        }),
    )?;
    if args.preview {
        let preview = crate::commands::render::write_preview(&args.output, &clips)?;
        note!("preview: {}", preview.display());
    }
    note!(
        "wrote {} motion(s) of {frames} frames at {} fps ({:.2} s each) in {:.2} s: {}",
        clips.len(),
        // 30.00012 (a 120.0005 fps capture decimated by 4) reads as 30.
        (fps * 1000.0).round() / 1000.0,
        frames as f64 / fps,
        sample_s,
        paths
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_keeps_the_extension_or_adds_none() {
        assert_eq!(
            numbered(Path::new("out/walk.bvh"), 3),
            Path::new("out/walk_03.bvh")
        );
        assert_eq!(
            numbered(Path::new("out/walk"), 12),
            Path::new("out/walk_12")
        );
    }
}
