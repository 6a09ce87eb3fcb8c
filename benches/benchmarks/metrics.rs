//! The evaluation of METRICS.md §10 at the size: 20 samples of 600 frames against a
//! 300-frame GT with D = 168 channels (the Mixamo metric slice), every feature metric of
//! `evaluate` (paper metrics and fidelity metrics), on a smooth random walk. Target: < 10 s on
//! the 2-core reference machine.

use criterion::{Criterion, criterion_group};
use sinmdm::motion::metrics::{EvalOptions, Features, evaluate};
use std::time::Duration;

/// A random walk `[frames, dim]`: each channel moves by uniform steps in ±0.05 per frame
/// (a deterministic 64-bit LCG, so runs are comparable).
fn random_walk(frames: usize, dim: usize, seed: u64) -> Features {
    let mut state = seed ^ 0x9E37_79B9_7F4A_7C15;
    let mut step = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.1
    };
    let mut x = vec![0f32; dim];
    let mut data = Vec::with_capacity(frames * dim);
    for _ in 0..frames {
        for v in x.iter_mut() {
            *v += step();
        }
        data.extend_from_slice(&x);
    }
    Features::new(data, frames, dim).expect("valid shape")
}

fn evaluate_20x600_vs_300(c: &mut Criterion) {
    let gt = random_walk(300, 168, 1);
    let samples: Vec<Features> = (0..20).map(|s| random_walk(600, 168, 100 + s)).collect();
    let opts = EvalOptions::default();
    let mut g = c.benchmark_group("metrics");
    g.sample_size(10).measurement_time(Duration::from_secs(30));
    g.bench_function("evaluate_20x600_vs_300_d168", |b| {
        b.iter(|| evaluate(&gt, &samples, &opts).expect("valid inputs"))
    });
    g.finish();
}

criterion_group!(group, evaluate_20x600_vs_300);
