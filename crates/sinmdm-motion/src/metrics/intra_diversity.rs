//! Intra diversity and its difference to the GT (`METRICS.md` §7): how different two random
//! 15-frame windows of one motion are, `‖S[o₁ : o₁+15] − S[o₂ : o₂+15]‖_F / 15`, for each sample
//! and for the GT, and `diff_i = |intra_i − gt_intra_i|` (the table's "Intra Div. Diff.").
//!
//! Conventions: sample offsets are drawn from `U{0 … L−16}`, GT offsets from `U{0 … M−17}`
//! (the reference's `randint(M − 16)`). The reference uses numpy after `fixseed`, which cannot
//! be reproduced here; [`IntraOffsets::seeded`] uses ChaCha8 seeded with `seed_from_u64(seed)`,
//! drawing all sample pairs first (sample 0's o₁, o₂, sample 1's, …), then all GT pairs.
//! For parity, pass the reference's offsets to [`intra_diversity`]. `o₁ = o₂` is allowed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::inter_diversity::frobenius_distance;
use super::{Features, MetricsError, Result};

/// Window length of intra diversity.
pub const INTRA_WINDOW: usize = 15;

/// The window-start pairs, one `[o₁, o₂]` per sample, for the samples and for the GT.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IntraOffsets {
    /// `[o₁, o₂]` inside sample i.
    pub sample: Vec<[usize; 2]>,
    /// `[o₁′, o₂′]` inside the GT, for sample i.
    pub gt: Vec<[usize; 2]>,
}

