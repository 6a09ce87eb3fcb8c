//! Scoring clips on one footing: encode any clip with a reference representation (the model's or
//! the GT's), decode features to FK positions, and evaluate the feature metrics (channels
//! `[0, C − 6)`) plus the FK metrics (smoothness, foot skate) against the GT.
//!
//! Conventions: features are `[frames, C]` in the full training layout of the reference
//! [`RepresentationMeta`]; positions are FK of the *model* skeleton (the reduced 24 joints in
//! Mixamo mode, as the paper's smoothness uses), metres, Y-up, one frame per model frame. Clips
//! given to [`encode_with_meta`] must already be at the reference frame rate.

use anyhow::{Context, Result, bail};
use sinmdm_motion::contacts;
use sinmdm_motion::fk;
use sinmdm_motion::metrics::{
    EvalOptions, EvalReport, Features, JointPositions, MetricSummary, evaluate, foot_skate,
    metric_names, smoothness_error,
};
use sinmdm_motion::representation::{
    self, EncodeOptions, LayoutKind, RepresentationMeta, SLOT_WIDTH, SlotKind,
    feature_slice_for_metrics,
};
use sinmdm_motion::{Clip, Rot6, Skeleton};

/// One motion as the metrics read it.
#[derive(Debug, Clone)]
pub struct ScoredMotion {
    /// Features `[frames, C]` in the reference layout (all channels).
    pub features: Features,
    /// FK positions of the model skeleton, `[frames, joints]`.
    pub positions: JointPositions,
}

impl ScoredMotion {
    /// Decodes `features` (reference layout) to FK positions; samples are used raw.
    pub fn from_features(features: Features, meta: &RepresentationMeta) -> Result<ScoredMotion> {
        let (clip, _report) = representation::decode_model(&features, meta)?;
        let positions = positions_of(&clip)?;
        Ok(ScoredMotion {
            features,
            positions,
        })
    }

    /// Encodes a clip (at the reference frame rate) with the reference layout.
    pub fn from_clip(clip: &Clip, meta: &RepresentationMeta) -> Result<ScoredMotion> {
        ScoredMotion::from_features(encode_with_meta(clip, meta)?, meta)
    }
}

/// FK positions of every joint of a clip.
pub fn positions_of(clip: &Clip) -> Result<JointPositions> {
    let world = fk::world_positions(clip);
    let joints = clip.skeleton.len();
    let points: Vec<[f64; 3]> = world
        .iter()
        .flat_map(|frame| frame.iter().map(|p| [p.x, p.y, p.z]))
        .collect();
    Ok(JointPositions::new(points, clip.frame_count(), joints)?)
}

/// Errors unless `b` has the joints (names, order, parents) of `a`.
pub fn check_same_skeleton(a: &Skeleton, b: &Skeleton, what: &str) -> Result<()> {
    if a.len() != b.len() {
        bail!(
            "{what}: the skeleton has {} joints, the GT's has {}; scoring needs the same skeleton",
            b.len(),
            a.len()
        );
    }
    for (i, (ja, jb)) in a.joints().iter().zip(b.joints()).enumerate() {
        if ja.name != jb.name || ja.parent != jb.parent {
            bail!(
                "{what}: joint {i} is '{}' (parent {:?}), the GT's is '{}' (parent {:?}); scoring \
                 needs the same skeleton",
                jb.name,
                jb.parent.map(|p| &b.joint(p).name),
                ja.name,
                ja.parent.map(|p| &a.joint(p).name)
            );
        }
    }
    Ok(())
}

/// The encoder options that reproduce `meta`'s layout on a clip of the same skeleton.
fn options_of(meta: &RepresentationMeta) -> EncodeOptions {
    EncodeOptions {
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
    }
}

