//! Keep-masks K (MODEL.md §5.1): `[C, F]` arrays in [0, 1], 1 where the sampled motion takes
//! the reference y, 0 where the model synthesizes. A mask is a temporal part K_t (per frame) and a
//! spatial part K_s (per channel), united as `K = 1 − (1 − K_t)(1 − K_s)` [X], which keeps soft
//! ramps soft.
//!
//! Ramps lie inside the kept parts. For in-betweening-style masks ([`temporal_keep`], [R]'s
//! slope 10): before a synthesized gap starting at g, `K[g−f] = f/10` for f = 1…9; after a gap
//! ending at g (first kept frame), `K[g+f] = f/10` for f = 0…9, so the first kept frame after a
//! gap is itself synthesized (K = 0), as in [R]. Where two ramps meet, the smaller value wins.

use crate::pipeline::{Error, Result};
use sinmdm_model::features::Features as ModelFeatures;
use std::ops::Range;

/// [R]'s in-betweening ramp length (frames).
pub const INBETWEEN_RAMP: usize = 10;

/// [R]'s expansion ramp length (frames).
pub const EXPANSION_RAMP: usize = 6;

/// Per-frame K_t for `frames` frames: 1 on the `kept` ranges (half-open, clamped), 0 elsewhere,
/// with ramps of `ramp` frames inside the kept parts at every boundary with a gap (see the
/// module header; `ramp` ≤ 1 gives a hard mask).
pub fn temporal_keep(frames: usize, kept: &[Range<usize>], ramp: usize) -> Vec<f32> {
    let mut hard = vec![false; frames];
    for r in kept {
        for k in hard.iter_mut().take(r.end.min(frames)).skip(r.start) {
            *k = true;
        }
    }
    let mut k: Vec<f32> = hard.iter().map(|&h| if h { 1.0 } else { 0.0 }).collect();
    let slope = ramp.max(1) as f32;
    for g in 0..frames {
        if hard[g] {
            continue;
        }
        // g is a gap frame: ramp the kept frames just before a gap start and after a gap end.
        if g > 0 && hard[g - 1] {
            for f in 1..ramp {
                let Some(i) = g.checked_sub(f) else { break };
                if !hard[i] {
                    break;
                }
                k[i] = k[i].min(f as f32 / slope);
            }
        }
        if g + 1 < frames && hard[g + 1] {
            for f in 0..ramp {
                let i = g + 1 + f;
                if i >= frames || !hard[i] {
                    break;
                }
                k[i] = k[i].min(f as f32 / slope);
            }
        }
    }
    k
}

/// Per-channel K_s for `channels` channels: 1 on `selected`, 0 elsewhere.
pub fn channel_keep(channels: usize, selected: &[usize]) -> Vec<f32> {
    let mut k = vec![0f32; channels];
    for &c in selected {
        if c < channels {
            k[c] = 1.0;
        }
    }
    k
}

/// The `[C, F]` mask `K = 1 − (1 − K_t[f])(1 − K_s[c])`.
pub fn unite(k_t: &[f32], k_s: &[f32]) -> Result<ModelFeatures> {
    let (frames, channels) = (k_t.len(), k_s.len());
    let mut data = Vec::with_capacity(channels * frames);
    for &ks in k_s {
        data.extend(k_t.iter().map(|&kt| 1.0 - (1.0 - kt) * (1.0 - ks)));
    }
    Ok(ModelFeatures::new(channels, frames, data)?)
}

/// Checks that a mask both keeps and synthesizes something, naming the application.
pub fn check_mask(k: &ModelFeatures, what: &str) -> Result<()> {
    if k.data().iter().all(|&v| v >= 1.0) {
        return Err(Error::Invalid(format!(
            "{what}: everything is kept from the reference, nothing is left to synthesize"
        )));
    }
    if k.data().iter().all(|&v| v <= 0.0) {
        return Err(Error::Invalid(format!(
            "{what}: nothing is kept from the reference"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inbetween_ramps_match_the_reference_rule() {
        // L = 40: s = 10, e = 30. [R]: K[s−f] = f/10 and K[e+f] = f/10, f = 0…9.
        let k = temporal_keep(40, &[0..10, 30..40], INBETWEEN_RAMP);
        for f in 0..10usize {
            let want = f as f32 / 10.0;
            if f > 0 {
                assert_eq!(k[10 - f], want, "before the gap, f = {f}");
            }
            assert_eq!(k[30 + f], want, "after the gap, f = {f}");
        }
        assert!(k[10..30].iter().all(|&v| v == 0.0));
        // Frame 0 is out of the ramp (f = 10): fully kept.
        assert_eq!(k[0], 1.0);
    }

    #[test]
    fn short_kept_parts_take_the_smaller_ramp() {
        // A 4-frame kept island between two gaps: ramps from both sides meet.
        let k = temporal_keep(12, std::slice::from_ref(&(4..8)), INBETWEEN_RAMP);
        assert_eq!(&k[4..8], &[0.0, 0.1, 0.2, 0.1]);
        assert_eq!(k[3], 0.0);
        assert_eq!(k[8], 0.0);
    }

    #[test]
    fn union_of_temporal_and_spatial() {
        let k = unite(&[0.0, 0.5, 1.0], &[0.0, 1.0]).unwrap();
        assert_eq!(k.channel(0), &[0.0, 0.5, 1.0]);
        assert_eq!(k.channel(1), &[1.0, 1.0, 1.0]);
        assert!(check_mask(&k, "test").is_ok());
        let all = unite(&[1.0; 3], &[0.0; 2]).unwrap();
        assert!(
            check_mask(&all, "test")
                .unwrap_err()
                .to_string()
                .contains("nothing is left")
        );
        let none = unite(&[0.0; 3], &[0.0; 2]).unwrap();
        assert!(
            check_mask(&none, "test")
                .unwrap_err()
                .to_string()
                .contains("nothing is kept")
        );
    }
}
