//! `sinmdm train`: clip → training data → trainer → model file, with a progress bar, periodic
//! checkpoints, Ctrl-C that leaves a resumable checkpoint, and `--resume`.

use crate::args::{Preset, TrainArgs};
use crate::clip;
use crate::commands::{convert::parse_fps, device_of};
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use sinmdm::model::train::{RunOutcome, TrainConfig, Trainer};
use sinmdm::{PrepareOptions, prepare, source_hash};
use sinmdm_motion::contacts;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The checkpoint written next to a model file.
pub fn checkpoint_path(output: &std::path::Path) -> PathBuf {
    let mut name = output.as_os_str().to_owned();
    name.push(".ckpt");
    PathBuf::from(name)
}

/// The deadline `minutes` after `start`; `None` (no deadline) when it lies beyond what an
/// `Instant` can hold, so a huge budget means no budget rather than a panic.
pub fn deadline_after(start: Instant, minutes: f64) -> Option<Instant> {
    Duration::try_from_secs_f64(minutes * 60.0)
        .ok()
        .and_then(|d| start.checked_add(d))
}

/// Runs `sinmdm train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let started = Instant::now();
    let bytes =
        std::fs::read(&args.clip).with_context(|| format!("reading {}", args.clip.display()))?;
    let loaded = clip::load(&args.clip, &args.clip_args)?;
    for w in &loaded.warnings {
        note!("warning: {w}");
    }
    let contact_joints = if args.contact_joints.is_empty() {
        None
    } else {
        Some(contacts::contact_joints_by_name(
            &loaded.motion.skeleton,
            &args.contact_joints,
        )?)
    };
    let name = args
        .clip
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let data = prepare(
        &loaded.motion,
        &loaded.clip,
        &loaded.conversion,
        &name,
        &PrepareOptions {
            fps: parse_fps(&args.fps)?,
            contact_joints,
            contact_speed_mps: args.contact_speed,
            ..PrepareOptions::default()
        },
    )?;
    let r = &data.meta.resample;
    note!(
        "clip: {} frames at {} fps → {} frames at {} fps ({:?}); {} channels; contacts: {}",
        r.source_frames,
        r.source_fps,
        r.target_frames,
        r.target_fps,
        r.method,
        data.features.channels(),
        data.meta
            .representation
            .contacts
            .joints
            .iter()
            .map(|&j| loaded.motion.skeleton.joint(j).name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    if data.features.frames() < 8 {
        bail!(
            "{}: only {} frames at the model frame rate; at least 8 are needed to train",
            args.clip.display(),
            data.features.frames()
        );
    }

    let device = device_of(args.device)?;
    if let Some(dir) = args.output.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let ckpt = checkpoint_path(&args.output);
    let mut trainer = if args.resume {
        if !ckpt.exists() {
            bail!("--resume: no checkpoint at {}", ckpt.display());
        }
        let t = Trainer::resume(&ckpt, &device)?;
        if t.config().unet.in_channels != data.features.channels() {
            bail!(
                "--resume: the checkpoint {} was trained on {} channels, this clip has {}",
                ckpt.display(),
                t.config().unet.in_channels,
                data.features.channels()
            );
        }
        note!(
            "resuming from {} at step {}",
            ckpt.display(),
            t.steps_done()
        );
        t
    } else {
        let c = data.features.channels();
        let mut config = match args.preset {
            Preset::Paper => TrainConfig::paper(c),
            Preset::Fast => TrainConfig::fast_for_clip(c, data.features.frames()),
            Preset::Tiny => TrainConfig::tiny(c),
        };
        if let Some(w) = args.width {
            let dropout = config.unet.dropout;
            config.unet = config.unet.with_width(w);
            config.unet.dropout = dropout;
        }
        if let Some(s) = args.steps {
            config.steps = s;
        }
        if let Some(b) = args.batch {
            config.batch = b;
        }
        if let Some(lr) = args.lr {
            config.lr = lr;
        }
        if let Some(d) = args.ema {
            config.ema = (d != 0.0).then_some(d);
        }
        if let Some(g) = args.lr_gamma {
            config.lr_gamma = (g != 1.0).then_some(g);
        }
        if let Some(n) = args.crop {
            config.crop = (n > 0).then_some(n);
        }
        if let Some(p) = args.dropout {
            // Checked with the rest of the recipe by Trainer::new (UNetConfig::validate).
            config.unet.dropout = p;
        }
        if let Some(d) = &args.dilations {
            config.unet.dilations = match d.as_slice() {
                &[a, b, c] => [a, b, c],
                _ => bail!("--dilations takes three numbers, e.g. 2,4,8; got {d:?}"),
            };
        }
        if let Some(a) = args.augment {
            config.augment = a;
        }
        if let Some(g) = args.min_snr {
            config.min_snr = (g != 0.0).then_some(g);
        }
        config.seed = args.seed;
        config.checkpoint_every = args.checkpoint_every;
        Trainer::new(config, data.source(Some(source_hash(&bytes))), &device)?
    };
    let cfg = trainer.config().clone();
    note!(
        "training: width {}, {} parameters, batch {}, {}, {} steps, lr {}{}{}",
        cfg.unet.model_channels,
        cfg.unet.num_params(),
        cfg.batch,
        cfg.crop
            .map_or("whole clip".to_string(), |n| format!("crops of {n} frames")),
        cfg.steps,
        cfg.lr,
        cfg.lr_gamma
            .map_or(String::new(), |g| format!(" × {g}^step")),
        cfg.ema.map_or(String::new(), |d| format!(
            ", weight average (EMA) decay {d}"
        ))
    );
    note!(
        "          receptive field {} frames, dropout {}, tempo augmentation {}, loss weighting over t: {}",
        cfg.unet.receptive_field(),
        cfg.unet.dropout,
        if cfg.augment { "on" } else { "off" },
        cfg.min_snr
            .map_or("uniform".to_string(), |g| format!("min(SNR, {g})"))
    );

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second Ctrl-C while the checkpoint is written is ignored on purpose.
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let bar = ProgressBar::new(cfg.steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise} elapsed, ETA {eta_precise}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.steps_done() as u64);
    // Without a terminal (logs, CI) the bar is hidden: print a line every 10 s instead.
    let plain = bar.is_hidden();
    let mut last_line = Instant::now();
    let deadline = args.minutes.and_then(|m| deadline_after(started, m));
    let outcome = trainer.run_until(&data.features, Some(&ckpt), &stop, deadline, &mut |p| {
        bar.set_position(p.step as u64);
        bar.set_message(format!(
            "loss {:.5}  {:.2} steps/s",
            p.loss, p.steps_per_sec
        ));
        if plain && (last_line.elapsed().as_secs() >= 10 || p.step == p.total) {
            last_line = Instant::now();
            note!(
                "step {}/{}  loss {:.5}  {:.2} steps/s  ETA {:.0} s",
                p.step,
                p.total,
                p.loss,
                p.steps_per_sec,
                p.eta.as_secs_f64()
            );
        }
    })?;
    bar.finish_and_clear();
    match outcome {
        RunOutcome::Stopped => {
            note!(
                "stopped at step {}; checkpoint {} (continue with --resume)",
                trainer.steps_done(),
                ckpt.display()
            );
            return Ok(());
        }
        RunOutcome::OutOfTime if trainer.steps_done() == 0 => {
            bail!(
                "--minutes {}: the time budget ended before the first training step",
                args.minutes.unwrap_or_default()
            );
        }
        RunOutcome::OutOfTime => note!(
            "time budget of {} min reached at step {} of {}; writing the model as it is \
             (continue to {} steps with --resume; checkpoint {})",
            args.minutes.unwrap_or_default(),
            trainer.steps_done(),
            cfg.steps,
            cfg.steps,
            ckpt.display()
        ),
        RunOutcome::Finished => {}
    }
    trainer.save_model(&args.output)?;
    note!(
        "wrote {} ({} steps) in {:.1} s",
        args.output.display(),
        trainer.steps_done(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_budget_is_a_deadline_and_a_huge_one_none() {
        let start = Instant::now();
        assert_eq!(
            deadline_after(start, 1.5),
            Some(start + Duration::from_secs(90))
        );
        assert_eq!(deadline_after(start, 1e300), None);
    }
}
