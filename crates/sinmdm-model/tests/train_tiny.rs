//! End-to-end training on a tiny synthetic clip (MODEL.md §7 item 7), on Flex:
//! * the loss of the last 20% of steps is well below that of the first 20%, and motions sampled
//!   with a respaced sampler are much closer to the clip (mean nearest-frame distance) than pure
//!   noise and than the untrained network's samples;
//! * a run interrupted by the stop flag, checkpointed and resumed produces the same loss sequence
//!   as an uninterrupted run, bit for bit (dropout on, augmentation on).
//!
//! Both tests use Burn's process-global CPU RNG, so they hold a lock to run one at a time.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use sinmdm_model::features::{FeatureBatch, Features};
use sinmdm_model::model_file::{ModelFile, ModelSource};
use sinmdm_model::sampler::{SampleOptions, SamplerKind, sample};
use sinmdm_model::schedule::Schedule;
use sinmdm_model::train::{RunOutcome, TrainConfig, Trainer};

static BACKEND_RNG: Mutex<()> = Mutex::new(());

const C: usize = 12;
const F: usize = 32;

/// Sinusoids of different periods, phases and amplitudes, one per channel.
fn clip() -> Features {
    let mut data = Vec::with_capacity(C * F);
    for c in 0..C {
        let period = 8.0 + 4.0 * (c % 4) as f32;
        let phase = 0.7 * c as f32;
        let amp = 0.5 + 0.1 * c as f32;
        for f in 0..F {
            data.push(amp * (std::f32::consts::TAU * f as f32 / period + phase).sin());
        }
    }
    Features::new(C, F, data).unwrap()
}

