//! Harmonization and style transfer with ILVR (MODEL.md §5.5): the model is trained on the
//! **style** clip, and sampling is steered so that the low temporal frequencies (the factor-2
//! low-pass φ = U∘D) follow a **content** motion y, on every guided step (original timestep
//! > 20); the last 21 steps are free, so the details come from the style.
//!
//! * Full style transfer: y is the whole content clip, truncated to an even length [R].
//! * Partial harmonization [P §5.2, X]: a region of the content (frame ranges and/or joints, the
//!   mask of [`super::compose::composition_mask`] with its ramps) is pasted onto a **base**
//!   motion, an unconstrained sample of the style model with the same seed and length:
//!   `y0 = base ⊙ (1 − K) + y ⊙ K`; ILVR then follows y0, which smooths the seams into the
//!   style. Every result of a batch follows the same y0.

use super::compose::{Composition, composition_mask};
use super::{AppOutput, Progress, Reference, Sampling, blend, decode_anchored, sample, truncate};
use crate::pipeline::{Error, Generator, Result};
use sinmdm_model::sampler::{Ilvr, SampleHooks};

/// Harmonizes `content` with the model's style: the whole content when `region` is `None`,
/// else only `region` of it pasted onto a base motion of the model (see the module header).
pub fn harmonize(
    generator: &Generator,
    content: &Reference,
    region: Option<&Composition>,
    sampling: &Sampling,
    progress: Progress,
) -> Result<AppOutput> {
    let frames = content.frames() & !1;
    if frames < 2 {
        return Err(Error::Invalid(format!(
            "harmonization: the content has {} frame(s) at the model rate; at least 2 are needed",
            content.frames()
        )));
    }
    let y = truncate(&content.features, frames)?;
    let (y0, keep) = match region {
        None => (y, None),
        Some(comp) => {
            let k = composition_mask(&generator.meta().representation, frames, comp)?;
            let base_sampling = Sampling {
                count: 1,
                ..*sampling
            };
            let base = sample(
                generator,
                frames,
                &base_sampling,
                SampleHooks::default(),
                &mut |_, _| {},
            )?;
            let base = base.into_iter().next().ok_or_else(|| {
                Error::Invalid("harmonization: the base sample came back empty".into())
            })?;
            (blend(&base, &y, &k)?, Some(k))
        }
    };
    let hooks = SampleHooks {
        keep: None,
        ilvr: Some(Ilvr::new(y0.clone())?),
        ..SampleHooks::default()
    };
    let features = sample(generator, frames, sampling, hooks, progress)?;
    let clips = features
        .iter()
        .map(|f| decode_anchored(generator, f, 0, content.ground(0)))
        .collect::<Result<_>>()?;
    Ok(AppOutput {
        features,
        clips,
        keep,
        reference: y0,
    })
}
