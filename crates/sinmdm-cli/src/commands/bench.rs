//! `sinmdm bench step`: the median time of one training step (forward + backward + AdamW, the
//! trainer's real step) and one sampling step (one denoising forward at batch 1), printed with the
//! JSON keys of `shared/bench/pytorch_step.py` so the two can be run side by side.

use crate::args::{BenchArgs, BenchStepArgs, BenchWhat};
use crate::commands::bench_run::peak_memory;
use crate::commands::device_of;
use anyhow::{Result, bail};
use sinmdm::model::config::UNetConfig;
use sinmdm::model::features::{FeatureBatch, Features};
use sinmdm::model::model_file::ModelSource;
use sinmdm::model::sampler::{Denoiser, NetworkDenoiser};
use sinmdm::model::train::{TrainConfig, Trainer};
use std::time::Instant;

/// Runs `sinmdm bench`.
pub fn run(args: BenchArgs) -> Result<()> {
    match args.what {
        BenchWhat::Step(a) => step(a),
        BenchWhat::Run(a) => super::bench_run::run(a),
    }
}

fn median_ms(iters: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?; // warm-up
    let mut ts = Vec::with_capacity(iters);
    for _ in 0..iters {
        let s = Instant::now();
        f()?;
        ts.push(s.elapsed().as_secs_f64() * 1e3);
    }
    ts.sort_by(f64::total_cmp);
    Ok(ts[ts.len() / 2])
}

fn step(a: BenchStepArgs) -> Result<()> {
    if a.iters == 0 || a.batch == 0 || a.frames == 0 || a.channels == 0 {
        bail!("--iters, --batch, --frames and --channels must be at least 1");
    }
    let device = device_of(a.device)?;
    let mut unet = UNetConfig::paper(a.channels).with_width(a.width);
    // The PyTorch baseline has no dropout; compare like with like.
    unet.dropout = 0.0;
    let params = unet.num_params();
    let config = TrainConfig {
        unet,
        batch: a.batch,
        augment: false,
        checkpoint_every: 0,
        ..TrainConfig::paper(a.channels)
    };
    // A smooth synthetic clip; speed does not depend on the values.
    let data: Vec<f32> = (0..a.channels * a.frames)
        .map(|i| ((i % a.frames) as f32 * 0.1 + (i / a.frames) as f32).sin())
        .collect();
    let clip = Features::new(a.channels, a.frames, data.clone())?;
    let mut trainer = Trainer::new(config, ModelSource::default(), &device)?;
    // Resident memory after every step: the first ones allocate the optimizer state and the
    // allocator's pools; over the second half of the run it must stay flat.
    let mut rss = Vec::new();
    let train_ms = median_ms(a.iters, || {
        trainer.step(&clip)?;
        rss.extend(peak_memory::rss_mib());
        Ok(())
    })?;
    let growth = (rss.len() >= 3).then(|| rss[rss.len() - 1] - rss[rss.len() / 2]);
    let train_peak = peak_memory::peak_rss_mib();
    let denoiser = NetworkDenoiser::new(&trainer.inference_model(), &device, 1);
    let x = FeatureBatch::new(1, a.channels, a.frames, data)?;
    let sample_ms = median_ms(a.iters, || {
        denoiser.predict_x0(&x, 500)?;
        Ok(())
    })?;
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let res = serde_json::json!({
        "params": params,
        "threads": threads,
        "batch": a.batch,
        "frames": a.frames,
        "channels": a.channels,
        "width": a.width,
        "backend": format!("{:?}", a.device),
        "train_step_ms": train_ms,
        "sample_step_ms_b1": sample_ms,
        "train_peak_rss_mib": train_peak,
        "train_rss_growth_mib": growth,
    });
    if a.json {
        println!("{res}");
    } else if let Some(map) = res.as_object() {
        for (k, v) in map {
            match v.as_f64() {
                Some(f) if v.is_f64() => println!("{k}: {f:.2}"),
                _ => println!("{k}: {v}"),
            }
        }
    }
    Ok(())
}
