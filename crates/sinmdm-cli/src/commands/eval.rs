//! `sinmdm eval`: score motion against its training clip (METRICS.md §10, §14). Three inputs:
//! * `eval MODEL --gt CLIP.bvh`: the GT is re-read with the model's stored preprocessing
//!   (conversion, trim, frame rate, layout), S samples are drawn and scored raw;
//! * `eval --gt CLIP.bvh S1.bvh S2.bvh …`: BVH files written by anything, scored on the same
//!   footing: both go through one pipeline (the GT's units, axes and frame rate, the GT's
//!   layout and contact joints);
//! * `eval --features GT SAMPLES…`: raw `[T, D]` / `[S, T, D]` arrays (.npy or .safetensors).
//!
//! Output: a table of `mean ± std` per metric and the fidelity verdict, or with `--json` one
//! object keyed by metric name (`{mean, std, per_sample}`), plus `info`, `notes` and
//! `fidelity`.

pub(crate) mod feature_file;
pub(crate) mod npy;
pub(crate) mod scoring;

use crate::args::{ClipArgs, EvalArgs, ProtocolArg};
use crate::clip;
use crate::commands::convert::parse_fps;
use crate::commands::device_of;
use crate::commands::generate::sampler_of;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use scoring::ScoredMotion;
use sinmdm::model::sampler::SamplerKind;
use sinmdm::motion::bvh::{self, ReadOptions};
use sinmdm::motion::metrics::{
    EvalOptions, EvalReport, FidelityThresholds, FidelityVerdict, evaluate,
};
use sinmdm::motion::representation::{self, EncodeOptions, RepresentationMeta};
use sinmdm::motion::resample;
use sinmdm::motion::units::{self, Conversion, ConvertOptions, TrimStart};
use sinmdm::{GenerateOptions, Generator, features_from_model, source_hash};
use std::path::{Path, PathBuf};

/// Parses `--length`: `2x` (a multiple of the GT length), `N` frames or `S s` seconds.
pub(crate) fn parse_length(text: &str, gt_frames: usize, fps: f64) -> Result<usize> {
    let t = text.trim();
    let frames = if let Some(k) = t.strip_suffix('x') {
        let k: f64 = k
            .parse()
            .with_context(|| format!("--length: '{text}' is not a multiple like 2x"))?;
        (k * gt_frames as f64).round()
    } else if let Some(s) = t.strip_suffix('s') {
        let s: f64 = s
            .trim()
            .parse()
            .with_context(|| format!("--length: '{text}' is not a duration like 12s"))?;
        (s * fps).floor()
    } else {
        t.parse::<usize>().with_context(|| {
            format!("--length: expected 2x, a number of frames or 12s, found '{text}'")
        })? as f64
    };
    if !(frames.is_finite() && frames >= 1.0) {
        bail!("--length {text} gives {frames} frames");
    }
    Ok(frames as usize)
}

/// How a sample BVH is brought onto the reference's footing.
pub(crate) struct SampleReading<'a> {
    /// The GT's conversion (units, up axis, translation mode); samples are not trimmed.
    pub conversion: &'a Conversion,
    /// The frame rate everything is resampled to.
    pub target_fps: f64,
    /// Overrides each file's frame time (e.g. GenMM's `Frame Time: 1.0`).
    pub sample_fps: Option<f64>,
    /// The reference layout.
    pub meta: &'a RepresentationMeta,
}

/// The conversion options that repeat a stored conversion (trimming `trim` frames).
pub(crate) fn convert_options_of(conv: &Conversion, trim: usize) -> ConvertOptions {
    ConvertOptions {
        unit_scale: Some(conv.unit_scale),
        up_axis: Some(conv.up_axis),
        translation_mode: Some(conv.translation_mode),
        trim_start: if trim == 0 {
            TrimStart::None
        } else {
            TrimStart::Frames(trim)
        },
    }
}

