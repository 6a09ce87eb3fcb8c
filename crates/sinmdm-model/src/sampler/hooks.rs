//! The sampling hooks: the applications' two (MODEL.md §3, §5), (A) the x̂0 blend with a soft
//! keep-mask K and a reference y, `x̂0 ← x̂0⊙(1−K) + y⊙K` (before the posterior mean), and (B)
//! ILVR, `x ← x − φ(x) + φ(√ᾱ_i y + √(1−ᾱ_i) ε′)` after a step, with the factor-2 temporal
//! low-pass φ = U∘D of §5.5; and two projections of x̂0 onto valid values, applied before (A):
//! (D) row-6D groups orthonormalized, then (C) per-channel bounds. Everything is host f32 on
//! `[N, C, F]` batches whose items share the `[C, F]` mask and reference.

use crate::error::{Error, Result};
use crate::features::Features;

/// Hook (A): keep the parts of a reference motion where the soft mask K is 1.
#[derive(Clone, Debug, PartialEq)]
pub struct KeepMask {
    mask: Features,
    reference: Features,
}

impl KeepMask {
    /// `mask` K (values in [0, 1]; 1 = take from `reference`) and the reference y, both `[C, F]`.
    pub fn new(mask: Features, reference: Features) -> Result<Self> {
        if !mask.same_shape(&reference) {
            return Err(Error::Invalid(format!(
                "keep-mask {}×{} and reference {}×{} differ in shape",
                mask.channels(),
                mask.frames(),
                reference.channels(),
                reference.frames()
            )));
        }
        if let Some(bad) = mask.data().iter().find(|v| !(0.0..=1.0).contains(*v)) {
            return Err(Error::Invalid(format!(
                "keep-mask values must lie in [0, 1], found {bad}"
            )));
        }
        Ok(Self { mask, reference })
    }

    /// The mask K.
    pub fn mask(&self) -> &Features {
        &self.mask
    }

    /// The reference y.
    pub fn reference(&self) -> &Features {
        &self.reference
    }

    /// Blends every `[C, F]` item of `x0_hat` (`[N, C, F]`, flattened) in place, in the
    /// reference's order `x̂0·(1−K) + y·K`.
    pub fn apply(&self, x0_hat: &mut [f32]) {
        let k = self.mask.data();
        let y = self.reference.data();
        for item in x0_hat.chunks_mut(k.len()) {
            for ((v, &k), &y) in item.iter_mut().zip(k).zip(y) {
                *v = *v * (1.0 - k) + y * k;
            }
        }
    }
}

/// Hook (C): clamp every channel of x̂0 to a closed range, at every step.
///
/// The reference samples unclipped (`clip_denoised = False`), so a channel with a known range —
/// a contact label in [0, 1], a zero pad — drifts out of it (the official code produced contact
/// values from −0.22 to 1.21). Clamping the prediction is DDPM's `clip_denoised` with
/// per-channel limits: the last step returns x̂0, so the sample lies in the ranges.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelBounds {
    lo: Vec<f32>,
    hi: Vec<f32>,
    /// The channels with at least one finite limit, found once (apply runs every step).
    bounded: Vec<usize>,
}

impl ChannelBounds {
    /// Per-channel limits `lo[c] ≤ hi[c]` (infinite for an unbounded channel).
    pub fn new(lo: Vec<f32>, hi: Vec<f32>) -> Result<Self> {
        if lo.len() != hi.len() {
            return Err(Error::Invalid(format!(
                "channel bounds: {} lower and {} upper limits",
                lo.len(),
                hi.len()
            )));
        }
        let ordered = |c: usize| lo[c].partial_cmp(&hi[c]).is_some_and(|o| o.is_le());
        if let Some(c) = (0..lo.len()).find(|&c| !ordered(c)) {
            return Err(Error::Invalid(format!(
                "channel bounds: channel {c} needs lower limit {} ≤ upper limit {}",
                lo[c], hi[c]
            )));
        }
        let bounded = (0..lo.len())
            .filter(|&c| lo[c].is_finite() || hi[c].is_finite())
            .collect();
        Ok(Self { lo, hi, bounded })
    }

