//! The training augmentation's temporal resize (MODEL.md §4.1): PyTorch's
//! `interpolate(mode="bicubic", align_corners=False)` applied along time only, i.e. an
//! independent 1-D cubic-convolution resampling (A = −0.75, half-pixel centres, edge-clamped
//! taps, no antialias) of each channel of a host `[C, F]` array, plus the per-step width draw
//! `w = 4·⌊round(F·r)/4⌋`.
//!
//! Float32 emulation: the source coordinate is computed as PyTorch does in float32 (scale =
//! f32(F_in)/f32(F_out), then the coordinate rounded once to f32), and weights and the 4-tap sum
//! are evaluated in f32 in PyTorch's order with fused multiply-adds; this matches the reference
//! vectors (`resize/`) to ~6e-7.

use crate::error::{Error, Result};
use crate::features::Features;

/// The cubic-convolution parameter of PyTorch's bicubic mode.
const A: f32 = -0.75;

/// Smallest width the augmentation draw returns (the reference would produce an empty clip).
pub const MIN_AUGMENT_WIDTH: usize = 4;

// PyTorch's CPU kernel is compiled with FMA contraction; fusing the same multiply-adds here
// brings the error against the vectors from 3.6e-6 down to 6e-7.

/// κ(x) for |x| ≤ 1 (PyTorch's `cubic_convolution1`), Horner form with fused multiply-adds.
fn cubic1(x: f32) -> f32 {
    ((A + 2.0).mul_add(x, -(A + 3.0)) * x).mul_add(x, 1.0)
}

/// κ(x) for 1 < |x| < 2 (PyTorch's `cubic_convolution2`), Horner form with fused multiply-adds.
fn cubic2(x: f32) -> f32 {
    A.mul_add(x, -5.0 * A)
        .mul_add(x, 8.0 * A)
        .mul_add(x, -4.0 * A)
}

/// One output frame's taps: the 4 clamped source indices and their weights.
#[derive(Clone, Copy, Debug)]
struct Taps {
    index: [usize; 4],
    weight: [f32; 4],
}

/// The taps of every output frame for a resize `f_in → f_out`.
fn taps(f_in: usize, f_out: usize) -> Vec<Taps> {
    let scale = f_in as f32 / f_out as f32;
    let last = f_in as i64 - 1;
    (0..f_out)
        .map(|j| {
            // s = (j + 0.5)·scale − 0.5 evaluated in double and rounded once to float32.
            let s = ((j as f64 + 0.5) * scale as f64 - 0.5) as f32;
            let i0 = (s.floor() as i64).min(last);
            let t = (s - i0 as f32).clamp(0.0, 1.0);
            let weight = [cubic2(t + 1.0), cubic1(t), cubic1(1.0 - t), cubic2(2.0 - t)];
            let index = [-1i64, 0, 1, 2].map(|m| (i0 + m).clamp(0, last) as usize);
            Taps { index, weight }
        })
        .collect()
}

/// Resamples every channel of `x` (`[C, F]`) to `frames` frames with PyTorch's bicubic rule.
/// `frames == x.frames()` returns an exact copy.
pub fn resize_bicubic(x: &Features, frames: usize) -> Result<Features> {
    if frames == 0 {
        return Err(Error::Invalid("cannot resize a motion to 0 frames".into()));
    }
    if frames == x.frames() {
        return Ok(x.clone());
    }
    let taps = taps(x.frames(), frames);
    let mut out = Vec::with_capacity(x.channels() * frames);
    for c in 0..x.channels() {
        let src = x.channel(c);
        out.extend(taps.iter().map(|tp| {
            // Sequential f32 accumulation, as PyTorch's separable kernel.
            let mut acc = src[tp.index[0]] * tp.weight[0];
            for k in 1..4 {
                acc = src[tp.index[k]].mul_add(tp.weight[k], acc);
            }
            acc
        }));
    }
    Features::new(x.channels(), frames, out)
}