/// Encodes `clip` with exactly the channel map of `meta`, so features of different clips
/// (the GT, BVH samples from any tool) are comparable channel by channel.
///
/// The clip must have `meta`'s skeleton and frame time. Contact labels use `meta`'s contact
/// joints and threshold. A translation slot that `meta` has but the clip does not animate is
/// filled from the clip's (constant) translations; one the clip animates but `meta` lacks is
/// dropped, as the GT has nothing to compare it with.
pub fn encode_with_meta(clip: &Clip, meta: &RepresentationMeta) -> Result<Features> {
    check_same_skeleton(&meta.skeleton, &clip.skeleton, "clip")?;
    // Nominal rates: 120.005 fps decimated by 4 and 30 fps interpolated are the same rate.
    let rel = (clip.frame_time - meta.frame_time).abs() / meta.frame_time;
    if rel > 1e-3 {
        bail!(
            "clip has {} fps, the reference {} fps; resample it first",
            1.0 / clip.frame_time,
            1.0 / meta.frame_time
        );
    }
    let (features, own) = representation::encode(clip, &options_of(meta))?;
    if own.layout == meta.layout {
        return Ok(features);
    }
    // Same skeleton, different translation slots: rebuild in the reference layout.
    let c = meta.channels();
    let frames = features.frames();
    let mut data = vec![0f32; frames * c];
    for slot in &meta.layout.slots {
        let src = own.layout.slots.iter().find(|s| s.kind == slot.kind);
        for t in 0..frames {
            let out = &mut data[t * c + slot.offset..t * c + slot.offset + SLOT_WIDTH];
            match (src, slot.kind) {
                (Some(s), _) => {
                    out.copy_from_slice(&features.row(t)[s.offset..s.offset + SLOT_WIDTH]);
                }
                (None, SlotKind::Translation { joint }) => {
                    let p = clip.poses[t].translations[joint];
                    out[..3].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
                }
                (None, SlotKind::Rotation { joint }) => {
                    let r = Rot6::from_quat(clip.poses[t].rotations[joint]);
                    for (o, v) in out.iter_mut().zip(r.0) {
                        *o = v as f32;
                    }
                }
                (None, kind) => bail!("the clip's encoding lacks the {kind:?} slot"),
            }
        }
    }
    Ok(Features::new(data, frames, c)?)
}

/// The contact-label channel of each contact slot, in slot order (= `meta.contacts.joints`).
pub fn contact_channels(meta: &RepresentationMeta) -> Vec<usize> {
    meta.layout
        .slots
        .iter()
        .filter(|s| matches!(s.kind, SlotKind::Contact { .. }))
        .map(|s| s.offset)
        .collect()
}

/// Contact joints as indices into the model skeleton (what [`ScoredMotion::positions`] holds).
fn contact_model_joints(meta: &RepresentationMeta) -> Result<Vec<usize>> {
    meta.contacts
        .joints
        .iter()
        .map(|&j| match &meta.reduction {
            None => Ok(j),
            Some(r) => r
                .kept
                .iter()
                .position(|&k| k == j)
                .with_context(|| format!("contact joint {j} is not a model joint")),
        })
        .collect()
}

/// Foot skate (m/s) of one motion, from its own contact labels.
fn skate_of(m: &ScoredMotion, meta: &RepresentationMeta, fps: f64) -> Result<f64> {
    let channels = contact_channels(meta);
    let joints = contact_model_joints(meta)?;
    let frames = m.features.frames();
    let mut labels = Vec::with_capacity(frames * channels.len());
    for t in 0..frames {
        labels.extend(channels.iter().map(|&c| m.features.get(t, c)));
    }
    Ok(foot_skate(&m.positions, &labels, &joints, fps)?.mean_speed)
}

/// Every metric of `samples` against `gt`: the feature metrics on `[0, C − 6)`, contact validity
/// on the contact-label channels, smoothness (Eq. 8) and foot skate on FK positions.
pub fn score(
    gt: &ScoredMotion,
    samples: &[ScoredMotion],
    meta: &RepresentationMeta,
    opts: &EvalOptions,
) -> Result<EvalReport> {
    let slice = feature_slice_for_metrics(meta);
    let gt_f = gt.features.channels(slice.clone())?;
    let sample_f: Vec<Features> = samples
        .iter()
        .map(|s| s.features.channels(slice.clone()))
        .collect::<std::result::Result<_, _>>()?;
    let opts = EvalOptions {
        contact_channels: contact_channels(meta),
        ..opts.clone()
    };
    let mut report = evaluate(&gt_f, &sample_f, &opts)?;
    let positions: Vec<JointPositions> = samples.iter().map(|s| s.positions.clone()).collect();
    let smooth = smoothness_error(&gt.positions, &positions)?;
    report.insert(metric_names::SMOOTHNESS_DIFF, smooth.to_summary());
    let fps = 1.0 / meta.frame_time;
    if meta.contacts.joints.is_empty() {
        report.add_note("foot_skate left out: the skeleton has no contact joints");
    } else {
        let per: Vec<f64> = samples
            .iter()
            .map(|s| skate_of(s, meta, fps))
            .collect::<Result<_>>()?;
        report.insert(metric_names::FOOT_SKATE, MetricSummary::from_values(per));
        report.set_info("gt_foot_skate", skate_of(gt, meta, fps)?);
    }
    report.set_info(
        "feature_slice",
        format!("[{}, {}) of {}", slice.start, slice.end, meta.channels()),
    );
    report.set_info("fps", fps);
    let names: Vec<&str> = meta
        .contacts
        .joints
        .iter()
        .map(|&j| meta.skeleton.joint(j).name.as_str())
        .collect();
    report.set_info("contact_joints", names.join(","));
    Ok(report)
}

