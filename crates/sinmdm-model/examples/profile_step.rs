//! Splits one training step of the real network into its phases (host batch building, forward,
//! backward, gradient collection, AdamW) and times each (wall and process CPU), at the paper's
//! training shape unless told otherwise. Dropout is off, as in `sinmdm bench step`, unless
//! `DROPOUT=p`; `DILATIONS=2,3,4` sets the ResBlock dilations (the `fast` preset's). The steps
//! run inside the rayon pool, as `Trainer::step` does.
//! `cargo run -p sinmdm-model --example profile_step [B F C W iters]`

use burn::optim::GradientsParams;
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use sinmdm_model::config::UNetConfig;
use sinmdm_model::schedule::Schedule;
use std::time::Instant;

mod common;
use common::{cpu_ms, numeric_args};

/// Accumulated (wall, cpu) ms per phase.
#[derive(Default)]
struct Phase {
    wall: f64,
    cpu: f64,
}

fn timed<T>(phase: &mut Phase, f: impl FnOnce() -> T) -> T {
    let (w, c) = (Instant::now(), cpu_ms());
    let out = f();
    phase.wall += w.elapsed().as_secs_f64() * 1e3;
    phase.cpu += cpu_ms() - c;
    out
}

fn main() {
    sinmdm_model::allocator::keep_freed_memory();
    let args = numeric_args();
    let arg = |i: usize, d: usize| *args.get(i).unwrap_or(&d);
    let (b, f, c, w, iters) = (arg(0, 64), arg(1, 128), arg(2, 174), arg(3, 256), arg(4, 3));
    let dev = Device::flex().autodiff();
    let mut cfg = UNetConfig::paper(c).with_width(w);
    cfg.dropout = std::env::var("DROPOUT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    if let Ok(d) = std::env::var("DILATIONS") {
        let d: Vec<usize> = d.split(',').filter_map(|v| v.parse().ok()).collect();
        cfg.dilations = d.try_into().expect("DILATIONS needs three values");
    }
    let mut model = cfg.init(&dev).expect("valid config");
    // The trainer's optimizer (host-side, all tensors in parallel), not Burn's AdamW.
    let mut optim = sinmdm_model::adamw::AdamW::reference();
    let schedule = Schedule::paper();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let clip: Vec<f32> = (0..c * f).map(|i| (i as f32 * 0.01).sin()).collect();
    let names = [
        "host batch",
        "forward+loss",
        "backward",
        "grads collect",
        "adamw",
    ];
    let mut phases: Vec<Phase> = names.iter().map(|_| Phase::default()).collect();
    let total = Instant::now();
    let total_cpu = cpu_ms();
    rayon::scope(|_| {
        for it in 0..=iters {
            if it == 1 {
                // The first step is a warm-up (allocator, thread pool).
                phases = names.iter().map(|_| Phase::default()).collect();
            }
            let (x_t, x0, t) = timed(&mut phases[0], || {
                let steps: Vec<usize> = (0..b).map(|_| rng.random_range(0..1000)).collect();
                let noise: Vec<f32> = (0..b * c * f)
                    .map(|_| StandardNormal.sample(&mut rng))
                    .collect();
                let x0 = Tensor::<3>::from_data(TensorData::new(clip.clone(), [1, c, f]), &dev)
                    .repeat_dim(0, b);
                let noise = Tensor::<3>::from_data(TensorData::new(noise, [b, c, f]), &dev);
                let x_t = schedule
                    .q_sample(x0.clone(), &steps, noise)
                    .expect("valid steps");
                let t = Tensor::<1, Int>::from_data(
                    TensorData::new(steps.iter().map(|&s| s as i64).collect::<Vec<_>>(), [b]),
                    &dev,
                );
                (x_t, x0, t)
            });
            let loss = timed(&mut phases[1], || {
                let loss = (model.forward(x_t, t) - x0).square().mean();
                let _ = loss.clone().into_scalar::<f32>();
                loss
            });
            let grads = timed(&mut phases[2], || loss.backward());
            let grads = timed(&mut phases[3], || {
                GradientsParams::from_grads(grads, &model)
            });
            model = timed(&mut phases[4], || optim.step(1e-4, model.clone(), grads).0);
        }
    });
    let per = |v: f64| v / iters as f64;
    println!("B={b} F={f} C={c} width={w}, {iters} timed steps");
    let (mut sw, mut sc) = (0.0, 0.0);
    for (name, p) in names.iter().zip(&phases) {
        println!(
            "{name:14} wall {:8.1} ms   cpu {:8.1} ms",
            per(p.wall),
            per(p.cpu)
        );
        sw += p.wall;
        sc += p.cpu;
    }
    println!(
        "{:14} wall {:8.1} ms   cpu {:8.1} ms",
        "step",
        per(sw),
        per(sc)
    );
    let _ = (total, total_cpu);
}