/// The augmentation width `w = 4·⌊round(F·r)/4⌋` for a clip of `frames` frames and a factor
/// `r` (drawn from U(0.75, 1.25) by the trainer). `round` is half-to-even as Python's. Widths
/// below [`MIN_AUGMENT_WIDTH`] are raised to it.
pub fn augment_width(frames: usize, r: f64) -> usize {
    let rounded = (frames as f64 * r).round_ties_even().max(0.0) as usize;
    (4 * (rounded / 4)).max(MIN_AUGMENT_WIDTH)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(c: usize, f: usize) -> Features {
        let data = (0..c * f)
            .map(|k| ((k % f) as f32 * 0.37).sin() + (k / f) as f32)
            .collect();
        Features::new(c, f, data).unwrap()
    }

    #[test]
    fn same_width_is_the_identity() {
        let x = ramp(3, 17);
        assert_eq!(resize_bicubic(&x, 17).unwrap(), x);
        // The general path with scale 1 is exact too (weights 0, 1, 0, 0).
        let t = taps(17, 17);
        for (j, tp) in t.iter().enumerate() {
            assert_eq!(tp.weight, [0.0, 1.0, 0.0, 0.0]);
            assert_eq!(tp.index[1], j);
        }
    }

    #[test]
    fn weights_sum_to_one_and_constants_survive() {
        for (fi, fo) in [(100, 76), (100, 124), (7, 3), (3, 11)] {
            for tp in taps(fi, fo) {
                let s: f32 = tp.weight.iter().sum();
                assert!((s - 1.0).abs() < 1e-6, "{fi}->{fo}: weight sum {s}");
            }
        }
        let x = Features::new(2, 9, vec![2.5; 18]).unwrap();
        let y = resize_bicubic(&x, 13).unwrap();
        // f32 weights: a few ulps off.
        assert!(y.data().iter().all(|&v| (v - 2.5).abs() < 4e-6));
    }

    /// The MODEL.md §4.1 formula evaluated independently in f64.
    fn spec_resize(x: &[f32], w: usize) -> Vec<f64> {
        let f = x.len();
        let a = -0.75f64;
        let kappa = |d: f64| {
            let d = d.abs();
            if d <= 1.0 {
                (a + 2.0) * d.powi(3) - (a + 3.0) * d * d + 1.0
            } else if d < 2.0 {
                a * d.powi(3) - 5.0 * a * d * d + 8.0 * a * d - 4.0 * a
            } else {
                0.0
            }
        };
        (0..w)
            .map(|j| {
                let u = (j as f64 + 0.5) * f as f64 / w as f64 - 0.5;
                let i0 = u.floor();
                let tau = u - i0;
                (-1i64..=2)
                    .map(|m| {
                        let idx = (i0 as i64 + m).clamp(0, f as i64 - 1) as usize;
                        kappa(m as f64 - tau) * x[idx] as f64
                    })
                    .sum()
            })
            .collect()
    }

    #[test]
    fn matches_the_spec_formula() {
        let x = ramp(2, 23);
        for w in [8, 16, 20, 24, 36, 52] {
            let y = resize_bicubic(&x, w).unwrap();
            let mut worst = 0f64;
            for c in 0..2 {
                let want = spec_resize(x.channel(c), w);
                for (got, want) in y.channel(c).iter().zip(&want) {
                    worst = worst.max((*got as f64 - want).abs());
                }
            }
            println!("23 -> {w}: max abs err vs f64 formula {worst:e}");
            assert!(worst < 2e-5, "{w}: {worst}");
        }
    }

    #[test]
    fn augment_width_rule() {
        assert_eq!(augment_width(100, 1.0), 100);
        assert_eq!(augment_width(100, 0.75), 72);
        assert_eq!(augment_width(100, 1.2499), 124);
        assert_eq!(augment_width(101, 1.0), 100);
        // round half to even: 2.5 → 2, 10.5 → 10
        assert_eq!(augment_width(5, 0.5), 4);
        assert_eq!(augment_width(21, 0.5), 8);
        assert_eq!(augment_width(3, 0.75), MIN_AUGMENT_WIDTH);
        assert!(resize_bicubic(&ramp(1, 4), 0).is_err());
    }
}