/// Reads BVH samples (in parallel) as scored motions; `warn` receives each warning as it comes.
pub(crate) fn read_bvh_samples(
    paths: &[PathBuf],
    r: &SampleReading,
    warn: &(dyn Fn(String) + Sync),
) -> Result<Vec<ScoredMotion>> {
    paths
        .par_iter()
        .map(|path| {
            let (mut motion, _) = bvh::read_file(path, &ReadOptions::default())?;
            match r.sample_fps {
                Some(fps) if fps.is_finite() && fps > 0.0 => motion.frame_time = 1.0 / fps,
                Some(fps) => bail!("--sample-fps: expected a positive frame rate, found {fps}"),
                None if (motion.frame_time - 1.0).abs() < 1e-9 => warn(format!(
                    "{}: 'Frame Time: 1.0' (1 fps) is almost surely wrong (GenMM writes it); \
                     pass --sample-fps with the real rate",
                    path.display()
                )),
                None => {}
            }
            scoring::check_same_skeleton(
                &r.meta.skeleton,
                &motion.skeleton,
                &path.display().to_string(),
            )?;
            let (clip, _, conv_warnings) =
                units::to_clip(&motion, &convert_options_of(r.conversion, 0))
                    .with_context(|| format!("converting {}", path.display()))?;
            for w in conv_warnings {
                warn(format!("{}: {w}", path.display()));
            }
            let (clip, _) = resample::resample(&clip, r.target_fps)?;
            ScoredMotion::from_clip(&clip, r.meta)
                .with_context(|| format!("encoding {}", path.display()))
        })
        .collect()
}

/// The GT of a model: `gt` re-read with the model's own preprocessing. Warns when the file is
/// not the one the model was trained on.
pub(crate) fn model_gt(generator: &Generator, gt: &Path) -> Result<(ScoredMotion, Vec<String>)> {
    let meta = generator.meta();
    let bytes = std::fs::read(gt).with_context(|| format!("reading {}", gt.display()))?;
    let mut warnings = Vec::new();
    if let Some(hash) = &generator.model_file().source.hash
        && *hash != source_hash(&bytes)
    {
        warnings.push(format!(
            "{} is not the file the model was trained on (its hash differs)",
            gt.display()
        ));
    }
    let (motion, _) = bvh::read_file(gt, &ReadOptions::default())?;
    scoring::check_same_skeleton(
        &meta.representation.skeleton,
        &motion.skeleton,
        &gt.display().to_string(),
    )?;
    let opts = convert_options_of(&meta.conversion, meta.conversion.trimmed_frames);
    let (clip, _, _) =
        units::to_clip(&motion, &opts).with_context(|| format!("converting {}", gt.display()))?;
    let (clip, _) = resample::resample(&clip, meta.resample.target_fps)?;
    if clip.frame_count() != meta.frames {
        warnings.push(format!(
            "the GT has {} frames at the model rate, the training clip had {}",
            clip.frame_count(),
            meta.frames
        ));
    }
    Ok((
        ScoredMotion::from_clip(&clip, &meta.representation)?,
        warnings,
    ))
}

