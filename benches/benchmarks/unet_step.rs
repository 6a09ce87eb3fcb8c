//! One training step (forward + backward + AdamW, the trainer's real step) and one sampling step
//! (one denoising forward at batch 1) of the QnA-UNet, at the paper configuration (B = 64,
//! 128 frames, 174 channels, width 256) and at the CPU presets. Compare with
//! `python3 ../shared/bench/pytorch_step.py` run in the same session.

use criterion::{Criterion, criterion_group};
use sinmdm::model::device::{DeviceKind, device};
use sinmdm::model::features::{FeatureBatch, Features};
use sinmdm::model::model_file::ModelSource;
use sinmdm::model::sampler::{Denoiser, NetworkDenoiser};
use sinmdm::model::train::{TrainConfig, Trainer};
use std::time::Duration;

fn clip(channels: usize, frames: usize) -> Vec<f32> {
    (0..channels * frames)
        .map(|i| ((i % frames) as f32 * 0.1 + (i / frames) as f32).sin())
        .collect()
}

fn bench_config(c: &mut Criterion, name: &str, mut config: TrainConfig, frames: usize) {
    let dev = device(DeviceKind::Flex).expect("the flex backend is compiled in");
    let channels = config.unet.in_channels;
    config.augment = false;
    config.checkpoint_every = 0;
    let data = clip(channels, frames);
    let features = Features::new(channels, frames, data.clone()).expect("valid shape");
    let mut trainer = Trainer::new(config, ModelSource::default(), &dev).expect("valid recipe");
    let mut g = c.benchmark_group(format!("unet_step/{name}"));
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("train_step", |b| {
        b.iter(|| trainer.step(&features).expect("step"))
    });
    let denoiser = NetworkDenoiser::new(&trainer.inference_model(), &dev, 1);
    let x = FeatureBatch::new(1, channels, frames, data).expect("valid shape");
    // A step of a sampling run, whose timesteps the sampler prepares first (`sample_with`);
    // `sinmdm bench step` adds the preparation's share, about 2 % of a step.
    denoiser.prepare(&[500]).expect("prepare");
    g.bench_function("sample_step_b1", |b| {
        b.iter(|| denoiser.predict_x0(&x, 500).expect("forward"))
    });
    g.finish();
}

fn paper(c: &mut Criterion) {
    let mut config = TrainConfig::paper(174);
    // The PyTorch baseline has no dropout.
    config.unet.dropout = 0.0;
    bench_config(c, "paper_b64_f128_c174", config, 128);
}

fn fast(c: &mut Criterion) {
    bench_config(c, "fast_c174_f128", TrainConfig::fast(174), 128);
}

criterion_group!(group, paper, fast);
