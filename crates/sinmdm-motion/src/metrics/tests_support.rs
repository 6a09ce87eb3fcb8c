//! Synthetic motions for the metric unit tests (test builds only): smooth waves, a quasi-periodic
//! "gait", and the sample sets of the fidelity acceptance tests (re-cut GT, static mean pose,
//! time blur, white noise). All are deterministic for a given seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::Features;

/// A smooth, non-periodic multi-channel wave; `phase` moves it along a different trajectory.
pub(crate) fn wavy_motion(frames: usize, dim: usize, phase: f32) -> Features {
    Features::from_fn(frames, dim, |t, c| {
        let (t, c) = (t as f32, c as f32);
        (0.11 * (c + 1.0) * t + phase + c).sin() + 0.5 * (0.037 * (c + 2.0) * t + phase).cos()
    })
    .unwrap()
}

/// `x + delta` on every value.
pub(crate) fn shifted(x: &Features, delta: f32) -> Features {
    Features::new(
        x.as_slice().iter().map(|v| v + delta).collect(),
        x.frames(),
        x.dim(),
    )
    .unwrap()
}

/// A quasi-periodic "walk": a 32-frame cycle with per-channel harmonics, slowly modulated in
/// amplitude and with a slow drift, so no two cycles are identical.
pub(crate) fn gait_like(frames: usize, dim: usize, seed: u64) -> Features {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let params: Vec<[f32; 6]> = (0..dim)
        .map(|_| {
            [
                rng.random_range(0.3..1.0),                   // amplitude
                if rng.random_bool(0.3) { 2.0 } else { 1.0 }, // harmonic
                rng.random_range(0.0..std::f32::consts::TAU), // phase
                rng.random_range(0.0..std::f32::consts::TAU), // modulation phase
                rng.random_range(-0.1..0.1),                  // drift amplitude
                rng.random_range(0.0..std::f32::consts::TAU), // drift phase
            ]
        })
        .collect();
    let tau = std::f32::consts::TAU;
    Features::from_fn(frames, dim, |t, c| {
        let [a, h, p, mp, d, dp] = params[c];
        let t = t as f32;
        a * (tau * h * t / 32.0 + p).sin() * (1.0 + 0.15 * (tau * t / 97.0 + mp).sin())
            + d * (tau * t / 61.0 + dp).sin()
    })
    .unwrap()
}

/// The GT re-cut at random seams: random GT segments of 30 ..= min(M, 90) frames concatenated
/// to `frames` frames.
pub(crate) fn recut(gt: &Features, frames: usize, seed: u64) -> Features {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let m = gt.frames();
    let max_len = m.min(90);
    let mut parts = Vec::new();
    let mut total = 0;
    while total < frames {
        let remaining = frames - total;
        let len = if remaining <= max_len {
            remaining.max(30)
        } else {
            rng.random_range(30..=max_len.min(remaining - 30).max(30))
        };
        let start = rng.random_range(0..=m - len);
        parts.push(gt.frame_range(start..start + len).unwrap());
        total += len;
    }
    let refs: Vec<&Features> = parts.iter().collect();
    Features::concat(&refs)
        .unwrap()
        .frame_range(0..frames)
        .unwrap()
}

/// `frames` copies of the GT's mean pose.
pub(crate) fn static_mean(gt: &Features, frames: usize) -> Features {
    let mean = gt.mean_frame();
    Features::from_fn(frames, gt.dim(), |_, c| mean[c] as f32).unwrap()
}

/// Gaussian blur along time (σ in frames, edge frames repeated).
pub(crate) fn blurred(x: &Features, sigma: f64) -> Features {
    let radius = (3.0 * sigma).ceil() as isize;
    let weights: Vec<f64> = (-radius..=radius)
        .map(|k| (-(k as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f64 = weights.iter().sum();
    let last = x.frames() as isize - 1;
    Features::from_fn(x.frames(), x.dim(), |t, c| {
        let mut s = 0.0;
        for (w, k) in weights.iter().zip(-radius..=radius) {
            let src = (t as isize + k).clamp(0, last) as usize;
            s += w * f64::from(x.get(src, c));
        }
        (s / norm) as f32
    })
    .unwrap()
}

/// Gaussian white noise with each GT channel's mean and standard deviation.
pub(crate) fn white_noise(gt: &Features, frames: usize, seed: u64) -> Features {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mean = gt.mean_frame();
    let std: Vec<f64> = (0..gt.dim())
        .map(|c| {
            let x = gt.channel(c);
            (x.iter().map(|v| (v - mean[c]).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
        })
        .collect();
    let mut data = Vec::with_capacity(frames * gt.dim());
    for _ in 0..frames {
        for c in 0..gt.dim() {
            // Box–Muller: rand alone has no normal distribution.
            let u1: f64 = rng.random_range(f64::EPSILON..1.0);
            let u2: f64 = rng.random_range(0.0..1.0);
            let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            data.push((mean[c] + std[c] * z) as f32);
        }
    }
    Features::new(data, frames, gt.dim()).unwrap()
}