    /// Number of channels C.
    pub fn channels(&self) -> usize {
        self.lo.len()
    }

    /// Clamps every `[C, F]` item of `x0_hat` (`[N, C, F]`, flattened, `frames` = F) in place.
    pub fn apply(&self, x0_hat: &mut [f32], frames: usize) {
        for item in x0_hat.chunks_mut(self.lo.len() * frames) {
            for &c in &self.bounded {
                let (lo, hi) = (self.lo[c], self.hi[c]);
                for v in &mut item[c * frames..(c + 1) * frames] {
                    *v = v.clamp(lo, hi);
                }
            }
        }
    }
}

/// Hook (D): replace every row-6D group of x̂0 by the rotation it decodes to, at every step.
///
/// Gram–Schmidt on rows, the same map as decoding's `Rot6::try_to_mat3` in sinmdm-motion (which
/// this crate does not depend on; MOTION.md §3): `a = r₀/‖r₀‖`, `b = normalize(r₁ − (a·r₁)a)`
/// (= `(a×r₁)/‖a×r₁‖ × a`); a group too degenerate to orthonormalize (‖r₀‖ or ‖a×r₁‖ < 1e-8, or
/// NaN) is left as it is, where decoding falls back to the identity.
#[derive(Clone, Debug, PartialEq)]
pub struct Rot6Projection {
    offsets: Vec<usize>,
}

impl Rot6Projection {
    /// The first channels of the row-6D groups (each covers `offset..offset + 6`).
    pub fn new(offsets: Vec<usize>) -> Self {
        Self { offsets }
    }

    /// The channels the groups need: one past the last group's last channel (0 for none).
    pub fn channels_needed(&self) -> usize {
        self.offsets.iter().map(|o| o + 6).max().unwrap_or(0)
    }

    /// Projects every `[C, F]` item of `x0_hat` (`[N, C, F]`, flattened) in place.
    pub fn apply(&self, x0_hat: &mut [f32], channels: usize, frames: usize) {
        for item in x0_hat.chunks_mut(channels * frames) {
            for &o in &self.offsets {
                let group = &mut item[o * frames..(o + 6) * frames];
                for t in 0..frames {
                    let v: [f32; 6] = std::array::from_fn(|k| group[k * frames + t]);
                    let n0 = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                    if n0.is_nan() || n0 < 1e-8 {
                        continue;
                    }
                    let a = [v[0] / n0, v[1] / n0, v[2] / n0];
                    let d = a[0] * v[3] + a[1] * v[4] + a[2] * v[5];
                    let r = [v[3] - d * a[0], v[4] - d * a[1], v[5] - d * a[2]];
                    let n1 = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                    if n1.is_nan() || n1 < 1e-8 {
                        continue;
                    }
                    let out = [a[0], a[1], a[2], r[0] / n1, r[1] / n1, r[2] / n1];
                    for (k, value) in out.into_iter().enumerate() {
                        group[k * frames + t] = value;
                    }
                }
            }
        }
    }
}

/// Hook (B): ILVR low-frequency guidance towards a reference motion.
#[derive(Clone, Debug, PartialEq)]
pub struct Ilvr {
    reference: Features,
    last_guided: usize,
}

/// [R] guides the steps with original timestep > 20 and leaves the last 21 unconstrained.
pub const ILVR_LAST_FREE_STEP: usize = 20;

impl Ilvr {
    /// Guidance towards `reference` `[C, F]`; F must be even (the factor-2 low-pass).
    pub fn new(reference: Features) -> Result<Self> {
        if !reference.frames().is_multiple_of(2) {
            return Err(Error::Invalid(format!(
                "ILVR needs an even number of frames, the reference has {}",
                reference.frames()
            )));
        }
        Ok(Self {
            reference,
            last_guided: ILVR_LAST_FREE_STEP,
        })
    }

    /// The reference y.
    pub fn reference(&self) -> &Features {
        &self.reference
    }

    /// Whether the step with original timestep `t` is guided (`t > 20`).
    pub fn guides(&self, timestep: usize) -> bool {
        timestep > self.last_guided
    }

