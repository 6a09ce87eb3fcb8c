//! `sinmdm bench run MANIFEST`: for every clip × preset of a manifest, train (or reuse the model
//! cached under a hash of clip and recipe), sample, score with the same code as `sinmdm eval`,
//! score the clip's GenMM anchor samples on the same GT, and write `<out>/<name>.md`, `.csv`,
//! `.json` and `<name>_radar.png`.
//!
//! Measured per run: training wall time and steps (from the cache's sidecar when reused),
//! sampling wall time per second of generated motion, and the process's peak resident memory
//! (VmHWM, reset before each run). SinMDM samples are scored raw (their predicted contact
//! labels); GenMM's BVH files are re-encoded with the training layout and preprocessing.

mod manifest;
pub mod peak_memory;
mod radar;
mod tables;

use crate::args::{BenchRunArgs, ClipArgs};
use crate::clip;
use crate::commands::device_of;
use crate::commands::eval::scoring::{self, ScoredMotion};
use crate::commands::eval::{
    JsonReport, SampleReading, model_samples, parse_length, read_bvh_samples,
};
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use manifest::{ClipEntry, Manifest, PathResolver, PresetName, SamplerName};
use radar::{Axis, AxisKind};
use sinmdm::model::sampler::SamplerKind;
use sinmdm::model::train::{RunOutcome, TrainConfig, Trainer};
use sinmdm::motion::contacts;
use sinmdm::motion::metrics::{EvalOptions, metric_names as k};
use sinmdm::{Generator, MotionMeta, PrepareOptions, features_from_model, prepare, source_hash};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;
use tables::Row;

/// What the cache remembers about a training run besides the weights.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct CacheSidecar {
    train_s: f64,
    steps: usize,
    params: usize,
    /// Peak resident memory of the training run, MiB.
    #[serde(default)]
    peak_rss_mib: Option<f64>,
}

fn clip_args_of(e: &ClipEntry) -> ClipArgs {
    ClipArgs {
        up_axis: e.up_axis.clone(),
        unit_scale: e.unit_scale,
        trim_start: e.trim_start.clone(),
        joint_translation: e.joint_translation.clone(),
        strict: false,
    }
}

fn config_of(preset: PresetName, channels: usize, frames: usize) -> TrainConfig {
    match preset {
        PresetName::Tiny => TrainConfig::tiny(channels),
        PresetName::Fast => TrainConfig::fast_for_clip(channels, frames),
        PresetName::Paper => TrainConfig::paper(channels),
    }
}

fn sampler_of(m: &Manifest) -> SamplerKind {
    match (m.sampler, m.sampler_steps) {
        (SamplerName::Ddim, s) => SamplerKind::Ddim {
            steps: s.unwrap_or(crate::commands::generate::DEFAULT_DDIM_STEPS),
        },
        (SamplerName::Ddpm, None | Some(1000)) => SamplerKind::Ddpm,
        (SamplerName::Ddpm, Some(s)) => SamplerKind::RespacedDdpm { steps: s },
        (SamplerName::Dpm2mSde, None) => SamplerKind::FAST,
        (SamplerName::Dpm2mSde, Some(steps)) => SamplerKind::Dpm2mSde { steps },
    }
}

/// The cache key of a clip × recipe: everything that changes the trained weights (a time
/// budget too: it can end the run early; absent, the key is the one it was before budgets).
fn cache_key(
    clip_hash: &str,
    e: &ClipEntry,
    config: &TrainConfig,
    preset: PresetName,
    train_minutes: Option<f64>,
) -> String {
    let mut recipe = serde_json::json!({
        "v": 1,
        "clip": clip_hash,
        "fps": e.fps,
        "trim_start": e.trim_start,
        "unit_scale": e.unit_scale,
        "up_axis": e.up_axis,
        "joint_translation": e.joint_translation,
        "contact_joints": e.contact_joints,
        "contact_speed": e.contact_speed,
        "preset": preset.as_str(),
        "config": serde_json::to_value(config).unwrap_or_default(),
    });
    if let Some(t) = train_minutes {
        recipe["train_minutes"] = t.into();
    }
    source_hash(recipe.to_string().as_bytes())[..16].to_string()
}