/// Mean over the sample's frames of the distance to the nearest frame of `data`.
fn nearest_frame_distance(sample: &Features, data: &Features) -> f64 {
    let frame = |x: &Features, f: usize| -> Vec<f32> {
        (0..x.channels()).map(|c| x.channel(c)[f]).collect()
    };
    let data_frames: Vec<Vec<f32>> = (0..data.frames()).map(|f| frame(data, f)).collect();
    let mut total = 0.0;
    for f in 0..sample.frames() {
        let s = frame(sample, f);
        let best = data_frames
            .iter()
            .map(|d| {
                d.iter()
                    .zip(&s)
                    .map(|(a, b)| ((a - b) as f64).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        total += best;
    }
    total / sample.frames() as f64
}

fn mean_distance(batch: &FeatureBatch, data: &Features) -> f64 {
    let items = batch.clone().into_items();
    items
        .iter()
        .map(|s| nearest_frame_distance(s, data))
        .sum::<f64>()
        / items.len() as f64
}

fn tmp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sinmdm-train-tiny-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn tiny_training_learns_and_samples() {
    let _lock = BACKEND_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dev = Device::flex();
    let data = clip();
    let cfg = TrainConfig::tiny(C);
    let steps = cfg.steps;
    let mut trainer = Trainer::new(cfg, ModelSource::default(), &dev).unwrap();
    let untrained = trainer.inference_model();

    let start = Instant::now();
    let mut losses = Vec::with_capacity(steps);
    let stop = AtomicBool::new(false);
    let outcome = trainer
        .run(&data, None, &stop, &mut |p| losses.push(p.loss))
        .unwrap();
    let secs = start.elapsed().as_secs_f64();
    assert_eq!(outcome, RunOutcome::Finished);
    assert_eq!(losses.len(), steps);
    assert_eq!(trainer.steps_done(), steps);
    let k = steps / 5;
    let first = losses[..k].iter().sum::<f32>() / k as f32;
    let last = losses[steps - k..].iter().sum::<f32>() / k as f32;
    println!(
        "{steps} steps in {secs:.1} s ({:.0} steps/s): mean loss first 20% {first:.4}, last 20% {last:.4}, ratio {:.3}",
        steps as f64 / secs,
        last / first
    );
    assert!(
        last < 0.5 * first,
        "loss did not drop enough: {first} -> {last}"
    );

    // Samples: respaced DDIM, respaced DDPM and SDE-DPM-Solver++(2M), 30 steps.
    let schedule = Schedule::paper();
    let model = trainer.inference_model();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let noise: Vec<f32> = (0..4 * C * F)
        .map(|_| StandardNormal.sample(&mut rng))
        .collect();
    let noise = FeatureBatch::new(4, C, F, noise).unwrap();
    let d_noise = mean_distance(&noise, &data);
    for kind in [
        SamplerKind::Ddim { steps: 30 },
        SamplerKind::RespacedDdpm { steps: 30 },
        SamplerKind::Dpm2mSde { steps: 30 },
    ] {
        let opts = SampleOptions::new(4, F, 5).with_sampler(kind);
        let mut calls = 0;
        let trained = sample(&model, &schedule, &opts, &dev, &mut |_, _| calls += 1).unwrap();
        assert_eq!(calls, 30);
        let base = sample(&untrained, &schedule, &opts, &dev, &mut |_, _| {}).unwrap();
        let d_trained = mean_distance(&trained, &data);
        let d_untrained = mean_distance(&base, &data);
        println!(
            "{kind:?}: nearest-frame distance trained {d_trained:.4}, untrained {d_untrained:.4}, noise {d_noise:.4}"
        );
        assert!(d_trained < 0.5 * d_untrained, "{kind:?}");
        assert!(d_trained < 0.25 * d_noise, "{kind:?}");
        // Chunking the forward does not change the result.
        let chunked = SampleOptions {
            max_batch: 3,
            ..opts.clone()
        };
        let again = sample(&model, &schedule, &chunked, &dev, &mut |_, _| {}).unwrap();
        let diff = again
            .data()
            .iter()
            .zip(trained.data())
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(diff < 1e-4, "chunked sampling differs by {diff}");
    }

    // The trained weights survive a model file round trip.
    let path = tmp_path("tiny.sinmdm");
    trainer.save_model(&path).unwrap();
    let (meta, loaded) = ModelFile::load(&path, &dev).unwrap();
    assert_eq!(meta.steps_trained, steps);
    assert_eq!(meta.train.as_ref(), Some(trainer.config()));
    let opts = SampleOptions::new(2, F, 8).with_sampler(SamplerKind::Ddim { steps: 10 });
    let a = sample(&model, &schedule, &opts, &dev, &mut |_, _| {}).unwrap();
    let b = sample(&loaded, &schedule, &opts, &dev, &mut |_, _| {}).unwrap();
    assert_eq!(a, b);
    std::fs::remove_file(&path).ok();
}

#[test]
fn a_deadline_ends_training_early_and_leaves_a_resumable_checkpoint() {
    let _lock = BACKEND_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dev = Device::flex();
    let data = clip();
    let mut cfg = TrainConfig::tiny(C);
    cfg.steps = 1_000_000;
    let mut trainer = Trainer::new(cfg, ModelSource::default(), &dev).unwrap();
    let go = AtomicBool::new(false);

    // A deadline already past: not one step.
    let past = Instant::now().checked_sub(Duration::from_millis(1));
    let outcome = trainer
        .run_until(&data, None, &go, past, &mut |_| {})
        .unwrap();
    assert_eq!((outcome, trainer.steps_done()), (RunOutcome::OutOfTime, 0));

    // 300 ms: some steps, far fewer than the recipe's, ending near the deadline.
    let path = tmp_path("deadline.ckpt");
    let start = Instant::now();
    let budget = Duration::from_millis(300);
    let mut etas = Vec::new();
    let outcome = trainer
        .run_until(&data, Some(&path), &go, Some(start + budget), &mut |p| {
            etas.push(p.eta)
        })
        .unwrap();
    let took = start.elapsed();
    let done = trainer.steps_done();
    println!("{done} steps in {took:?} for a {budget:?} budget");
    assert_eq!(outcome, RunOutcome::OutOfTime);
    assert!((1..1_000_000).contains(&done), "{done}");
    // A step of the tiny model takes milliseconds; a loaded machine gets a generous margin.
    assert!(took < budget + Duration::from_secs(2), "{took:?}");
    // The reported time left counts down to the deadline, not to the millionth step.
    assert!(etas.iter().all(|e| *e <= budget), "{:?}", etas.first());

    let resumed = Trainer::resume(&path, &dev).unwrap();
    assert_eq!(resumed.steps_done(), done);
    std::fs::remove_file(&path).ok();
}

#[test]
fn resume_continues_exactly() {
    resume_continues_exactly_with(None);
}

#[test]
fn resume_continues_exactly_with_a_weight_average() {
    resume_continues_exactly_with(Some(0.9));
}

fn resume_continues_exactly_with(ema: Option<f64>) {
    let _lock = BACKEND_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dev = Device::flex();
    let data = clip();
    let mut cfg = TrainConfig::tiny(C);
    cfg.steps = 6;
    cfg.unet.dropout = 0.1; // exercise the dropout RNG too
    cfg.lr_gamma = Some(0.9);
    cfg.ema = ema;
    let source = ModelSource {
        hash: Some("synthetic".into()),
        fps: Some(30.0),
        motion: serde_json::json!({"kind": "sinusoids"}),
    };

    // Uninterrupted.
    let mut straight = Trainer::new(cfg.clone(), source.clone(), &dev).unwrap();
    let want: Vec<f32> = (0..6).map(|_| straight.step(&data).unwrap()).collect();

    // Stopped after 3 steps through the flag, checkpointed, resumed.
    let path = tmp_path(&format!("resume{ema:?}.ckpt"));
    let mut first = Trainer::new(cfg, source.clone(), &dev).unwrap();
    let stop = AtomicBool::new(false);
    let mut got = Vec::new();
    let outcome = first
        .run(&data, Some(&path), &stop, &mut |p| {
            got.push(p.loss);
            if p.step == 3 {
                stop.store(true, Ordering::Relaxed);
            }
        })
        .unwrap();
    assert_eq!(outcome, RunOutcome::Stopped);
    assert_eq!(first.steps_done(), 3);
    drop(first);
    let mut resumed = Trainer::resume(&path, &dev).unwrap();
    assert_eq!(resumed.steps_done(), 3);
    assert_eq!(resumed.source(), &source);
    let outcome = resumed
        .run(&data, Some(&path), &AtomicBool::new(false), &mut |p| {
            got.push(p.loss)
        })
        .unwrap();
    assert_eq!(outcome, RunOutcome::Finished);
    println!("straight {want:?}\nresumed  {got:?}");
    assert_eq!(got, want);

    // The final checkpoint loads as a model too, with the same weights as the straight run.
    let (meta, model) = ModelFile::load(&path, &dev).unwrap();
    assert_eq!(meta.steps_trained, 6);
    let x = Tensor::<3>::ones([1, C, 8], &dev);
    let t = Tensor::<1, Int>::from_data(TensorData::new(vec![500i64], [1]), &dev);
    let a = model.forward(x.clone(), t.clone()).into_data();
    let b = straight
        .inference_model()
        .forward(x.clone(), t.clone())
        .into_data();
    assert_eq!(a, b);
    // With a weight average, inference uses it, not the raw weights.
    let raw = straight.model().valid().forward(x, t).into_data();
    assert_eq!(ema.is_none(), raw == b, "ema {ema:?}");
    // A model file is not a checkpoint.
    let model_path = tmp_path(&format!("resume{ema:?}.sinmdm"));
    straight.save_model(&model_path).unwrap();
    assert!(Trainer::resume(&model_path, &dev).is_err());
    std::fs::remove_file(&path).ok();
    std::fs::remove_file(&model_path).ok();
}