/// Detected contact joints of a clip by name, or the given names resolved.
pub fn contact_joints(clip: &Clip, names: &[String]) -> Result<Option<Vec<usize>>> {
    if names.is_empty() {
        Ok(None)
    } else {
        Ok(Some(contacts::contact_joints_by_name(
            &clip.skeleton,
            names,
        )?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sinmdm_motion::bvh::{self, ReadOptions};
    use sinmdm_motion::resample;
    use sinmdm_motion::units::{self, ConvertOptions};
    use std::path::PathBuf;

    fn walk() -> Clip {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/cmu_12_01_walk.bvh");
        let (motion, _) = bvh::read_file(&path, &ReadOptions::default()).unwrap();
        let (clip, _, _) = units::to_clip(&motion, &ConvertOptions::default()).unwrap();
        resample::resample(&clip, 30.0).unwrap().0
    }

    #[test]
    fn gt_against_itself_scores_identity() {
        let clip = walk();
        let (features, meta) = representation::encode(&clip, &EncodeOptions::default()).unwrap();
        let again = encode_with_meta(&clip, &meta).unwrap();
        assert_eq!(again, features);
        let gt = ScoredMotion::from_features(features.clone(), &meta).unwrap();
        let twice = Features::concat(&[&features, &features]).unwrap();
        let s = ScoredMotion::from_features(twice, &meta).unwrap();
        let report = score(&gt, &[s.clone(), s], &meta, &EvalOptions::default()).unwrap();
        let get = |k: &str| report.get(k).unwrap().mean;
        println!("{}", report.render_table());
        assert_eq!(get(metric_names::COVERAGE), 100.0);
        assert_eq!(get(metric_names::NEAREST_FRAME), 0.0);
        // The seam frame is the only one that differs from the GT in acceleration.
        assert!(get(metric_names::SMOOTHNESS_DIFF) < 1e-6);
        let skate = get(metric_names::FOOT_SKATE);
        let gt_skate = report.info("gt_foot_skate").unwrap().as_f64().unwrap();
        assert!(skate > 0.0 && skate <= 0.54 + 1e-9, "{skate}");
        assert!((skate - gt_skate).abs() < 0.05, "{skate} vs {gt_skate}");
        assert_eq!(report.get(metric_names::CONTACT_INVALID).unwrap().mean, 0.0);
    }

    #[test]
    fn missing_translation_slot_is_filled_and_skeletons_are_checked() {
        let clip = walk();
        let (_, mut meta) = representation::encode(&clip, &EncodeOptions::default()).unwrap();
        // Pretend the GT animated joint 3's translation: the clip lacks that slot.
        let root = meta.layout.slots.pop().unwrap();
        let off = meta.layout.channels();
        meta.layout.slots.push(representation::Slot {
            kind: SlotKind::Translation { joint: 3 },
            offset: off,
        });
        meta.layout.slots.push(representation::Slot {
            offset: off + SLOT_WIDTH,
            ..root
        });
        let f = encode_with_meta(&clip, &meta).unwrap();
        assert_eq!(f.dim(), meta.channels());
        let rest = clip.skeleton.joint(3).offset;
        assert!((f64::from(f.get(7, off + 1)) - rest.y).abs() < 1e-6);
        let mut other = clip.clone();
        other.skeleton = Skeleton::new(other.skeleton.joints()[..2].to_vec()).unwrap();
        let err = encode_with_meta(&other, &meta).unwrap_err().to_string();
        assert!(err.contains("same skeleton"), "{err}");
    }
}
