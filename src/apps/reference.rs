//! A reference clip for the applications (MODEL.md §5.1): a clip on the **model's** skeleton,
//! resampled to the model frame rate and encoded with the model's channel map, so that its
//! features line up channel for channel with what the model samples.
//!
//! Conventions: the reference may be any clip of the same skeleton (same joint names in the same
//! order, same parents, same channel lists); rest offsets may differ. A different skeleton is an
//! error naming the first difference ([`check_skeleton`]). Encoding uses the model's layout
//! ([`encode_with_meta`]): the model's contact joints and speed threshold, and its translation
//! slots; a translation slot the reference does not animate holds its rest offset, and a joint
//! the reference translates but the model has no slot for is reported and held at rest.

use super::truncate;
use crate::pipeline::{Error, MotionMeta, Result, features_to_model};
use sinmdm_model::features::Features as ModelFeatures;
use sinmdm_motion::mask::{FrameRanges, map_ranges};
use sinmdm_motion::metrics::Features as MotionFeatures;
use sinmdm_motion::representation::{
    self, EncodeOptions, LayoutKind, RepresentationMeta, SLOT_WIDTH, SlotKind,
};
use sinmdm_motion::{Clip, Skeleton};
use sinmdm_motion::{fk, resample};
use std::ops::Range;

/// Checks that `reference` is the model's skeleton: same joint count, and per joint the same
/// name, parent and channel list. The error names the first difference.
pub fn check_skeleton(model: &Skeleton, reference: &Skeleton) -> Result<()> {
    let intro = "the reference clip is not on the model's skeleton";
    let first = (0..model.len().min(reference.len())).find_map(|j| {
        let (m, r) = (model.joint(j), reference.joint(j));
        let name = |p: Option<usize>, s: &Skeleton| {
            p.map_or("none (root)".to_string(), |p| {
                format!("'{}'", s.joint(p).name)
            })
        };
        if m.name != r.name {
            Some(format!(
                "joint {j} is '{}' in the reference but '{}' in the model",
                r.name, m.name
            ))
        } else if m.parent != r.parent {
            Some(format!(
                "joint '{}' has parent {} in the reference but {} in the model",
                m.name,
                name(r.parent, reference),
                name(m.parent, model)
            ))
        } else if m.channels != r.channels {
            let list = |c: &[sinmdm_motion::Channel]| {
                c.iter().map(|c| c.bvh_name()).collect::<Vec<_>>().join(" ")
            };
            Some(format!(
                "joint '{}' has channels [{}] in the reference but [{}] in the model",
                m.name,
                list(&r.channels),
                list(&m.channels)
            ))
        } else {
            None
        }
    });
    let count = (model.len() != reference.len()).then(|| {
        format!(
            "the reference has {} joints, the model {}",
            reference.len(),
            model.len()
        )
    });
    match (count, first) {
        (None, None) => Ok(()),
        (Some(c), Some(f)) => Err(Error::Invalid(format!(
            "{intro}: {c}; first difference: {f}"
        ))),
        (Some(c), None) => Err(Error::Invalid(format!(
            "{intro}: {c} (the first {} agree)",
            model.len().min(reference.len())
        ))),
        (None, Some(f)) => Err(Error::Invalid(format!("{intro}: {f}"))),
    }
}

/// What [`encode_with_meta`] could not represent.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct EncodeReport {
    /// Joints the clip translates although the model has no translation slot for them (held at
    /// their rest offset by the model's representation).
    pub unrepresented_translations: Vec<usize>,
}