/// Trains a model or reuses the cached one; returns its path and the training facts. A model
/// that a time budget stopped short is not reused: the next run tries the full steps again.
fn train_or_reuse(
    data: &sinmdm::TrainingData,
    config: TrainConfig,
    clip_hash: &str,
    model_path: &Path,
    reuse: bool,
    train_minutes: Option<f64>,
    device: &burn::prelude::Device,
) -> Result<(CacheSidecar, bool)> {
    let sidecar_path = model_path.with_extension("json");
    if reuse
        && model_path.exists()
        && let Ok(text) = std::fs::read_to_string(&sidecar_path)
        && let Ok(s) = serde_json::from_str::<CacheSidecar>(&text)
        && s.steps == config.steps
    {
        return Ok((s, true));
    }
    let params = config.unet.num_params();
    let steps = config.steps;
    let started = Instant::now();
    let mut trainer = Trainer::new(config, data.source(Some(clip_hash.to_string())), device)?;
    let bar = ProgressBar::new(steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "  training {bar:30} {pos}/{len} steps {msg} [{elapsed_precise}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let stop = AtomicBool::new(false);
    let deadline = train_minutes.and_then(|m| crate::commands::train::deadline_after(started, m));
    let outcome = trainer.run_until(&data.features, None, &stop, deadline, &mut |p| {
        bar.set_position(p.step as u64);
        bar.set_message(format!("loss {:.4}", p.loss));
    })?;
    bar.finish_and_clear();
    match outcome {
        RunOutcome::Finished => {}
        RunOutcome::OutOfTime if trainer.steps_done() > 0 => note!(
            "  train_minutes = {}: stopped at step {} of {steps}",
            train_minutes.unwrap_or_default(),
            trainer.steps_done()
        ),
        RunOutcome::OutOfTime => bail!(
            "train_minutes = {}: the time budget ended before the first training step",
            train_minutes.unwrap_or_default()
        ),
        RunOutcome::Stopped => bail!("training stopped early"),
    }
    let train_s = started.elapsed().as_secs_f64();
    trainer.save_model(model_path)?;
    let sidecar = CacheSidecar {
        train_s,
        steps: trainer.steps_done(),
        params,
        peak_rss_mib: peak_memory::peak_rss_mib(),
    };
    std::fs::write(
        &sidecar_path,
        serde_json::to_string_pretty(&sidecar)? + "\n",
    )
    .with_context(|| format!("writing {}", sidecar_path.display()))?;
    Ok((sidecar, false))
}

/// The GenMM anchor samples of a clip, scored against the same GT.
fn genmm_row(
    entry: &ClipEntry,
    folder: &Path,
    meta: &MotionMeta,
    gt: &ScoredMotion,
    opts: &EvalOptions,
    notes: &mut Vec<String>,
) -> Result<Option<Row>> {
    if !folder.is_dir() {
        notes.push(format!(
            "{}: GenMM anchors {} not found; skipped",
            entry.name,
            folder.display()
        ));
        return Ok(None);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(folder)
        .with_context(|| format!("listing {}", folder.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")))
        .collect();
    files.sort();
    if files.is_empty() {
        notes.push(format!(
            "{}: no .bvh in {}; skipped",
            entry.name,
            folder.display()
        ));
        return Ok(None);
    }
    peak_memory::reset_peak();
    let warnings = std::sync::Mutex::new(Vec::new());
    let samples = read_bvh_samples(
        &files,
        &SampleReading {
            conversion: &meta.conversion,
            target_fps: meta.resample.target_fps,
            sample_fps: entry.genmm_fps,
            meta: &meta.representation,
        },
        &|w| warnings.lock().unwrap_or_else(|e| e.into_inner()).push(w),
    )?;
    let warnings = warnings.into_inner().unwrap_or_else(|e| e.into_inner());
    // One line per kind of warning is enough for a table.
    if let Some(w) = warnings.first() {
        notes.push(format!(
            "{} GenMM: {} warning(s), e.g. {w}",
            entry.name,
            warnings.len()
        ));
    }
    let report = scoring::score(gt, &samples, &meta.representation, opts)
        .with_context(|| format!("scoring the GenMM samples of {}", entry.name))?;
    Ok(Some(Row {
        clip: entry.name.clone(),
        method: "genmm".into(),
        report,
        train_s: None,
        steps: None,
        params: None,
        cached: false,
        sample_s_per_motion_s: None,
        peak_rss_mib: peak_memory::peak_rss_mib(),
    }))
}

/// Runs one clip: every preset, then the anchors.
#[allow(clippy::too_many_arguments)]
fn run_clip(
    m: &Manifest,
    entry: &ClipEntry,
    paths: &PathResolver,
    cache_dir: &Path,
    reuse: bool,
    device: &burn::prelude::Device,
    rows: &mut Vec<Row>,
    notes: &mut Vec<String>,
) -> Result<()> {
    let clip_path = paths.resolve(&entry.path)?;
    if !clip_path.exists() {
        bail!("clip '{}': {} not found", entry.name, clip_path.display());
    }
    let bytes =
        std::fs::read(&clip_path).with_context(|| format!("reading {}", clip_path.display()))?;
    let clip_hash = source_hash(&bytes);
    let loaded = clip::load(&clip_path, &clip_args_of(entry))?;
    let contact_joints = if entry.contact_joints.is_empty() {
        None
    } else {
        Some(contacts::contact_joints_by_name(
            &loaded.motion.skeleton,
            &entry.contact_joints,
        )?)
    };
    let name = clip_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let data = prepare(
        &loaded.motion,
        &loaded.clip,
        &loaded.conversion,
        &name,
        &PrepareOptions {
            fps: Some(entry.fps),
            contact_joints,
            contact_speed_mps: entry.contact_speed,
            ..PrepareOptions::default()
        },
    )?;
    let meta = &data.meta;
    let gt =
        ScoredMotion::from_features(features_from_model(&data.features)?, &meta.representation)?;
    let frames = parse_length(&m.length, gt.features.frames(), meta.fps())?;
    let opts = EvalOptions {
        intra_seed: m.seed,
        ..EvalOptions::default()
    };
    let sampler = sampler_of(m);
    note!(
        "clip {}: {} frames at {} fps, {} channels; samples {} × {frames} frames",
        entry.name,
        gt.features.frames(),
        meta.resample.target_fps,
        gt.features.dim(),
        m.samples
    );
    for &preset in &m.presets {
        peak_memory::reset_peak();
        let mut config = config_of(preset, data.features.channels(), data.features.frames());
        if let Some(&s) = m.steps.get(&preset) {
            config.steps = s;
        }
        config.seed = m.train_seed;
        config.checkpoint_every = 0;
        let key = cache_key(&clip_hash, entry, &config, preset, m.train_minutes);
        let model_path = cache_dir.join(format!("{}-{}-{key}.model", entry.name, preset.as_str()));
        let (facts, cached) = train_or_reuse(
            &data,
            config,
            &clip_hash,
            &model_path,
            reuse,
            m.train_minutes,
            device,
        )?;
        let generator = Generator::load(&model_path, device)
            .with_context(|| format!("loading {}", model_path.display()))?;
        let started = Instant::now();
        let samples = model_samples(
            &generator,
            frames,
            m.samples,
            m.seed,
            sampler,
            &mut |_, _| {},
        )?;
        let sample_s = started.elapsed().as_secs_f64();
        let motion_s = (m.samples * frames) as f64 / meta.fps();
        let report = scoring::score(&gt, &samples, &meta.representation, &opts)
            .with_context(|| format!("scoring {} {}", entry.name, preset.as_str()))?;
        note!(
            "  {}: {} steps, train {:.1} s{}, sampling {:.3} s per motion second, coverage {:.1}, GD {:.3}",
            preset.as_str(),
            facts.steps,
            facts.train_s,
            if cached { " (cached)" } else { "" },
            sample_s / motion_s,
            report.get(k::COVERAGE).map_or(f64::NAN, |s| s.mean),
            report.get(k::GLOBAL_DIVERSITY).map_or(f64::NAN, |s| s.mean),
        );
        rows.push(Row {
            clip: entry.name.clone(),
            method: format!("sinmdm-{}", preset.as_str()),
            report,
            train_s: Some(facts.train_s),
            steps: Some(facts.steps),
            params: Some(facts.params),
            cached,
            sample_s_per_motion_s: Some(sample_s / motion_s),
            // A reused model still reports its training peak.
            peak_rss_mib: peak_memory::peak_rss_mib()
                .map(|p| p.max(facts.peak_rss_mib.unwrap_or(0.0))),
        });
    }
    if let Some(folder) = &entry.genmm {
        let folder = paths.resolve(folder)?;
        if let Some(row) = genmm_row(entry, &folder, meta, &gt, &opts, notes)? {
            rows.push(row);
        }
    }
    Ok(())
}

/// The radar axes over the averaged methods. Ratio axes (1 is ideal) average the per-clip
/// scores `min(v, 1/v)`, so that 0.1 on one clip and 2.8 on another do not average to "ideal".
fn radar_axes(rows: &[Row], avgs: &[tables::Average]) -> Vec<Axis> {
    let spec: [(&str, &str, AxisKind); 12] = [
        ("coverage", k::COVERAGE, AxisKind::Higher(Some(100.0))),
        ("global div.", k::GLOBAL_DIVERSITY, AxisKind::Higher(None)),
        ("local div.", k::LOCAL_DIVERSITY, AxisKind::Higher(None)),
        ("inter div.", k::INTER_DIVERSITY, AxisKind::Higher(None)),
        (
            "intra div. diff ↓",
            k::INTRA_DIVERSITY_DIFF,
            AxisKind::Lower,
        ),
        ("smoothness ↓", k::SMOOTHNESS_DIFF, AxisKind::Lower),
        ("foot skate ↓", k::FOOT_SKATE, AxisKind::Lower),
        ("nearest frame ↓", k::NEAREST_FRAME, AxisKind::Lower),
        (
            "scaled coverage",
            k::SCALED_COVERAGE,
            AxisKind::Higher(Some(100.0)),
        ),
        ("periodicity", k::PERIODICITY, AxisKind::Higher(Some(1.0))),
        ("range ratio ≈1", k::RANGE_RATIO, AxisKind::Ratio),
        ("jitter ratio ≈1", k::JITTER_RATIO, AxisKind::Ratio),
    ];
    let ratio_score = |method: &str, metric: &str| -> Option<f64> {
        let scores: Vec<f64> = rows
            .iter()
            .filter(|r| r.method == method)
            .filter_map(|r| r.report.get(metric))
            .map(|s| {
                if s.mean > 0.0 {
                    s.mean.min(1.0 / s.mean)
                } else {
                    0.0
                }
            })
            .collect();
        (!scores.is_empty()).then(|| scores.iter().sum::<f64>() / scores.len() as f64)
    };
    spec.iter()
        .map(|&(label, metric, kind)| match kind {
            AxisKind::Ratio => Axis {
                label: label.into(),
                kind: AxisKind::Higher(Some(1.0)),
                values: avgs
                    .iter()
                    .map(|a| ratio_score(&a.method, metric))
                    .collect(),
            },
            _ => Axis {
                label: label.into(),
                kind,
                values: avgs.iter().map(|a| a.mean(metric)).collect(),
            },
        })
        .collect()
}

/// The Markdown report.
fn markdown(
    m: &Manifest,
    command: &str,
    rows: &[Row],
    avgs: &[tables::Average],
    notes: &[String],
) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# Benchmark `{}`\n", m.name);
    if !m.description.is_empty() {
        let _ = writeln!(out, "{}\n", m.description.trim());
    }
    let _ = writeln!(out, "Regenerate with:\n\n```\n{command}\n```\n");
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let steps: Vec<String> = m
        .presets
        .iter()
        .map(|p| match m.steps.get(p) {
            Some(s) => format!("{} {s} steps (override)", p.as_str()),
            None => format!("{} (preset steps)", p.as_str()),
        })
        .collect();
    let _ = writeln!(
        out,
        "Settings: {} samples per clip × method, length {}, sampler {:?}, seed {}, training seed \
         {}; presets: {}. CPU backend, {threads} threads.\n",
        m.samples,
        m.length,
        sampler_of(m),
        m.seed,
        m.train_seed,
        steps.join(", ")
    );
    let _ = writeln!(
        out,
        "Features: the training representation minus its last 6 (root) channels; coverage at \
         threshold 2.0 (the paper's), GD/LD with tmin 30 / 15-frame windows; smoothness (Eq. 8) and \
         foot skate on FK positions in metres. The fidelity verdict uses nearest frame, scaled \
         coverage, periodicity, range and jitter ratios and contact validity (METRICS.md §14).\n"
    );
    let _ = writeln!(out, "## Averaged over clips (mean ± std across clips)\n");
    out.push_str(&tables::averaged_markdown(avgs));
    if let Some(hm) = tables::harmonic_markdown(avgs) {
        let _ = writeln!(
            out,
            "\n## Harmonic mean of the paper's five quality metrics\n"
        );
        out.push_str(&hm);
    }
    let _ = writeln!(out, "\n## Per clip (mean ± std over samples)\n");
    out.push_str(&tables::per_clip_markdown(rows));
    let _ = writeln!(out, "\n## Radar\n\n![radar]({}_radar.png)\n", m.name);
    let _ = writeln!(out, "## Notes\n");
    let _ = writeln!(
        out,
        "- SinMDM samples are scored raw (predicted contact labels); GenMM's BVH files are \
         re-encoded with the training preprocessing, so their contact labels are re-detected \
         from their own motion."
    );
    let _ = writeln!(
        out,
        "- Sampling time is wall time per second of generated motion (all samples, one batch); \
         peak memory is the process's VmHWM during that clip × method, training included (a \
         cached model reports the peak its training run recorded)."
    );
    for n in notes {
        let _ = writeln!(out, "- {n}");
    }
    out
}

/// One row of `<name>.json`.
#[derive(serde::Serialize)]
struct JsonRow<'a> {
    clip: &'a str,
    method: &'a str,
    train_s: Option<f64>,
    steps: Option<usize>,
    params: Option<usize>,
    cached: bool,
    sample_s_per_motion_s: Option<f64>,
    peak_rss_mib: Option<f64>,
    report: JsonReport<'a>,
}

/// `<name>.json`: name, command, rows.
#[derive(serde::Serialize)]
struct JsonFile<'a> {
    #[serde(flatten)]
    header: serde_json::Value,
    rows: Vec<JsonRow<'a>>,
}

/// Runs `sinmdm bench run`.
pub fn run(args: BenchRunArgs) -> Result<()> {
    let mut m = Manifest::read(&args.manifest)?;
    if args.quick {
        m = m.quick()?;
    }
    let paths = PathResolver::new(&args.manifest);
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| paths.base().join("results"));
    let cache_dir = args
        .cache
        .clone()
        .unwrap_or_else(|| paths.base().join("cache"));
    for d in [&out_dir, &cache_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let device = device_of(args.device)?;
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let started = Instant::now();
    for entry in &m.clips {
        run_clip(
            &m,
            entry,
            &paths,
            &cache_dir,
            !args.no_cache,
            &device,
            &mut rows,
            &mut notes,
        )?;
    }
    let avgs = tables::averages(&rows);
    let command = format!(
        "sinmdm bench run {}{}",
        args.manifest.display(),
        if args.quick { " --quick" } else { "" }
    );
    let radar_path = out_dir.join(format!("{}_radar.png", m.name));
    let methods: Vec<String> = avgs.iter().map(|a| a.method.clone()).collect();
    if let Some(w) = radar::draw(
        &radar_path,
        &format!(
            "{}: methods averaged over {} clip(s)",
            m.name,
            m.clips.len()
        ),
        &methods,
        &radar_axes(&rows, &avgs),
    )? {
        note!("warning: {w}");
        notes.push(w);
    }
    notes.push(format!(
        "Total bench wall time {:.1} s.",
        started.elapsed().as_secs_f64()
    ));
    let md = markdown(&m, &command, &rows, &avgs, &notes);
    let write = |ext: &str, text: String| -> Result<PathBuf> {
        let p = out_dir.join(format!("{}.{ext}", m.name));
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        Ok(p)
    };
    let md_path = write("md", md)?;
    let csv_path = write("csv", tables::csv(&rows, &avgs))?;
    let verdicts: Vec<_> = rows.iter().map(Row::verdict).collect();
    let json_rows: Vec<JsonRow> = rows
        .iter()
        .zip(&verdicts)
        .map(|(r, v)| JsonRow {
            clip: &r.clip,
            method: &r.method,
            train_s: r.train_s,
            steps: r.steps,
            params: r.params,
            cached: r.cached,
            sample_s_per_motion_s: r.sample_s_per_motion_s,
            peak_rss_mib: r.peak_rss_mib,
            report: JsonReport::new(&r.report, v),
        })
        .collect();
    let json = serde_json::json!({ "name": m.name, "command": command });
    let json_path = write(
        "json",
        serde_json::to_string_pretty(&JsonFile {
            header: json,
            rows: json_rows,
        })? + "\n",
    )?;
    note!(
        "wrote {}, {}, {}, {}",
        md_path.display(),
        csv_path.display(),
        json_path.display(),
        radar_path.display()
    );
    Ok(())
}
