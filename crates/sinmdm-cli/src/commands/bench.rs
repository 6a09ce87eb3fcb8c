//! `sinmdm bench step`: the median time of one training step (forward + backward + AdamW, the
//! trainer's real step) and one sampling step (one denoising forward at batch 1, with its share
//! of the run's timestep preparation, over a 100-step respaced run), printed with the JSON keys
//! of `shared/bench/pytorch_step.py` so the two can be run side by side. With `--baseline-cmd`
//! it also alternates its steps with a baseline step server's (`bench_baseline.rs`) and reports
//! the ratio of each step to the baseline's beside it in time.

use crate::args::{BenchArgs, BenchStepArgs, BenchWhat, DeviceArg};
use crate::commands::bench_baseline::{Baseline, Shape, StepKind};
use crate::commands::bench_run::peak_memory;
use crate::commands::bench_spread::Spread;
use crate::commands::device_of;
use anyhow::{Result, bail};
use sinmdm::model::config::UNetConfig;
use sinmdm::model::features::{FeatureBatch, Features};
use sinmdm::model::kernels::linear::linear;
use sinmdm::model::model_file::ModelSource;
use sinmdm::model::sampler::{Denoiser, NetworkDenoiser};
use sinmdm::model::schedule::timesteps_evenly;
use sinmdm::model::train::{TrainConfig, Trainer};
use std::time::{Duration, Instant};

/// The respaced run whose steps the sampling figure stands for.
const SAMPLE_RUN_STEPS: usize = 100;
/// Sampling steps in one turn of an alternating comparison (each program's median of them).
const SAMPLE_TURN_STEPS: usize = 9;

/// Runs `sinmdm bench`.
pub fn run(args: BenchArgs) -> Result<()> {
    match args.what {
        BenchWhat::Step(a) => step(a),
        BenchWhat::Run(a) => super::bench_run::run(a),
    }
}

fn median_ms(iters: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?; // warm-up
    timed_median_ms(iters, f)
}

/// The median of `iters` timed calls, none untimed (a turn of an alternating comparison, timed
/// as the baseline server times its own).
fn timed_median_ms(iters: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut ts = Vec::with_capacity(iters);
    for _ in 0..iters {
        let s = Instant::now();
        f()?;
        ts.push(s.elapsed().as_secs_f64() * 1e3);
    }
    ts.sort_by(f64::total_cmp);
    Ok(ts[ts.len() / 2])
}