/// Encodes `clip` (metres, Y-up, already at the meta's frame rate, on the meta's skeleton) with
/// the channel map of `meta`: `[F, C]` features whose channel `c` means what it means to the
/// model.
pub fn encode_with_meta(
    clip: &Clip,
    meta: &RepresentationMeta,
) -> Result<(MotionFeatures, EncodeReport)> {
    check_skeleton(&meta.skeleton, &clip.skeleton)?;
    let opts = EncodeOptions {
        layout: meta.kind,
        contact_joints: match meta.kind {
            LayoutKind::Generic => Some(meta.contacts.joints.clone()),
            LayoutKind::Mixamo => None,
        },
        contact_speed_mps: meta.contacts.speed_mps,
        allow_collapse: meta
            .reduction
            .as_ref()
            .is_some_and(|r| !r.collapsed.is_empty()),
    };
    let (own, own_meta) = representation::encode(clip, &opts)?;
    if own_meta.layout == meta.layout {
        return Ok((own, EncodeReport::default()));
    }
    // Only the translation slots can differ (they follow the animation): copy slot by slot.
    let frames = own.frames();
    let c = meta.channels();
    let mut data = vec![0f32; frames * c];
    for slot in &meta.layout.slots {
        let found = own_meta.layout.slots.iter().find(|s| s.kind == slot.kind);
        for t in 0..frames {
            let out = &mut data[t * c + slot.offset..t * c + slot.offset + SLOT_WIDTH];
            match (found, slot.kind) {
                (Some(s), _) => {
                    out.copy_from_slice(&own.row(t)[s.offset..s.offset + SLOT_WIDTH]);
                }
                (None, SlotKind::Translation { joint }) => {
                    let p = clip.poses[t].translations[joint];
                    out[..3].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
                }
                (None, kind) => {
                    return Err(Error::Invalid(format!(
                        "the reference cannot fill the model's slot {kind:?}"
                    )));
                }
            }
        }
    }
    let unrepresented_translations = own_meta
        .layout
        .slots
        .iter()
        .filter_map(|s| match s.kind {
            SlotKind::Translation { joint }
                if !meta.layout.slots.iter().any(|m| m.kind == s.kind) =>
            {
                Some(joint)
            }
            _ => None,
        })
        .collect();
    let features = MotionFeatures::new(data, frames, c)?;
    Ok((
        features,
        EncodeReport {
            unrepresented_translations,
        },
    ))
}

/// A clip in the model's representation, ready to be kept, expanded or followed.
#[derive(Clone, Debug)]
pub struct Reference {
    /// The clip at the model frame rate (metres, Y-up).
    pub clip: Clip,
    /// Its model features `[C, F]`.
    pub features: ModelFeatures,
    /// The clip's own (nominal) frame rate, in which user frame ranges are given.
    pub source_fps: f64,
    /// The clip's frames before resampling.
    pub source_frames: usize,
    /// What the model's layout could not hold.
    pub report: EncodeReport,
    /// The ground position (x, z, metres) of the model's root joint per frame, which decoding
    /// integrates the root velocities from.
    pub root_path: Vec<representation::GroundPoint>,
}

impl Reference {
    /// Checks, resamples and encodes `clip` (metres, Y-up, any frame rate) for the model `meta`.
    pub fn new(meta: &MotionMeta, clip: &Clip) -> Result<Reference> {
        check_skeleton(&meta.representation.skeleton, &clip.skeleton)?;
        if clip.poses.is_empty() {
            return Err(Error::Invalid("the reference clip has no frames".into()));
        }
        let (resampled, report) = resample::resample(clip, meta.fps())?;
        let (features, enc) = encode_with_meta(&resampled, &meta.representation)?;
        let root = meta.representation.root_joint();
        let root_path = fk::world_positions(&resampled)
            .iter()
            .map(|p| representation::GroundPoint {
                x: p[root].x,
                z: p[root].z,
            })
            .collect();
        Ok(Reference {
            clip: resampled,
            features: features_to_model(&features)?,
            source_fps: report.source_fps,
            source_frames: report.source_frames,
            report: enc,
            root_path,
        })
    }

    /// Frames at the model frame rate.
    pub fn frames(&self) -> usize {
        self.features.frames()
    }

    /// The model root's ground position (x, z, metres) at frame `f` (clamped to the last).
    pub fn ground(&self, f: usize) -> representation::GroundPoint {
        self.root_path[f.min(self.root_path.len() - 1)]
    }

    /// User ranges in the reference's own frames or seconds → half-open model-frame ranges.
    pub fn model_ranges(&self, ranges: &FrameRanges) -> Result<Vec<Range<usize>>> {
        let own = ranges.resolve(self.source_fps, self.source_frames)?;
        let model_fps = 1.0 / self.clip.frame_time;
        Ok(map_ranges(
            &own,
            self.source_fps,
            self.source_frames,
            model_fps,
            self.frames(),
        )?)
    }

    /// The first `frames` frames of this reference.
    pub fn truncated(&self, frames: usize) -> Result<Reference> {
        let frames = frames.min(self.frames());
        let mut out = self.clone();
        out.features = truncate(&self.features, frames)?;
        out.clip.poses.truncate(frames);
        out.root_path.truncate(frames);
        Ok(out)
    }
}
