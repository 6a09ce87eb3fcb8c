//! Motion expansion (MODEL.md §5.3): synthesize `before` frames ahead of a reference and `after`
//! frames behind it; the reference itself is kept. Output length `before + L + after`.
//!
//! As in [R], the reference is padded with copies of its first frame (prefix) and of its
//! second-to-last frame (suffix; the last frame when L = 1) with the root ground velocity zeroed;
//! their values only matter where K > 0. K is 0 on the padding and 1 on the reference with [R]'s
//! slope-6 ramps inside it: `K[p+f] = f/6` and `K[p+L−f] = f/6`, f = 0…5 — applied only at a
//! boundary that has padding on its other side [X] ([R] always pads both sides). The default
//! lengths are [R]'s `⌊0.15·L⌋` on each side ([`Expansion::paper`]).

use super::keep::{EXPANSION_RAMP, check_mask};
use super::{AppOutput, Progress, Reference, Sampling, decode_anchored, root_slot_offset, sample};
use crate::pipeline::{Error, Generator, Result};
use sinmdm_model::features::Features as ModelFeatures;
use sinmdm_model::sampler::{KeepMask, SampleHooks};

/// How many frames to add (model frames).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Expansion {
    /// Frames synthesized before the reference.
    pub before: usize,
    /// Frames synthesized after the reference.
    pub after: usize,
}

impl Expansion {
    /// [R]'s default for a reference of `frames` frames: `⌊0.15·L⌋` on each side.
    pub fn paper(frames: usize) -> Expansion {
        let n = frames * 15 / 100;
        Expansion {
            before: n,
            after: n,
        }
    }

    /// Total output frames for a reference of `frames` frames.
    pub fn total(&self, frames: usize) -> usize {
        self.before + frames + self.after
    }
}

/// The padded reference `[C, p + L + q]` (see the module header); `root` is the first channel of
/// the root slot, whose `v_x` (`root`) and `v_z` (`root + 2`) are zeroed in the padding.
pub fn padded_reference(y: &ModelFeatures, root: usize, exp: &Expansion) -> Result<ModelFeatures> {
    let (c, l) = (y.channels(), y.frames());
    let total = exp.total(l);
    let tail = l.saturating_sub(2);
    let mut data = Vec::with_capacity(c * total);
    for ch in 0..c {
        let row = y.channel(ch);
        let zeroed = ch == root || ch == root + 2;
        let first = if zeroed { 0.0 } else { row[0] };
        let last = if zeroed { 0.0 } else { row[tail] };
        data.extend(std::iter::repeat_n(first, exp.before));
        data.extend_from_slice(row);
        data.extend(std::iter::repeat_n(last, exp.after));
    }
    Ok(ModelFeatures::new(c, total, data)?)
}

/// The expansion mask `[C, p + L + q]` (see the module header).
pub fn expansion_mask(channels: usize, frames: usize, exp: &Expansion) -> Result<ModelFeatures> {
    let (p, l) = (exp.before, frames);
    let total = exp.total(l);
    let mut k = vec![0f32; total];
    k[p..p + l].fill(1.0);
    let slope = EXPANSION_RAMP as f32;
    for f in 0..EXPANSION_RAMP {
        let v = f as f32 / slope;
        if p > 0 && f < l {
            k[p + f] = k[p + f].min(v);
        }
        if exp.after > 0 && f >= 1 && f <= l {
            let i = p + l - f;
            k[i] = k[i].min(v);
        }
    }
    let data = (0..channels).flat_map(|_| k.iter().copied()).collect();
    let mask = ModelFeatures::new(channels, total, data)?;
    check_mask(&mask, "expansion")?;
    Ok(mask)
}

/// Expands `reference` by `exp` frames on each side.
pub fn expand(
    generator: &Generator,
    reference: &Reference,
    exp: &Expansion,
    sampling: &Sampling,
    progress: Progress,
) -> Result<AppOutput> {
    if exp.before == 0 && exp.after == 0 {
        return Err(Error::Invalid(
            "expansion: both the prefix and the suffix are 0 frames; nothing to synthesize".into(),
        ));
    }
    let root = root_slot_offset(generator)?;
    let y = padded_reference(&reference.features, root, exp)?;
    let k = expansion_mask(y.channels(), reference.frames(), exp)?;
    let hooks = SampleHooks {
        keep: Some(KeepMask::new(k.clone(), y.clone())?),
        ilvr: None,
        ..SampleHooks::default()
    };
    let features = sample(generator, y.frames(), sampling, hooks, progress)?;
    // The first reference frame sits where the reference starts.
    let clips = features
        .iter()
        .map(|f| decode_anchored(generator, f, exp.before, reference.ground(0)))
        .collect::<Result<_>>()?;
    Ok(AppOutput {
        features,
        clips,
        keep: Some(k),
        reference: y,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_and_padding_follow_the_reference_rule() {
        let exp = Expansion::paper(41);
        assert_eq!(
            exp,
            Expansion {
                before: 6,
                after: 6
            }
        );
        let k = expansion_mask(2, 41, &exp).unwrap();
        let row = k.channel(1);
        assert_eq!(row.len(), 53);
        assert!(row[..6].iter().all(|&v| v == 0.0));
        for f in 0..6 {
            assert_eq!(row[6 + f], f as f32 / 6.0);
        }
        for f in 1..6 {
            assert_eq!(row[47 - f], f as f32 / 6.0);
        }
        assert_eq!(row[30], 1.0);
        assert!(row[47..].iter().all(|&v| v == 0.0));
        // Prefix only: no ramp at the end.
        let k = expansion_mask(
            1,
            10,
            &Expansion {
                before: 3,
                after: 0,
            },
        )
        .unwrap();
        assert_eq!(k.channel(0)[12], 1.0);

        let y = ModelFeatures::new(2, 3, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        let p = padded_reference(
            &y,
            0,
            &Expansion {
                before: 2,
                after: 1,
            },
        )
        .unwrap();
        assert_eq!(p.channel(0), &[0.0, 0.0, 1.0, 2.0, 3.0, 0.0]);
        assert_eq!(p.channel(1), &[4.0, 4.0, 4.0, 5.0, 6.0, 5.0]);
    }
}