/// `pairs` alternating turns of ours and the baseline's (`n` steps a turn; ours times its own
/// turn), each turn after `pause`, the first program of a pair alternating too: both programs'
/// median step time and the spread of the pairs' ratios (ours / baseline's).
fn alternate(
    baseline: &mut Baseline,
    kind: StepKind,
    n: usize,
    pairs: usize,
    pause: Duration,
    mut ours: impl FnMut() -> Result<f64>,
) -> Result<serde_json::Value> {
    // Warm-up turns, as the standalone timings have.
    ours()?;
    baseline.time(kind, n)?;
    let (mut mine, mut theirs) = (Vec::with_capacity(pairs), Vec::with_capacity(pairs));
    for i in 0..pairs {
        for first in [i % 2 == 0, i % 2 == 1] {
            std::thread::sleep(pause);
            if first {
                mine.push(ours()?);
            } else {
                theirs.push(baseline.time(kind, n)?);
            }
        }
    }
    let ratios: Vec<f64> = mine.iter().zip(&theirs).map(|(o, t)| o / t).collect();
    let med = |v: &[f64]| Spread::of(v).map(|s| s.median);
    Ok(serde_json::json!({
        "ours_ms": med(&mine),
        "baseline_ms": med(&theirs),
        "ratio": Spread::of(&ratios).map(|s| s.json()),
        "ratios": ratios,
    }))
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
        unet: unet.clone(),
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
    let x = FeatureBatch::new(1, a.channels, a.frames, data)?;
    // A sampling step as a 100-step respaced run takes it: the sampler prepares the run's
    // timesteps once (their conditioning in one batch), and that cost is spread over the steps.
    let model = trainer.inference_model();
    let denoiser = NetworkDenoiser::new(&model, &device, 1);
    let timesteps = timesteps_evenly(1000, SAMPLE_RUN_STEPS)?;
    let started = Instant::now();
    denoiser.prepare(&timesteps)?;
    let prepare_ms = started.elapsed().as_secs_f64() * 1e3;
    let mut run = timesteps.iter().copied().cycle();
    let step_ms = median_ms(a.iters, || {
        denoiser.predict_x0(&x, run.next().unwrap_or(500))?;
        Ok(())
    })?;
    let sample_ms = step_ms + prepare_ms / SAMPLE_RUN_STEPS as f64;
    // The same forward without the prepared timesteps (as before the sampler prepared them).
    let cold = NetworkDenoiser::new(&model, &device, 1);
    let cold_ms = median_ms(a.iters, || {
        cold.predict_x0(&x, 500)?;
        Ok(())
    })?;
    // The arithmetic roofline: one large matrix product of the shape that dominates the step
    // (a k=3 convolution as a GEMM, [B·F, 3·W] × [3·W, W]) on the same device, through the
    // product path the network's own layers take (the fused linear op: on the CPU, our
    // blocking over the `gemm` crate, faster at this shape than Burn's matmul). Its timing
    // includes the op's (zero) bias add, a pass over the output, so the rate is a little low
    // and the floor a little high. A step cannot run faster than its FLOPs at this rate,
    // whatever the kernels around the products do.
    let (m, k, n) = (a.batch * a.frames, 3 * a.width, a.width);
    let gemm_ms = {
        use burn::tensor::{Distribution, Tensor};
        let lhs = Tensor::<3>::random([1, m, k], Distribution::Default, &device);
        let rhs = Tensor::<2>::random([k, n], Distribution::Default, &device);
        let bias = Tensor::<1>::zeros([n], &device);
        median_ms(a.iters, || {
            let _ = linear(lhs.clone(), rhs.clone(), bias.clone(), None).into_data();
            Ok(())
        })?
    };
    let gflops = |flops: f64, ms: f64| flops / ms / 1e6;
    let gemm_rate = gflops(2.0 * (m * k * n) as f64, gemm_ms);
    let train_flops = unet.train_step_flops(a.batch, a.frames);
    // What the CPU path multiplies: its large kernel-3 convolutions run Winograd and the QnA
    // keys are folded into the query.
    let multiplied = match a.device {
        DeviceArg::Cpu => unet.train_step_flops_multiplied(a.batch, a.frames),
        _ => train_flops,
    };
    let sample_flops = unet.forward_flops(1, a.frames);
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let paired = match &a.baseline_cmd {
        None => serde_json::Value::Null,
        Some(cmd) => {
            let shape = Shape {
                batch: a.batch,
                frames: a.frames,
                channels: a.channels,
                width: a.width,
                threads: rayon::current_num_threads(),
            };
            let mut baseline = Baseline::start(cmd, shape)?;
            let pause = Duration::from_millis(a.pause_ms);
            let train = alternate(&mut baseline, StepKind::Train, 1, a.pairs, pause, || {
                let s = Instant::now();
                trainer.step(&clip)?;
                Ok(s.elapsed().as_secs_f64() * 1e3)
            })?;
            let sample = alternate(
                &mut baseline,
                StepKind::Sample,
                SAMPLE_TURN_STEPS,
                a.pairs,
                pause,
                || {
                    let ms = timed_median_ms(SAMPLE_TURN_STEPS, || {
                        denoiser.predict_x0(&x, run.next().unwrap_or(500))?;
                        Ok(())
                    })?;
                    // The preparation's share, as in sample_step_ms_b1: measured once, before
                    // the pairs, so this part does not move with the machine.
                    Ok(ms + prepare_ms / SAMPLE_RUN_STEPS as f64)
                },
            )?;
            serde_json::json!({
                "baseline": baseline.description,
                "command": cmd,
                "pairs": a.pairs,
                "pause_ms": a.pause_ms,
                "sample_turn_steps": SAMPLE_TURN_STEPS,
                "train": train,
                "sample": sample,
            })
        }
    };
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
        "sample_prepare_ms_per_run": prepare_ms,
        "sample_step_ms_b1_unprepared": cold_ms,
        "train_peak_rss_mib": train_peak,
        "train_rss_growth_mib": growth,
        "train_step_gflop": train_flops / 1e9,
        "train_gflops_per_s": gflops(train_flops, train_ms),
        // The full forward's FLOPs (the timestep MLP included) over the full forward's time.
        "sample_gflops_per_s": gflops(sample_flops, cold_ms),
        "gemm_shape": [m, k, n],
        "gemm_gflops_per_s": gemm_rate,
        "train_step_gflop_multiplied": multiplied / 1e9,
        "train_floor_ms_at_gemm_rate": multiplied / gemm_rate / 1e6,
        "paired": paired,
    });
    if a.json {
        println!("{res}");
    } else if let Some(map) = res.as_object() {
        for (k, v) in map {
            match v.as_f64() {
                Some(f) if v.is_f64() => println!("{k}: {f:.2}"),
                _ if k == "paired" => print_paired(v),
                _ => println!("{k}: {v}"),
            }
        }
    }
    Ok(())
}

/// The alternating comparison as a few readable lines (nothing when there was none).
fn print_paired(p: &serde_json::Value) {
    if p.is_null() {
        return;
    }
    println!(
        "paired with {} ({} pairs, {} ms pause before each turn):",
        p["baseline"].as_str().unwrap_or("?"),
        p["pairs"],
        p["pause_ms"]
    );
    for kind in ["train", "sample"] {
        let (t, r) = (&p[kind], &p[kind]["ratio"]);
        let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
        println!(
            "  {kind}: ours {:.2} ms, baseline {:.2} ms; ratio {:.3} [quartiles {:.3}, {:.3}; range {:.3}–{:.3}]",
            f(&t["ours_ms"]),
            f(&t["baseline_ms"]),
            f(&r["median"]),
            f(&r["q1"]),
            f(&r["q3"]),
            f(&r["min"]),
            f(&r["max"])
        );
    }
}