impl IntraOffsets {
    /// Draws the offsets with ChaCha8 from `seed` for samples of the given lengths and a GT of
    /// `gt_frames` frames. Needs every sample ≥ 16 frames and the GT ≥ 17 frames.
    pub fn seeded(seed: u64, sample_frames: &[usize], gt_frames: usize) -> Result<Self> {
        if let Some(&l) = sample_frames.iter().find(|&&l| l <= INTRA_WINDOW) {
            return Err(MetricsError::TooShort {
                what: "sample",
                frames: l,
                needed: INTRA_WINDOW + 1,
            });
        }
        if gt_frames <= INTRA_WINDOW + 1 {
            return Err(MetricsError::TooShort {
                what: "GT",
                frames: gt_frames,
                needed: INTRA_WINDOW + 2,
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sample = sample_frames
            .iter()
            .map(|&l| {
                let bound = l - INTRA_WINDOW;
                [rng.random_range(0..bound), rng.random_range(0..bound)]
            })
            .collect();
        let gt_bound = gt_frames - INTRA_WINDOW - 1;
        let gt = (0..sample_frames.len())
            .map(|_| [rng.random_range(0..gt_bound), rng.random_range(0..gt_bound)])
            .collect();
        Ok(Self { sample, gt })
    }
}

/// Intra diversity of every sample, its GT counterpart and their difference.
#[derive(Debug, Clone, PartialEq)]
pub struct IntraDiversity {
    /// `intra_i` per sample.
    pub intra: Vec<f64>,
    /// `gt_intra_i` per sample (the GT with that sample's GT offsets).
    pub gt_intra: Vec<f64>,
    /// `|intra_i − gt_intra_i|` per sample.
    pub diff: Vec<f64>,
    /// The offsets used.
    pub offsets: IntraOffsets,
}

/// Intra diversity with explicit offsets (e.g. the reference's, for parity).
pub fn intra_diversity(
    gt: &Features,
    samples: &[Features],
    offsets: &IntraOffsets,
) -> Result<IntraDiversity> {
    if samples.is_empty() {
        return Err(MetricsError::Empty { what: "samples" });
    }
    for (what, len) in [
        ("sample offsets", offsets.sample.len()),
        ("GT offsets", offsets.gt.len()),
    ] {
        if len != samples.len() {
            return Err(MetricsError::LengthMismatch {
                what,
                expected: samples.len(),
                found: len,
            });
        }
    }
    let mut intra = Vec::with_capacity(samples.len());
    let mut gt_intra = Vec::with_capacity(samples.len());
    for (i, s) in samples.iter().enumerate() {
        if s.dim() != gt.dim() {
            return Err(MetricsError::DimMismatch {
                what: "intra diversity sample",
                expected: gt.dim(),
                found: s.dim(),
            });
        }
        intra.push(window_pair_distance(s, offsets.sample[i])?);
        gt_intra.push(window_pair_distance(gt, offsets.gt[i])?);
    }
    let diff = intra
        .iter()
        .zip(&gt_intra)
        .map(|(a, b)| (a - b).abs())
        .collect();
    Ok(IntraDiversity {
        intra,
        gt_intra,
        diff,
        offsets: offsets.clone(),
    })
}

/// Intra diversity with offsets drawn by [`IntraOffsets::seeded`].
pub fn intra_diversity_seeded(
    gt: &Features,
    samples: &[Features],
    seed: u64,
) -> Result<IntraDiversity> {
    let lengths: Vec<usize> = samples.iter().map(Features::frames).collect();
    let offsets = IntraOffsets::seeded(seed, &lengths, gt.frames())?;
    intra_diversity(gt, samples, &offsets)
}

/// `‖x[o₁ : o₁+15] − x[o₂ : o₂+15]‖_F / 15`.
fn window_pair_distance(x: &Features, [o1, o2]: [usize; 2]) -> Result<f64> {
    for o in [o1, o2] {
        if o + INTRA_WINDOW > x.frames() {
            return Err(MetricsError::OffsetOutOfRange {
                offset: o,
                window: INTRA_WINDOW,
                frames: x.frames(),
            });
        }
    }
    let d = x.dim();
    let a = &x.as_slice()[o1 * d..(o1 + INTRA_WINDOW) * d];
    let b = &x.as_slice()[o2 * d..(o2 + INTRA_WINDOW) * d];
    Ok(frobenius_distance(a, b) / INTRA_WINDOW as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests_support::wavy_motion;

    #[test]
    fn explicit_offsets_give_the_window_distance() {
        // Channel value = frame index: windows o₁, o₂ differ by |o₁ − o₂| everywhere.
        let gt = Features::from_fn(40, 2, |t, _| t as f32).unwrap();
        let s = Features::from_fn(50, 2, |t, _| 2.0 * t as f32).unwrap();
        let offsets = IntraOffsets {
            sample: vec![[0, 3]],
            gt: vec![[10, 10]],
        };
        let r = intra_diversity(&gt, std::slice::from_ref(&s), &offsets).unwrap();
        let expect = 6.0 * (30.0f64).sqrt() / 15.0;
        assert!((r.intra[0] - expect).abs() < 1e-12);
        assert_eq!(r.gt_intra[0], 0.0);
        assert_eq!(r.diff[0], r.intra[0]);
        let bad = IntraOffsets {
            sample: vec![[36, 0]],
            gt: vec![[0, 0]],
        };
        assert!(matches!(
            intra_diversity(&gt, std::slice::from_ref(&s), &bad),
            Err(MetricsError::OffsetOutOfRange { offset: 36, .. })
        ));
    }

    #[test]
    fn seeded_offsets_are_reproducible_and_in_range() {
        let a = IntraOffsets::seeded(10, &[16, 80, 80], 17).unwrap();
        let b = IntraOffsets::seeded(10, &[16, 80, 80], 17).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.sample[0], [0, 0]);
        assert_eq!(a.gt.iter().flatten().copied().max(), Some(0));
        let many = IntraOffsets::seeded(3, &[100; 200], 60).unwrap();
        assert!(many.sample.iter().flatten().all(|&o| o <= 100 - 16));
        assert!(many.gt.iter().flatten().all(|&o| o <= 60 - 17));
        // The whole range is reachable.
        assert_eq!(many.sample.iter().flatten().copied().max(), Some(84));
        assert!(IntraOffsets::seeded(1, &[80], 16).is_err());
        let gt = wavy_motion(40, 3, 0.0);
        let r = intra_diversity_seeded(&gt, &[wavy_motion(80, 3, 0.5)], 7).unwrap();
        assert!(r.intra[0].is_finite() && r.gt_intra[0].is_finite());
    }
}