    /// Applies `x ← x − φ(x) + φ(a·y + s·ε′)` to every item of `x` (`[N, C, F]`, flattened), with
    /// `a = √ᾱ_i`, `s = √(1−ᾱ_i)` (f32) and fresh noise `eps` of the same length as `x`.
    pub fn apply(&self, x: &mut [f32], sqrt_ab: f32, sqrt_1mab: f32, eps: &[f32]) {
        let frames = self.reference.frames();
        let y = self.reference.data();
        let item_len = y.len();
        let mut noisy = vec![0f32; frames];
        let mut low_x = vec![0f32; frames];
        let mut low_y = vec![0f32; frames];
        for (item, eps_item) in x.chunks_mut(item_len).zip(eps.chunks(item_len)) {
            for ((row, eps_row), y_row) in item
                .chunks_mut(frames)
                .zip(eps_item.chunks(frames))
                .zip(y.chunks(frames))
            {
                for ((n, &yv), &e) in noisy.iter_mut().zip(y_row).zip(eps_row) {
                    *n = sqrt_ab * yv + sqrt_1mab * e;
                }
                low_pass(row, &mut low_x);
                low_pass(&noisy, &mut low_y);
                for ((v, &lx), &ly) in row.iter_mut().zip(&low_x).zip(&low_y) {
                    *v = *v - lx + ly;
                }
            }
        }
    }
}

/// D: bilinear ×½ (align_corners = False) of one even-length row, `D(x)[k] = (x[2k]+x[2k+1])/2`.
pub fn downsample2(x: &[f32]) -> Vec<f32> {
    x.chunks_exact(2).map(|p| 0.5 * p[0] + 0.5 * p[1]).collect()
}

/// U: bilinear ×2 (align_corners = False) of one row of n values:
/// `U(z)[2k] = 0.25 z[max(k−1,0)] + 0.75 z[k]`, `U(z)[2k+1] = 0.75 z[k] + 0.25 z[min(k+1,n−1)]`.
pub fn upsample2(z: &[f32]) -> Vec<f32> {
    let n = z.len();
    let mut out = Vec::with_capacity(2 * n);
    for k in 0..n {
        if k == 0 {
            // PyTorch clamps the negative source coordinate to 0: the weight is all on z[0].
            out.push(z[0]);
        } else {
            out.push(0.25 * z[k - 1] + 0.75 * z[k]);
        }
        out.push(0.75 * z[k] + 0.25 * z[(k + 1).min(n - 1)]);
    }
    out
}

