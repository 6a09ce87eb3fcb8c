//! In-betweening (MODEL.md §5.2): keep frame ranges of a reference, synthesize the gaps. The
//! output has the reference's length; every channel (root velocity and contacts included) of a
//! kept frame is kept, with the ramps of [`super::keep::temporal_keep`] inside the kept parts.
//!
//! Default ([R] `--prefix_end 0.25 --suffix_start 0.75`): with L frames, keep `[0, ⌊0.25L⌋)` and
//! `[⌊0.75L⌋, L)`. A mask that leaves no gap is rejected (it would return the input unchanged,
//! reference issue #16).

use super::keep::{INBETWEEN_RAMP, check_mask, temporal_keep, unite};
use super::{AppOutput, Progress, Reference, Sampling, decode_anchored, sample};
use crate::pipeline::{Error, Generator, Result};
use sinmdm_model::features::Features as ModelFeatures;
use sinmdm_model::sampler::{KeepMask, SampleHooks};
use std::ops::Range;

/// The default kept ranges for `frames` frames: `[0, s)` and `[e, L)` with `s = ⌊0.25L⌋`,
/// `e = ⌊0.75L⌋`; an error when `s ≥ e` (too short to leave a gap).
pub fn default_keep(frames: usize) -> Result<Vec<Range<usize>>> {
    let s = frames / 4;
    let e = frames * 3 / 4;
    if s >= e {
        return Err(Error::Invalid(format!(
            "in-betweening: a reference of {frames} frames is too short for the default gap \
             [⌊0.25·L⌋, ⌊0.75·L⌋) = [{s}, {e})"
        )));
    }
    Ok(vec![0..s, e..frames])
}

/// The in-betweening mask `[C, F]`: [`temporal_keep`] on every channel.
pub fn inbetween_mask(
    channels: usize,
    frames: usize,
    keep: &[Range<usize>],
) -> Result<ModelFeatures> {
    let k = unite(
        &temporal_keep(frames, keep, INBETWEEN_RAMP),
        &vec![0.0; channels],
    )?;
    check_mask(&k, "in-betweening")?;
    Ok(k)
}

/// Keeps `keep` (model frames; `None`: [`default_keep`]) of `reference` and synthesizes the rest.
pub fn inbetween(
    generator: &Generator,
    reference: &Reference,
    keep: Option<&[Range<usize>]>,
    sampling: &Sampling,
    progress: Progress,
) -> Result<AppOutput> {
    let frames = reference.frames();
    let keep = match keep {
        Some(k) => k.to_vec(),
        None => default_keep(frames)?,
    };
    let y = reference.features.clone();
    let k = inbetween_mask(y.channels(), frames, &keep)?;
    let hooks = SampleHooks {
        keep: Some(KeepMask::new(k.clone(), y.clone())?),
        ilvr: None,
        ..SampleHooks::default()
    };
    let features = sample(generator, frames, sampling, hooks, progress)?;
    let clips = features
        .iter()
        .map(|f| decode_anchored(generator, f, 0, reference.ground(0)))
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
    fn default_keep_follows_the_reference_fractions() {
        assert_eq!(default_keep(41).unwrap(), vec![0..10, 30..41]);
        assert_eq!(default_keep(4).unwrap(), vec![0..1, 3..4]);
        assert!(default_keep(1).is_err());
        let k = inbetween_mask(3, 41, &[0..10, 30..41]).unwrap();
        assert!((k.channel(2)[9] - 0.1).abs() < 1e-6);
        assert_eq!(k.channel(2)[30], 0.0);
        assert_eq!(k.channel(2)[40], 1.0);
        assert!(inbetween_mask(3, 41, std::slice::from_ref(&(0..41))).is_err());
    }
}