/// Draws `count` samples of `frames` frames and decodes their FK positions.
pub(crate) fn model_samples(
    generator: &Generator,
    frames: usize,
    count: usize,
    seed: u64,
    sampler: SamplerKind,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<ScoredMotion>> {
    let opts = GenerateOptions {
        sampler,
        ..GenerateOptions::new(frames, count, seed)
    };
    let batch = generator.sample_features(&opts, progress)?;
    let meta = &generator.meta().representation;
    batch
        .into_items()
        .par_iter()
        .map(|f| ScoredMotion::from_features(features_from_model(f)?, meta))
        .collect()
}

/// A BVH GT for file mode: read with the user's clip options, resampled, encoded.
pub(crate) struct BvhReference {
    /// How the GT file was converted (samples repeat it, untrimmed).
    pub conversion: Conversion,
    /// The frame rate of the scoring.
    pub target_fps: f64,
    /// The GT's layout.
    pub meta: RepresentationMeta,
    /// The GT motion.
    pub gt: ScoredMotion,
}

/// Reads a BVH GT; `fps = None` keeps its nominal rate.
pub(crate) fn bvh_reference(
    path: &Path,
    clip_args: &ClipArgs,
    fps: Option<f64>,
    contact_names: &[String],
    contact_speed: f64,
) -> Result<(BvhReference, Vec<String>)> {
    let loaded = clip::load(path, clip_args)?;
    let target_fps = fps.unwrap_or_else(|| resample::nominal_fps(loaded.clip.frame_time));
    let (clip, _) = resample::resample(&loaded.clip, target_fps)?;
    let enc = EncodeOptions {
        contact_joints: scoring::contact_joints(&clip, contact_names)?,
        contact_speed_mps: contact_speed,
        ..EncodeOptions::default()
    };
    let (features, meta) = representation::encode(&clip, &enc)?;
    let gt = ScoredMotion::from_features(features, &meta)?;
    Ok((
        BvhReference {
            conversion: loaded.conversion,
            target_fps,
            meta,
            gt,
        },
        loaded.warnings,
    ))
}

fn eval_model(
    args: &EvalArgs,
    model: &Path,
    gt_path: &Path,
    opts: &EvalOptions,
) -> Result<EvalReport> {
    let device = device_of(args.device)?;
    let mut generator =
        Generator::load(model, &device).with_context(|| format!("loading {}", model.display()))?;
    generator.set_project(!args.no_project);
    let (gt, warnings) = model_gt(&generator, gt_path)?;
    warnings.iter().for_each(|w| note!("warning: {w}"));
    let count = samples_of(args)?;
    let frames = parse_length(&args.length, gt.features.frames(), generator.fps())?;
    let sampler = sampler_of(args.sampler, args.steps)?;
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("sampling {bar:30} {pos}/{len} steps [{elapsed_precise}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let samples = model_samples(
        &generator,
        frames,
        count,
        args.seed,
        sampler,
        &mut |d, t| {
            bar.set_length(t as u64);
            bar.set_position(d as u64);
        },
    )?;
    bar.finish_and_clear();
    let meta = &generator.meta().representation;
    let mut report = scoring::score(&gt, &samples, meta, opts)?;
    report.set_info("sampler", format!("{sampler:?}"));
    report.set_info("project_x0", generator.projects());
    report.set_info(
        "sources",
        serde_json::json!({
            "model": model.display().to_string(),
            "gt": gt_path.display().to_string(),
        }),
    );
    Ok(report)
}

fn eval_files(args: &EvalArgs, gt_path: &Path, opts: &EvalOptions) -> Result<EvalReport> {
    let fps = parse_fps(&args.fps)?;
    let (reference, warnings) = bvh_reference(
        gt_path,
        &args.clip_args,
        fps,
        &args.contact_joints,
        args.contact_speed,
    )?;
    warnings
        .iter()
        .for_each(|w| note!("warning: {}: {w}", gt_path.display()));
    for p in &args.inputs {
        if !p.exists() {
            bail!("{}: no such file", p.display());
        }
    }
    let samples = read_bvh_samples(
        &args.inputs,
        &SampleReading {
            conversion: &reference.conversion,
            target_fps: reference.target_fps,
            sample_fps: args.sample_fps,
            meta: &reference.meta,
        },
        &|w| note!("warning: {w}"),
    )?;
    let mut report = scoring::score(&reference.gt, &samples, &reference.meta, opts)?;
    report.set_info(
        "sources",
        serde_json::json!({
            "gt": gt_path.display().to_string(),
            "samples": args.inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        }),
    );
    Ok(report)
}

fn eval_features(args: &EvalArgs, opts: &EvalOptions) -> Result<EvalReport> {
    let (gt_path, sample_paths) = args
        .features
        .split_first()
        .context("--features needs the GT file and at least one sample file")?;
    let key = args.key.as_deref();
    let mut gt = feature_file::read_motions(gt_path, key, args.drop_last)?;
    if gt.len() != 1 {
        bail!(
            "{}: the GT must be one motion [frames, channels], found {} motions",
            gt_path.display(),
            gt.len()
        );
    }
    let gt = gt.remove(0);
    let mut samples = Vec::new();
    for p in sample_paths {
        samples.extend(feature_file::read_motions(p, key, args.drop_last)?);
    }
    let opts = EvalOptions {
        contact_channels: args.contact_channels.clone(),
        ..opts.clone()
    };
    let mut report = evaluate(&gt, &samples, &opts).with_context(|| {
        format!(
            "scoring {} sample(s) against {}",
            samples.len(),
            gt_path.display()
        )
    })?;
    report.add_note("smoothness_diff and foot_skate left out: raw features carry no skeleton");
    report.set_info(
        "feature_slice",
        format!("[0, {}) of {}", gt.dim(), gt.dim() + args.drop_last),
    );
    report.set_info(
        "sources",
        serde_json::json!({
            "gt": gt_path.display().to_string(),
            "samples": sample_paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        }),
    );
    Ok(report)
}

fn samples_of(args: &EvalArgs) -> Result<usize> {
    let n = args.samples.unwrap_or(match args.protocol {
        ProtocolArg::Sinmdm => 20,
        ProtocolArg::Ganimator => 200,
    });
    if n == 0 {
        bail!("--samples: expected at least 1");
    }
    Ok(n)
}

/// The report with the fidelity verdict appended, serialized in the report's metric order.
#[derive(serde::Serialize)]
pub(crate) struct JsonReport<'a> {
    #[serde(flatten)]
    report: &'a EvalReport,
    fidelity: serde_json::Value,
}