/// φ = U∘D of one even-length row, written into `out`.
pub fn low_pass(x: &[f32], out: &mut [f32]) {
    out.copy_from_slice(&upsample2(&downsample2(x)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rot6_projection_orthonormalizes_rows_and_spares_the_rest() {
        // One item, C = 8 (a 6D group at channel 1, free channels 0 and 7), F = 3 frames.
        let (c, f) = (8, 3);
        let frame_values = [
            [2.0, 0.0, 0.0, 1.0, 3.0, 0.0],  // r0 scaled, r1 leaning on r0
            [0.6, 0.8, 0.0, -0.8, 0.6, 0.0], // already a rotation: unchanged
            [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],  // r0 = 0: degenerate, left as is
        ];
        let mut x = vec![0f32; c * f];
        for (t, v) in frame_values.iter().enumerate() {
            x[t] = 7.0 + t as f32;
            x[7 * f + t] = -(t as f32);
            for k in 0..6 {
                x[(1 + k) * f + t] = v[k];
            }
        }
        let p = Rot6Projection::new(vec![1]);
        assert_eq!(p.channels_needed(), 7);
        p.apply(&mut x, c, f);
        let group = |t: usize| -> Vec<f32> { (0..6).map(|k| x[(1 + k) * f + t]).collect() };
        assert_eq!(group(0), vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let g1 = group(1);
        for (a, b) in g1.iter().zip(&frame_values[1]) {
            assert!((a - b).abs() < 1e-6, "{g1:?}");
        }
        assert_eq!(group(2), frame_values[2].to_vec());
        assert_eq!((x[0], x[1], x[2]), (7.0, 8.0, 9.0));
        assert_eq!((x[7 * f], x[7 * f + 2]), (0.0, -2.0));
        // A NaN group is left alone too (decoding's guard), not spread into NaN rows.
        let mut nan = vec![f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0];
        Rot6Projection::new(vec![0]).apply(&mut nan, 6, 1);
        assert!(nan[0].is_nan() && nan[1..] == [0.0, 0.0, 0.0, 1.0, 0.0]);
        // A general group: unit rows, orthogonal, row 0 keeps its direction.
        let mut y = vec![0.3f32, -1.2, 0.5, 0.9, 0.1, 0.7];
        Rot6Projection::new(vec![0]).apply(&mut y, 6, 1);
        let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(u, v)| u * v).sum::<f32>();
        assert!((dot(&y[..3], &y[..3]) - 1.0).abs() < 1e-6);
        assert!((dot(&y[3..], &y[3..]) - 1.0).abs() < 1e-6);
        assert!(dot(&y[..3], &y[3..]).abs() < 1e-6);
        assert!((y[0] / y[1] - 0.3 / -1.2).abs() < 1e-6);
    }

    #[test]
    fn down_and_up_by_hand() {
        let x = [1.0f32, 3.0, 2.0, 6.0, -4.0, 0.0];
        let d = downsample2(&x);
        assert_eq!(d, vec![2.0, 4.0, -2.0]);
        let u = upsample2(&d);
        // 2k:   k=0 → 2;  k=1 → .25·2 + .75·4 = 3.5;  k=2 → .25·4 + .75·(−2) = −0.5
        // 2k+1: k=0 → .75·2 + .25·4 = 2.5;  k=1 → .75·4 + .25·(−2) = 2.5;  k=2 → −2
        assert_eq!(u, vec![2.0, 2.5, 3.5, 2.5, -0.5, -2.0]);
        let mut lp = [0f32; 6];
        low_pass(&x, &mut lp);
        assert_eq!(lp.to_vec(), u);
    }

    #[test]
    fn low_pass_keeps_constants_and_kills_alternation() {
        let mut out = [0f32; 8];
        low_pass(&[3.0; 8], &mut out);
        assert_eq!(out, [3.0; 8]);
        low_pass(&[1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0], &mut out);
        assert_eq!(out, [0.0; 8]);
    }

    #[test]
    fn ilvr_with_clean_reference_replaces_low_frequencies() {
        // With √ᾱ = 1 and no noise, x − φ(x) + φ(y): the low band becomes y's.
        let y = Features::new(1, 4, vec![1.0, 1.0, 5.0, 5.0]).unwrap();
        let ilvr = Ilvr::new(y).unwrap();
        let mut x = vec![0.0f32, 0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0]; // two items
        ilvr.apply(&mut x, 1.0, 0.0, &[0.0; 8]);
        let mut ly = [0f32; 4];
        low_pass(&[1.0, 1.0, 5.0, 5.0], &mut ly);
        assert_eq!(&x[..4], &ly);
        assert_eq!(&x[4..], &ly); // constants are all low band
        assert!(ilvr.guides(21) && !ilvr.guides(20));
        assert!(Ilvr::new(Features::zeros(1, 5).unwrap()).is_err());
    }

    #[test]
    fn keep_mask_blends() {
        let k = Features::new(1, 3, vec![1.0, 0.5, 0.0]).unwrap();
        let y = Features::new(1, 3, vec![10.0, 10.0, 10.0]).unwrap();
        let m = KeepMask::new(k, y).unwrap();
        let mut x0 = vec![2.0f32, 2.0, 2.0, 4.0, 4.0, 4.0];
        m.apply(&mut x0);
        assert_eq!(x0, vec![10.0, 6.0, 2.0, 10.0, 7.0, 4.0]);
        let bad = Features::new(1, 3, vec![1.5, 0.0, 0.0]).unwrap();
        assert!(KeepMask::new(bad, Features::zeros(1, 3).unwrap()).is_err());
        assert!(
            KeepMask::new(
                Features::zeros(1, 3).unwrap(),
                Features::zeros(1, 4).unwrap()
            )
            .is_err()
        );
    }
}
