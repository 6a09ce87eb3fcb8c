//! Spatial (joint-mask) composition (MODEL.md §5.4, §5.1): chosen joints follow a reference, the
//! model synthesizes the rest; optionally whole frame ranges are kept too, and `trajectory` keeps
//! the root path.
//!
//! The mask is built from the channel map [X] (`representation::channels_for_joints`): K_s = 1
//! on every slot of the selected joints (rotation, translation, contact; the root slot when the
//! root joint is selected). `trajectory` adds [R]'s trajectory-control channels: the root
//! joint's rotation slot and the root's ground velocities `v_x`, `v_z` (not its height). Frame
//! ranges add K_t with the in-betweening ramps, and `K = 1 − (1 − K_t)(1 − K_s)`.

use super::keep::{INBETWEEN_RAMP, check_mask, temporal_keep, unite};
use super::{AppOutput, Progress, Reference, Sampling, decode_anchored, sample};
use crate::pipeline::{Error, Generator, Result};
use sinmdm_model::features::Features as ModelFeatures;
use sinmdm_model::sampler::{KeepMask, SampleHooks};
use sinmdm_motion::representation::{RepresentationMeta, SlotKind, channels_for_joints};
use std::ops::Range;

/// What to take from the reference.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Composition {
    /// Joints (original skeleton indices) taken on every frame.
    pub joints: Vec<usize>,
    /// Keep the root path: root rotation and ground velocity.
    pub trajectory: bool,
    /// Frame ranges (model frames) taken whole.
    pub frames: Vec<Range<usize>>,
}

impl Composition {
    /// Whether nothing at all is taken.
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty() && !self.trajectory && self.frames.is_empty()
    }
}

/// [R]'s trajectory-control channels: the root joint's rotation slot and `v_x`, `v_z` of the root
/// slot.
pub fn trajectory_channels(meta: &RepresentationMeta) -> Vec<usize> {
    let root = meta.root_joint();
    let mut out = Vec::new();
    for slot in &meta.layout.slots {
        match slot.kind {
            SlotKind::Rotation { joint } if joint == root => {
                out.extend(slot.offset..slot.offset + 6);
            }
            SlotKind::Root => out.extend([slot.offset, slot.offset + 2]),
            _ => {}
        }
    }
    out.sort_unstable();
    out
}

/// The composition mask `[C, frames]` for the model's channel map `meta`.
pub fn composition_mask(
    meta: &RepresentationMeta,
    frames: usize,
    comp: &Composition,
) -> Result<ModelFeatures> {
    if comp.is_empty() {
        return Err(Error::Invalid(
            "composition: no joints, trajectory or frames to take from the reference".into(),
        ));
    }
    let mut channels = channels_for_joints(meta, &comp.joints);
    if comp.trajectory {
        channels.extend(trajectory_channels(meta));
    }
    let mut k_s = vec![0f32; meta.channels()];
    for c in channels {
        k_s[c] = 1.0;
    }
    let k_t = temporal_keep(frames, &comp.frames, INBETWEEN_RAMP);
    let k = unite(&k_t, &k_s)?;
    check_mask(&k, "composition")?;
    Ok(k)
}

/// Takes `comp` from `reference` and synthesizes the rest (output length = the reference's).
pub fn compose(
    generator: &Generator,
    reference: &Reference,
    comp: &Composition,
    sampling: &Sampling,
    progress: Progress,
) -> Result<AppOutput> {
    let frames = reference.frames();
    let y = reference.features.clone();
    let k = composition_mask(&generator.meta().representation, frames, comp)?;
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