impl<'a> JsonReport<'a> {
    /// The report and its verdict.
    pub(crate) fn new(report: &'a EvalReport, verdict: &FidelityVerdict) -> Self {
        let checks: Vec<serde_json::Value> = verdict
            .checks
            .iter()
            .map(|c| {
                serde_json::json!({
                    "metric": c.metric, "value": c.value, "rule": c.rule, "pass": c.pass,
                })
            })
            .collect();
        JsonReport {
            report,
            fidelity: serde_json::json!({ "pass": verdict.passed(), "checks": checks }),
        }
    }
}

/// Runs `sinmdm eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    if let Some(lag) = args.periodicity_max_lag
        && lag < 2
    {
        bail!("--periodicity-max-lag must be at least 2 frames, got {lag}");
    }
    let opts = EvalOptions {
        intra_seed: args.seed,
        periodicity_max_lag: args.periodicity_max_lag,
        ..EvalOptions::default()
    };
    let mut report = if !args.features.is_empty() {
        if !args.inputs.is_empty() {
            bail!("--features takes the GT and the sample files itself; drop the other inputs");
        }
        eval_features(&args, &opts)?
    } else {
        let Some(gt) = &args.gt else {
            bail!(
                "give the ground truth: `--gt CLIP.bvh` with a model or BVH samples, or `--features GT SAMPLES`"
            );
        };
        let is_bvh = |p: &PathBuf| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| e.eq_ignore_ascii_case("bvh"))
        };
        match &args.inputs[..] {
            [] => bail!(
                "give a model file or BVH sample files to score against {}",
                gt.display()
            ),
            [model] if !is_bvh(model) => eval_model(&args, model, gt, &opts)?,
            inputs if inputs.iter().all(is_bvh) => eval_files(&args, gt, &opts)?,
            _ => bail!("give either one model file or only .bvh sample files"),
        }
    };
    report.set_info(
        "protocol",
        match args.protocol {
            ProtocolArg::Sinmdm => "sinmdm",
            ProtocolArg::Ganimator => "ganimator",
        },
    );
    report.set_info("seed", args.seed);
    let verdict = FidelityVerdict::from_report(&report, &FidelityThresholds::default());
    let json = JsonReport::new(&report, &verdict);
    if let Some(out) = &args.output {
        std::fs::write(out, serde_json::to_string_pretty(&json)? + "\n")
            .with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&json)?);
    } else {
        print!("{}", report.render_table());
        if let Some(s) = report.get(sinmdm::motion::metrics::metric_names::SMOOTHNESS_DIFF) {
            println!(
                "smoothness_diff ×1e-5 (the paper's unit): {:.4} ± {:.4}",
                s.mean * 1e5,
                s.std * 1e5
            );
        }
        println!("{verdict}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengths() {
        assert_eq!(parse_length("2x", 131, 30.0).unwrap(), 262);
        assert_eq!(parse_length("1.5x", 100, 30.0).unwrap(), 150);
        assert_eq!(parse_length("300", 131, 30.0).unwrap(), 300);
        assert_eq!(parse_length("10s", 131, 30.0).unwrap(), 300);
        assert_eq!(parse_length("2.5 s", 131, 24.0).unwrap(), 60);
        assert!(parse_length("0", 131, 30.0).is_err());
        assert!(parse_length("twice", 131, 30.0).is_err());
    }
}
