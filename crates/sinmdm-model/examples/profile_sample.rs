//! Times one sampling step (a denoising forward of the network in inference mode on plain Flex,
//! batch `B`, default 1 × 128 frames at the paper's width), as `sinmdm bench step` reports it,
//! over many iterations so that `perf record` sees where it goes. Wall and process CPU per step.
//! With `prepared` = 1 (the default) the timestep's conditioning is computed once beforehand, as
//! the sampler does for a run; 0 times the forward that computes it each step.
//! `cargo run --release -p sinmdm-model --example profile_sample [B F C W iters prepared]`

use burn::prelude::*;
use sinmdm_model::config::UNetConfig;
use sinmdm_model::features::FeatureBatch;
use sinmdm_model::sampler::{Denoiser, NetworkDenoiser};
use std::time::Instant;

mod common;
use common::{cpu_ms, numeric_args};

fn main() {
    sinmdm_model::allocator::keep_freed_memory();
    let args = numeric_args();
    let arg = |i: usize, d: usize| *args.get(i).unwrap_or(&d);
    let (b, f, c, w, iters, prepared) = (
        arg(0, 1),
        arg(1, 128),
        arg(2, 174),
        arg(3, 256),
        arg(4, 300),
        arg(5, 1) == 1,
    );
    let dev = Device::flex();
    let model = UNetConfig::paper(c)
        .with_width(w)
        .init(&dev)
        .expect("valid config");
    let denoiser = NetworkDenoiser::new(&model, &dev, b);
    if prepared {
        denoiser.prepare(&[500]).expect("prepare");
    }
    let data: Vec<f32> = (0..b * c * f).map(|i| (i as f32 * 0.01).sin()).collect();
    let x = FeatureBatch::new(b, c, f, data).expect("consistent shape");
    denoiser.predict_x0(&x, 500).expect("forward");
    let mut times = Vec::with_capacity(iters);
    let (wall, cpu) = (Instant::now(), cpu_ms());
    for _ in 0..iters {
        let t = Instant::now();
        denoiser.predict_x0(&x, 500).expect("forward");
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let (wall, cpu) = (wall.elapsed().as_secs_f64() * 1e3, cpu_ms() - cpu);
    times.sort_by(f64::total_cmp);
    println!(
        "B={b} F={f} C={c} width={w} prepared={prepared}, {iters} steps: median {:.2} ms, mean wall {:.2} ms, cpu {:.2} ms",
        times[iters / 2],
        wall / iters as f64,
        cpu / iters as f64
    );
}
