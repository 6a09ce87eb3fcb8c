//! The SinMDM motion representation: a [`Clip`] ↔ a `[frames, channels]` f32 feature matrix
//! ([`Features`]), plus the [`RepresentationMeta`] needed to decode it without the source file.
//! This is the only bridge between motion data and the model.
//!
//! Layouts (MOTION.md §7) are sequences of 6-wide slots; the channel map ([`Layout`]) is stored:
//! * **Generic** (§7.2, any topology), `C = 6·(R + T + K + 1)`:
//!   * R rotation slots, one per joint with ≥ 1 rotation channel, in file order (root first):
//!     row-6D `[R00 R01 R02 R10 R11 R12]` of the local rotation;
//!   * T translation slots, one per non-root joint whose local translation deviates from its rest
//!     offset by more than 1e-5 m on some frame: `[tx, ty, tz, 0, 0, 0]`, metres;
//!   * K contact slots: `[label, 0, 0, 0, 0, 0]`, label 0/1 (§6);
//!   * the root slot, always last: `[v_x, y, v_z, 0, 0, 0]` — ground-plane velocity in metres per
//!     frame (`v[t] = p[t] − p[t−1]`, `v[0] := v[1]`) and absolute height. The start position
//!     (x, z) is stored as [`RepresentationMeta::begin`]; decoding integrates from it (§7.4).
//! * **Mixamo** (§7.1, GANimator parity), C = 174: the skeleton is first reduced to the 24-joint
//!   Mixamo corps (§5.5); 24 rotation slots, the 4 contact slots LeftToe_End, RightToe_End,
//!   LeftToeBase, RightToeBase, the root slot; no translation slots.
//!
//! Conventions: clips are metres, Y-up. Joint indices in the public metadata ([`SlotKind`],
//! [`ContactConfig::joints`], [`channels_for_joints`]) always refer to the **original**
//! skeleton ([`RepresentationMeta::skeleton`]), also in Mixamo mode; the reduced skeleton is an
//! internal "model skeleton" ([`Reduction`]). Features are not normalized (MODEL.md §1).
//!
//! Decoding orthonormalizes every 6D pair by Gram–Schmidt on rows ([`Rot6`]); degenerate pairs
//! become the identity and are counted in [`DecodeReport`].

use crate::contacts::{self, ContactConfig, DEFAULT_CONTACT_SPEED_MPS};
use crate::error::{Error, Result};
use crate::fk;
use crate::metrics::Features;
use crate::motion::{Clip, Pose};
use crate::rotation::Rot6;
use crate::skeleton::{Joint, Skeleton};
use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Channels per slot.
pub const SLOT_WIDTH: usize = 6;

/// A non-root joint whose local translation deviates from its rest offset by more than this
/// (metres) on some frame gets a translation slot (generic layout).
pub const TRANSLATION_THRESHOLD_M: f64 = 1e-5;

/// The Mixamo corps, in model-joint order (MOTION.md §5.5).
pub const MIXAMO_CORPS: [&str; 24] = [
    "Hips",
    "LeftUpLeg",
    "LeftLeg",
    "LeftFoot",
    "LeftToeBase",
    "LeftToe_End",
    "RightUpLeg",
    "RightLeg",
    "RightFoot",
    "RightToeBase",
    "RightToe_End",
    "Spine",
    "Spine1",
    "Spine2",
    "Neck",
    "Head",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
];

/// Mixamo contact slots as corps indices: LeftToe_End, RightToe_End, LeftToeBase, RightToeBase.
pub const MIXAMO_CONTACTS: [usize; 4] = [5, 10, 4, 9];

/// What one 6-wide slot holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SlotKind {
    /// Row-6D local rotation of `joint`.
    Rotation {
        /// original-skeleton joint index
        joint: usize,
    },
    /// `[tx, ty, tz, 0, 0, 0]` local translation of `joint`, metres.
    Translation {
        /// original-skeleton joint index
        joint: usize,
    },
    /// `[label, 0, 0, 0, 0, 0]` foot-contact label of `joint`.
    Contact {
        /// original-skeleton joint index
        joint: usize,
    },
    /// `[v_x, y, v_z, 0, 0, 0]` of the root: ground velocity (m/frame) and absolute height (m).
    Root,
}

/// One slot of the channel map: its content and its first channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Slot {
    /// What the slot holds.
    #[serde(flatten)]
    pub kind: SlotKind,
    /// Index of the slot's first channel (`6·slot index`).
    pub offset: usize,
}

/// The channel map: every slot in channel order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    /// The slots, in channel order; the last is always [`SlotKind::Root`].
    pub slots: Vec<Slot>,
}

impl Layout {
    fn from_kinds(kinds: impl IntoIterator<Item = SlotKind>) -> Layout {
        Layout {
            slots: kinds
                .into_iter()
                .enumerate()
                .map(|(i, kind)| Slot {
                    kind,
                    offset: SLOT_WIDTH * i,
                })
                .collect(),
        }
    }

    /// Total channels C.
    pub fn channels(&self) -> usize {
        SLOT_WIDTH * self.slots.len()
    }

    /// The closed range each channel of an encoded motion lies in, `(lo, hi)` per channel
    /// (infinite where unbounded): a row-6D entry in [−1, 1] (an entry of a rotation matrix), a
    /// contact label in [0, 1], every pad exactly 0; translations and the root's velocity and
    /// height are unbounded.
    ///
    /// ```
    /// use sinmdm_motion::representation::{Layout, Slot, SlotKind};
    /// let layout = Layout {
    ///     slots: vec![
    ///         Slot { kind: SlotKind::Contact { joint: 3 }, offset: 0 },
    ///         Slot { kind: SlotKind::Root, offset: 6 },
    ///     ],
    /// };
    /// let b = layout.value_bounds();
    /// assert_eq!((b[0], b[1]), ((0.0, 1.0), (0.0, 0.0)));
    /// assert_eq!(b[6], (f32::NEG_INFINITY, f32::INFINITY));
    /// assert_eq!(b[9], (0.0, 0.0));
    /// ```
    pub fn value_bounds(&self) -> Vec<(f32, f32)> {
        const FREE: (f32, f32) = (f32::NEG_INFINITY, f32::INFINITY);
        const PAD: (f32, f32) = (0.0, 0.0);
        let mut out = Vec::with_capacity(self.channels());
        for slot in &self.slots {
            let slot_bounds = match slot.kind {
                SlotKind::Rotation { .. } => [(-1.0, 1.0); SLOT_WIDTH],
                SlotKind::Contact { .. } => [(0.0, 1.0), PAD, PAD, PAD, PAD, PAD],
                SlotKind::Translation { .. } | SlotKind::Root => [FREE, FREE, FREE, PAD, PAD, PAD],
            };
            out.extend(slot_bounds);
        }
        out
    }

    /// The channels the metrics compare: `[0, C − 6)`, everything but the root slot.
    pub fn metric_channels(&self) -> Range<usize> {
        0..self.channels().saturating_sub(SLOT_WIDTH)
    }
}

/// Which layout to build.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LayoutKind {
    /// The any-topology layout (§7.2), the project default.
    #[default]
    Generic,
    /// The 174-channel Mixamo layout (§7.1) on the reduced 24-joint skeleton.
    Mixamo,
}

/// Options of [`encode`].
#[derive(Clone, Debug, PartialEq)]
pub struct EncodeOptions {
    /// The layout.
    pub layout: LayoutKind,
    /// Contact joints (original indices) for the generic layout; `None` picks
    /// [`contacts::default_contact_joints`]. Must be `None` for the Mixamo layout, whose contact
    /// joints are fixed.
    pub contact_joints: Option<Vec<usize>>,
    /// Contact speed threshold, m/s.
    pub contact_speed_mps: f64,
    /// Mixamo mode: accept dropped joints between kept joints, accumulating rest offsets and
    /// composing rotations (approximate); otherwise such a skeleton is an error.
    pub allow_collapse: bool,
}

impl Default for EncodeOptions {
    fn default() -> Self {
        EncodeOptions {
            layout: LayoutKind::Generic,
            contact_joints: None,
            contact_speed_mps: DEFAULT_CONTACT_SPEED_MPS,
            allow_collapse: false,
        }
    }
}

/// The root's start position on the ground plane, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundPoint {
    /// x, metres
    pub x: f64,
    /// z, metres
    pub z: f64,
}

/// How the original skeleton was reduced to the model skeleton (Mixamo mode).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reduction {
    /// Template name (`"Mixamo"`).
    pub template: String,
    /// Original joint index of each model joint.
    pub kept: Vec<usize>,
    /// The reduced skeleton (model joint order, metres, Y-up). Offsets are rest offsets relative
    /// to the nearest kept ancestor; the root's is its rest world position.
    pub skeleton: Skeleton,
    /// Dropped joints that lay between two kept joints (accepted with `allow_collapse`).
    pub collapsed: Vec<usize>,
    /// The training clip's first-frame local rotations of every original joint; dropped joints
    /// hold them when decoding to the full skeleton.
    pub first_rotations: Vec<DQuat>,
    /// The training clip's first-frame local translations of every original joint (metres).
    pub first_translations: Vec<DVec3>,
}

/// Everything needed to decode features without the source file (MOTION.md §7.5, the part owned
/// by the representation). Serializes to JSON for the model file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RepresentationMeta {
    /// Which layout.
    pub kind: LayoutKind,
    /// The original skeleton, offsets in metres, Y-up.
    pub skeleton: Skeleton,
    /// The channel map.
    pub layout: Layout,
    /// Seconds per frame of the encoded motion.
    pub frame_time: f64,
    /// The training clip's root start position; decoding integrates the velocities from here.
    pub begin: GroundPoint,
    /// Contact joints (original indices, slot order) and speed.
    pub contacts: ContactConfig,
    /// The contact threshold ε used, metres per frame.
    pub contact_threshold_m: f64,
    /// The joint reduction, in Mixamo mode.
    pub reduction: Option<Reduction>,
}

impl RepresentationMeta {
    /// Total channels C.
    pub fn channels(&self) -> usize {
        self.layout.channels()
    }

    /// The skeleton the features describe: the reduced one in Mixamo mode, else the original.
    pub fn model_skeleton(&self) -> &Skeleton {
        self.reduction
            .as_ref()
            .map_or(&self.skeleton, |r| &r.skeleton)
    }

    /// Original index of model joint `m`.
    fn original_of(&self, m: usize) -> usize {
        self.reduction.as_ref().map_or(m, |r| r.kept[m])
    }

    /// Model index of original joint `j`, if it is kept.
    fn model_of(&self, j: usize) -> Option<usize> {
        match &self.reduction {
            None => (j < self.skeleton.len()).then_some(j),
            Some(r) => r.kept.iter().position(|&k| k == j),
        }
    }

    /// Original index of the joint whose motion the root slot holds.
    pub fn root_joint(&self) -> usize {
        self.original_of(0)
    }
}

/// What [`decode`] had to repair.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeReport {
    /// 6D pairs too degenerate to orthonormalize (‖r0‖ or ‖a×r1‖ < 1e-8), decoded as identity.
    pub degenerate_rotations: usize,
}

fn invalid(field: &str, message: impl Into<String>) -> Error {
    Error::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// Checks that every pose has one rotation and translation per joint.
fn check_clip(clip: &Clip) -> Result<()> {
    if clip.poses.is_empty() {
        return Err(invalid("clip", "has no frames"));
    }
    let n = clip.skeleton.len();
    for (f, p) in clip.poses.iter().enumerate() {
        if p.rotations.len() != n || p.translations.len() != n {
            return Err(invalid(
                "clip",
                format!(
                    "frame {f} has {} rotations and {} translations for {n} joints",
                    p.rotations.len(),
                    p.translations.len()
                ),
            ));
        }
    }
    Ok(())
}

/// Encodes a clip (metres, Y-up) into features and the metadata to decode them.
pub fn encode(clip: &Clip, opts: &EncodeOptions) -> Result<(Features, RepresentationMeta)> {
    check_clip(clip)?;
    let reduction = match opts.layout {
        LayoutKind::Generic => None,
        LayoutKind::Mixamo => {
            if opts.contact_joints.is_some() {
                return Err(invalid(
                    "contact joints",
                    "the Mixamo layout has fixed contact joints (LeftToe_End, RightToe_End, \
                     LeftToeBase, RightToeBase)",
                ));
            }
            Some(mixamo_reduction(clip, opts.allow_collapse)?)
        }
    };
    let (model, kept) = match &reduction {
        None => (clip.clone(), (0..clip.skeleton.len()).collect::<Vec<_>>()),
        Some((model, r)) => (model.clone(), r.kept.clone()),
    };
    let contact_joints = match (opts.layout, &opts.contact_joints) {
        (LayoutKind::Mixamo, _) => MIXAMO_CONTACTS.iter().map(|&m| kept[m]).collect(),
        (LayoutKind::Generic, Some(j)) => j.clone(),
        (LayoutKind::Generic, None) => contacts::default_contact_joints(clip),
    };
    let model_of = |j: usize| kept.iter().position(|&k| k == j);
    let contact_model: Vec<usize> = contact_joints
        .iter()
        .map(|&j| {
            model_of(j).ok_or_else(|| {
                invalid(
                    "contact joints",
                    format!("joint index {j} is not in the skeleton"),
                )
            })
        })
        .collect::<Result<_>>()?;

    let skel = &model.skeleton;
    let mut kinds = Vec::new();
    for (m, joint) in skel.joints().iter().enumerate() {
        if opts.layout == LayoutKind::Mixamo || joint.has_rotation() {
            kinds.push(SlotKind::Rotation { joint: kept[m] });
        }
    }
    if opts.layout == LayoutKind::Generic {
        for (m, &original) in kept.iter().enumerate().skip(1) {
            let offset = skel.joint(m).offset;
            let animated = model.poses.iter().any(|p| {
                (p.translations[m] - offset).abs().max_element() > TRANSLATION_THRESHOLD_M
            });
            if animated {
                kinds.push(SlotKind::Translation { joint: original });
            }
        }
    }
    kinds.extend(
        contact_joints
            .iter()
            .map(|&joint| SlotKind::Contact { joint }),
    );
    kinds.push(SlotKind::Root);
    let layout = Layout::from_kinds(kinds);

    let contacts = ContactConfig {
        joints: contact_joints,
        speed_mps: opts.contact_speed_mps,
    };
    let eps = contacts.threshold(clip.frame_time);
    let positions = fk::world_positions(&model);
    let labels = contacts::labels(&positions, &contact_model, eps);

    let frames = model.frame_count();
    let c = layout.channels();
    let mut data = vec![0f32; frames * c];
    let root_xz: Vec<(f64, f64)> = model
        .poses
        .iter()
        .map(|p| (p.translations[0].x, p.translations[0].z))
        .collect();
    let velocity = |t: usize| -> (f64, f64) {
        // v[0] := v[1]; a single frame has no velocity.
        let t = if t == 0 { 1 } else { t };
        if t >= frames {
            return (0.0, 0.0);
        }
        (
            root_xz[t].0 - root_xz[t - 1].0,
            root_xz[t].1 - root_xz[t - 1].1,
        )
    };
    for (f, pose) in model.poses.iter().enumerate() {
        let row = &mut data[f * c..(f + 1) * c];
        let mut contact_k = 0;
        for slot in &layout.slots {
            let out = &mut row[slot.offset..slot.offset + SLOT_WIDTH];
            match slot.kind {
                SlotKind::Rotation { joint } => {
                    let m = model_of(joint).unwrap_or(0);
                    let r6 = Rot6::from_quat(pose.rotations[m]);
                    for (o, v) in out.iter_mut().zip(r6.0) {
                        *o = v as f32;
                    }
                }
                SlotKind::Translation { joint } => {
                    let t = pose.translations[model_of(joint).unwrap_or(0)];
                    out[..3].copy_from_slice(&[t.x as f32, t.y as f32, t.z as f32]);
                }
                SlotKind::Contact { .. } => {
                    out[0] = labels[f][contact_k];
                    contact_k += 1;
                }
                SlotKind::Root => {
                    let (vx, vz) = velocity(f);
                    let y = pose.translations[0].y;
                    out[..3].copy_from_slice(&[vx as f32, y as f32, vz as f32]);
                }
            }
        }
    }
    let features =
        Features::new(data, frames, c).map_err(|e| invalid("features", e.to_string()))?;
    let begin = GroundPoint {
        x: root_xz[0].0,
        z: root_xz[0].1,
    };
    let meta = RepresentationMeta {
        kind: opts.layout,
        skeleton: clip.skeleton.clone(),
        layout,
        frame_time: clip.frame_time,
        begin,
        contacts,
        contact_threshold_m: eps,
        reduction: reduction.map(|(_, r)| r),
    };
    Ok((features, meta))
}

/// Decodes features into a clip on the **original** skeleton. In Mixamo mode the dropped joints
/// hold the training clip's first-frame local transforms and the kept joints get the world
/// rotations of the decoded model skeleton (MOTION.md §9, "Joint-reduced models").
pub fn decode(features: &Features, meta: &RepresentationMeta) -> Result<(Clip, DecodeReport)> {
    let (model, report) = decode_model(features, meta)?;
    let Some(reduction) = &meta.reduction else {
        return Ok((model, report));
    };
    let original = &meta.skeleton;
    let poses = model
        .poses
        .iter()
        .map(|pose| expand_pose(original, reduction, &model.skeleton, pose))
        .collect();
    Ok((
        Clip {
            skeleton: original.clone(),
            poses,
            frame_time: meta.frame_time,
        },
        report,
    ))
}

/// Decodes features into a clip on the model skeleton (the reduced skeleton in Mixamo mode,
/// identical to [`decode`] otherwise).
pub fn decode_model(
    features: &Features,
    meta: &RepresentationMeta,
) -> Result<(Clip, DecodeReport)> {
    let c = meta.channels();
    if features.dim() != c {
        return Err(invalid(
            "features",
            format!("have {} channels, the layout has {c}", features.dim()),
        ));
    }
    if !features.is_finite() {
        return Err(invalid("features", "contain NaN or infinite values"));
    }
    let skel = meta.model_skeleton();
    let rest = fk::rest_pose(skel);
    let mut report = DecodeReport::default();
    let mut root = DVec3::new(meta.begin.x, 0.0, meta.begin.z);
    let mut poses = Vec::with_capacity(features.frames());
    for f in 0..features.frames() {
        let row = features.row(f);
        let mut pose = rest.clone();
        for slot in &meta.layout.slots {
            let v = &row[slot.offset..slot.offset + SLOT_WIDTH];
            let joint_of = |j: usize| {
                meta.model_of(j).ok_or_else(|| {
                    invalid("layout", format!("slot joint {j} is not a model joint"))
                })
            };
            match slot.kind {
                SlotKind::Rotation { joint } => {
                    let r6 = Rot6(std::array::from_fn(|i| f64::from(v[i])));
                    let (q, degenerate) = r6.to_quat();
                    report.degenerate_rotations += usize::from(degenerate);
                    pose.rotations[joint_of(joint)?] = q;
                }
                SlotKind::Translation { joint } => {
                    pose.translations[joint_of(joint)?] =
                        DVec3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
                }
                SlotKind::Contact { .. } => {}
                SlotKind::Root => {
                    if f > 0 {
                        root.x += f64::from(v[0]);
                        root.z += f64::from(v[2]);
                    }
                    root.y = f64::from(v[1]);
                    pose.translations[0] = root;
                }
            }
        }
        poses.push(pose);
    }
    Ok((
        Clip {
            skeleton: skel.clone(),
            poses,
            frame_time: meta.frame_time,
        },
        report,
    ))
}

/// One full-skeleton pose from a model pose: kept joints take the model's world rotations (the
/// model root also its world position), dropped joints their first-frame local transforms.
fn expand_pose(original: &Skeleton, r: &Reduction, model: &Skeleton, pose: &Pose) -> Pose {
    let world = fk::world_pose(model, pose);
    let n = original.len();
    let mut out = Pose {
        rotations: r.first_rotations.clone(),
        translations: r.first_translations.clone(),
    };
    let mut w_rot = vec![DQuat::IDENTITY; n];
    let mut w_pos = vec![DVec3::ZERO; n];
    for j in 0..n {
        let joint = original.joint(j);
        let (p_rot, p_pos) = joint
            .parent
            .map_or((DQuat::IDENTITY, DVec3::ZERO), |p| (w_rot[p], w_pos[p]));
        if let Some(m) = r.kept.iter().position(|&k| k == j) {
            out.rotations[j] = (p_rot.inverse() * world.rotations[m]).normalize();
            out.translations[j] = if m == 0 {
                p_rot.inverse() * (world.positions[0] - p_pos)
            } else {
                joint.offset
            };
        }
        w_rot[j] = p_rot * out.rotations[j];
        w_pos[j] = p_pos + p_rot * out.translations[j];
    }
    out
}

/// Feature channels belonging to the given original joints: all 6 channels of their rotation,
/// translation and contact slots, and of the root slot when the root joint is listed. Sorted.
/// For joint masks (in-betweening, harmonization).
pub fn channels_for_joints(meta: &RepresentationMeta, joints: &[usize]) -> Vec<usize> {
    let root = meta.root_joint();
    let mut out = Vec::new();
    for slot in &meta.layout.slots {
        let owner = match slot.kind {
            SlotKind::Rotation { joint }
            | SlotKind::Translation { joint }
            | SlotKind::Contact { joint } => joint,
            SlotKind::Root => root,
        };
        if joints.contains(&owner) {
            out.extend(slot.offset..slot.offset + SLOT_WIDTH);
        }
    }
    out
}

/// The channels the metrics compare, `[0, C − 6)` (METRICS.md §1).
pub fn feature_slice_for_metrics(meta: &RepresentationMeta) -> Range<usize> {
    meta.layout.metric_channels()
}

/// The matching form of a name: everything after the first `:` (one namespace stripped).
fn match_name(name: &str) -> &str {
    name.split_once(':').map_or(name, |(_, rest)| rest)
}

/// Finds the Mixamo corps in a skeleton (MOTION.md §5.5): for each template name, the first joint
/// in file order whose name (namespace stripped) contains it. Returns original indices in corps
/// order.
pub fn mixamo_joints(skeleton: &Skeleton) -> Result<Vec<usize>> {
    let mut kept = Vec::with_capacity(MIXAMO_CORPS.len());
    for want in MIXAMO_CORPS {
        let found = skeleton
            .joints()
            .iter()
            .position(|j| match_name(&j.name).contains(want));
        let Some(j) = found else {
            return Err(invalid(
                "skeleton",
                format!(
                    "Problem in this skeleton: no joint name contains '{want}', which the Mixamo \
                     template needs{}",
                    contacts::close_matches_message(skeleton, want)
                ),
            ));
        };
        if let Some(prev) = kept.iter().position(|&k| k == j) {
            return Err(invalid(
                "skeleton",
                format!(
                    "Problem in this skeleton: joint '{}' matches both '{}' and '{want}' of the \
                     Mixamo template",
                    skeleton.joint(j).name,
                    MIXAMO_CORPS[prev]
                ),
            ));
        }
        kept.push(j);
    }
    Ok(kept)
}

/// Builds the reduced model clip and its [`Reduction`].
fn mixamo_reduction(clip: &Clip, allow_collapse: bool) -> Result<(Clip, Reduction)> {
    let original = &clip.skeleton;
    let kept = mixamo_joints(original)?;
    let is_kept = |j: usize| kept.iter().position(|&k| k == j);
    let rest_world = fk::world_pose(original, &fk::rest_pose(original)).positions;
    let mut joints = Vec::with_capacity(kept.len());
    let mut collapsed = Vec::new();
    for (m, &j) in kept.iter().enumerate() {
        // Walk up to the nearest kept ancestor, collecting dropped joints on the way.
        let mut between = Vec::new();
        let mut up = original.joint(j).parent;
        let parent = loop {
            match up {
                None => break None,
                Some(a) => match is_kept(a) {
                    Some(pm) => break Some(pm),
                    None => {
                        between.push(a);
                        up = original.joint(a).parent;
                    }
                },
            }
        };
        match parent {
            None if m != 0 => {
                return Err(invalid(
                    "skeleton",
                    format!(
                        "Problem in this skeleton: '{}' ({}) is not below '{}' (Hips)",
                        original.joint(j).name,
                        MIXAMO_CORPS[m],
                        original.joint(kept[0]).name
                    ),
                ));
            }
            Some(pm) if pm >= m => {
                return Err(invalid(
                    "skeleton",
                    format!(
                        "Problem in this skeleton: '{}' ({}) is a descendant of '{}' ({}), \
                         against the Mixamo hierarchy",
                        original.joint(kept[pm]).name,
                        MIXAMO_CORPS[pm],
                        original.joint(j).name,
                        MIXAMO_CORPS[m]
                    ),
                ));
            }
            Some(pm) if !between.is_empty() => {
                if !allow_collapse {
                    let names: Vec<&str> = between
                        .iter()
                        .map(|&d| original.joint(d).name.as_str())
                        .collect();
                    return Err(invalid(
                        "skeleton",
                        format!(
                            "Problem in this skeleton: dropped joint(s) {} lie between the kept \
                             joints '{}' and '{}'; use --allow-collapse to accumulate their rest \
                             offsets",
                            names.join(", "),
                            original.joint(kept[pm]).name,
                            original.joint(j).name
                        ),
                    ));
                }
                for d in between.into_iter().rev() {
                    if !collapsed.contains(&d) {
                        collapsed.push(d);
                    }
                }
            }
            _ => {}
        }
        let source = original.joint(j);
        let offset = match parent {
            None => rest_world[j],
            Some(pm) => rest_world[j] - rest_world[kept[pm]],
        };
        let has_kept_child = kept.iter().any(|&k| original.joint(k).parent == Some(j));
        let mut end_sites = source.end_sites.clone();
        if end_sites.is_empty() && !has_kept_child {
            // A joint that became a leaf keeps its bone length via its first child.
            if let Some(c) = original.children(j).next() {
                end_sites.push(original.joint(c).offset);
            }
        }
        joints.push(Joint {
            name: source.name.clone(),
            parent,
            offset,
            channels: source.channels.clone(),
            end_sites,
        });
    }
    let skeleton = Skeleton::new(joints).map_err(|e| invalid("skeleton", e.to_string()))?;
    let poses = clip
        .poses
        .iter()
        .map(|pose| {
            let world = fk::world_pose(original, pose);
            let rotations = (0..kept.len())
                .map(|m| match skeleton.joint(m).parent {
                    None => world.rotations[kept[m]],
                    Some(pm) => {
                        (world.rotations[kept[pm]].inverse() * world.rotations[kept[m]]).normalize()
                    }
                })
                .collect();
            let mut translations: Vec<DVec3> = skeleton.joints().iter().map(|j| j.offset).collect();
            translations[0] = world.positions[kept[0]];
            Pose {
                rotations,
                translations,
            }
        })
        .collect();
    let model = Clip {
        skeleton: skeleton.clone(),
        poses,
        frame_time: clip.frame_time,
    };
    let first = &clip.poses[0];
    let reduction = Reduction {
        template: "Mixamo".into(),
        kept,
        skeleton,
        collapsed,
        first_rotations: first.rotations.clone(),
        first_translations: first.translations.clone(),
    };
    Ok((model, reduction))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::euler_to_quat;
    use crate::skeleton::{Axis, Channel};

    const ROT: [Channel; 3] = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];

    fn joint(name: &str, parent: Option<usize>, offset: [f64; 3], pos: bool) -> Joint {
        let mut channels = Vec::new();
        if pos {
            channels.extend([Channel::Xposition, Channel::Yposition, Channel::Zposition]);
        }
        channels.extend(ROT);
        Joint {
            name: name.into(),
            parent,
            offset: DVec3::from_array(offset),
            channels,
            end_sites: vec![],
        }
    }

    /// A deterministic smooth pseudo-random motion: every rotating joint turns by a few tens of
    /// degrees, the root walks along x and bobs in y, and `animated` joints slide.
    fn animate(skeleton: Skeleton, frames: usize, animated: &[usize]) -> Clip {
        let poses = (0..frames)
            .map(|f| {
                let t = f as f64 / 30.0;
                let mut pose = fk::rest_pose(&skeleton);
                for (j, joint) in skeleton.joints().iter().enumerate() {
                    if joint.has_rotation() {
                        let k = j as f64;
                        pose.rotations[j] = euler_to_quat(
                            &[Axis::Z, Axis::X, Axis::Y],
                            &[
                                0.6 * (1.3 * t + k).sin(),
                                0.4 * (2.1 * t + 0.5 * k).cos(),
                                0.8 * (0.7 * t + 0.3 * k).sin(),
                            ],
                        );
                    }
                }
                pose.translations[0] = DVec3::new(1.2 * t, 0.9 + 0.05 * (6.0 * t).sin(), 0.3 * t);
                for &j in animated {
                    pose.translations[j] += DVec3::new(0.02 * (3.0 * t).sin(), 0.01 * t, 0.0);
                }
                pose
            })
            .collect();
        Clip {
            skeleton,
            poses,
            frame_time: 1.0 / 30.0,
        }
    }

    fn small_skeleton() -> Skeleton {
        Skeleton::new(vec![
            joint("Root", None, [0.0, 0.9, 0.0], true),
            joint("LegL", Some(0), [0.1, -0.45, 0.0], false),
            joint("FootL", Some(1), [0.0, -0.4, 0.05], false),
            joint("LegR", Some(0), [-0.1, -0.45, 0.0], false),
            joint("FootR", Some(3), [0.0, -0.4, 0.05], false),
            joint("Spine", Some(0), [0.0, 0.3, 0.0], true),
            Joint {
                // A joint without channels: never a slot, always its offset.
                channels: vec![],
                ..joint("Aux", Some(5), [0.0, 0.1, 0.0], false)
            },
            joint("Head", Some(6), [0.0, 0.3, 0.0], false),
        ])
        .unwrap()
    }

    #[track_caller]
    fn assert_fk_close(a: &Clip, b: &Clip, joints: &[(usize, usize)], tol: f64) -> f64 {
        assert_eq!(a.frame_count(), b.frame_count());
        let pa = fk::world_positions(a);
        let pb = fk::world_positions(b);
        let mut worst = 0.0f64;
        for f in 0..a.frame_count() {
            for &(ja, jb) in joints {
                worst = worst.max((pa[f][ja] - pb[f][jb]).length());
            }
        }
        assert!(worst <= tol, "FK error {worst} > {tol}");
        worst
    }

    #[test]
    fn generic_layout_slots() {
        let clip = animate(small_skeleton(), 40, &[5]);
        let (features, meta) = encode(&clip, &EncodeOptions::default()).unwrap();
        use SlotKind::*;
        let kinds: Vec<SlotKind> = meta.layout.slots.iter().map(|s| s.kind).collect();
        // 7 rotating joints (Aux has no channels), Spine slides, feet are the low leaves.
        assert_eq!(
            kinds,
            vec![
                Rotation { joint: 0 },
                Rotation { joint: 1 },
                Rotation { joint: 2 },
                Rotation { joint: 3 },
                Rotation { joint: 4 },
                Rotation { joint: 5 },
                Rotation { joint: 7 },
                Translation { joint: 5 },
                Contact { joint: 2 },
                Contact { joint: 4 },
                Root,
            ]
        );
        assert_eq!(meta.channels(), 66);
        assert_eq!((features.frames(), features.dim()), (40, 66));
        assert_eq!(feature_slice_for_metrics(&meta), 0..60);
        // Root slot: v[0] = v[1] = 1.2/30 m per frame, absolute height, pads zero.
        let r = &features.row(0)[60..66];
        assert!(
            (r[0] - 0.04).abs() < 1e-6 && (r[2] - 0.01).abs() < 1e-6,
            "{r:?}"
        );
        assert_eq!(features.get(0, 60), features.get(1, 60));
        assert_eq!(features.get(0, 62), features.get(1, 62));
        assert!((features.row(5)[61] as f64 - clip.poses[5].translations[0].y).abs() < 1e-6);
        assert_eq!(&r[3..], &[0.0, 0.0, 0.0]);
        // Channels of the Spine: its rotation and translation slots.
        assert_eq!(
            channels_for_joints(&meta, &[5]),
            (30..36).chain(42..48).collect::<Vec<_>>()
        );
        assert_eq!(
            channels_for_joints(&meta, &[0]),
            (0..6).chain(60..66).collect::<Vec<_>>()
        );
    }

    #[test]
    fn encoded_features_lie_in_the_value_bounds() {
        let generic = encode(
            &animate(small_skeleton(), 60, &[5]),
            &EncodeOptions::default(),
        );
        let mixamo = encode(
            &animate(mixamo_skeleton(false), 60, &[]),
            &EncodeOptions {
                layout: LayoutKind::Mixamo,
                ..EncodeOptions::default()
            },
        );
        for (features, meta) in [generic.unwrap(), mixamo.unwrap()] {
            let bounds = meta.layout.value_bounds();
            assert_eq!(bounds.len(), features.dim());
            let mut pinned = 0;
            for t in 0..features.frames() {
                for (c, (&v, &(lo, hi))) in features.row(t).iter().zip(&bounds).enumerate() {
                    assert!(
                        lo <= v && v <= hi,
                        "frame {t} channel {c}: {v} ∉ [{lo}, {hi}]"
                    );
                    pinned += usize::from(lo == hi);
                }
            }
            // Every slot but the rotations carries pads that the bounds pin to 0.
            assert!(pinned > 0);
        }
    }

    #[test]
    fn generic_roundtrip_reproduces_fk() {
        let clip = animate(small_skeleton(), 120, &[5]);
        let (features, meta) = encode(&clip, &EncodeOptions::default()).unwrap();
        let (back, report) = decode(&features, &meta).unwrap();
        assert_eq!(report.degenerate_rotations, 0);
        let all: Vec<(usize, usize)> = (0..8).map(|j| (j, j)).collect();
        let err = assert_fk_close(&clip, &back, &all, 1e-4 * 1.6);
        println!("generic round trip: max FK error {err:.3e} m");
        assert_eq!(back.skeleton, clip.skeleton);
        assert_eq!(back.frame_time, clip.frame_time);
    }

    #[test]
    fn decode_counts_degenerate_rotations_and_checks_shape() {
        let clip = animate(small_skeleton(), 4, &[]);
        let (features, meta) = encode(&clip, &EncodeOptions::default()).unwrap();
        let mut data = features.as_slice().to_vec();
        data[..6].fill(0.0);
        let broken = Features::new(data, 4, meta.channels()).unwrap();
        let (back, report) = decode(&broken, &meta).unwrap();
        assert_eq!(report.degenerate_rotations, 1);
        assert_eq!(back.poses[0].rotations[0], DQuat::IDENTITY);
        let wrong = Features::new(vec![0.0; 4 * 6], 4, 6).unwrap();
        assert!(decode(&wrong, &meta).is_err());
    }

    #[test]
    fn meta_serde_roundtrip() {
        let clip = animate(small_skeleton(), 10, &[5]);
        let (_, meta) = encode(&clip, &EncodeOptions::default()).unwrap();
        let json = serde_json::to_string(&meta).unwrap();
        assert!(
            json.contains(r#"{"kind":"translation","joint":5,"offset":42}"#),
            "{json}"
        );
        let back: RepresentationMeta = serde_json::from_str(&json).unwrap();
        assert_eq!(back, meta);
    }

    /// A Mixamo-named skeleton (namespace `mixamorig:`) with finger leaves and HeadTop_End that
    /// the reduction drops, plus an optional extra joint between Spine2 and Neck.
    fn mixamo_skeleton(extra_between: bool) -> Skeleton {
        let mut js: Vec<Joint> = Vec::new();
        let mut add = |name: &str, parent: Option<usize>, offset: [f64; 3]| -> usize {
            js.push(joint(
                &format!("mixamorig:{name}"),
                parent,
                offset,
                parent.is_none(),
            ));
            js.len() - 1
        };
        let hips = add("Hips", None, [0.0, 1.0, 0.0]);
        for (side, x) in [("Left", 0.1), ("Right", -0.1)] {
            let up = add(&format!("{side}UpLeg"), Some(hips), [x, -0.05, 0.0]);
            let leg = add(&format!("{side}Leg"), Some(up), [0.0, -0.45, 0.0]);
            let foot = add(&format!("{side}Foot"), Some(leg), [0.0, -0.42, 0.0]);
            let toe = add(&format!("{side}ToeBase"), Some(foot), [0.0, -0.06, 0.12]);
            add(&format!("{side}Toe_End"), Some(toe), [0.0, 0.0, 0.08]);
        }
        let s = add("Spine", Some(hips), [0.0, 0.1, 0.0]);
        let s1 = add("Spine1", Some(s), [0.0, 0.12, 0.0]);
        let s2 = add("Spine2", Some(s1), [0.0, 0.12, 0.0]);
        let top = if extra_between {
            add("Spine3", Some(s2), [0.0, 0.05, 0.0])
        } else {
            s2
        };
        let neck = add("Neck", Some(top), [0.0, 0.15, 0.0]);
        let head = add("Head", Some(neck), [0.0, 0.1, 0.0]);
        add("HeadTop_End", Some(head), [0.0, 0.18, 0.0]);
        for (side, x) in [("Left", 1.0), ("Right", -1.0)] {
            let sh = add(&format!("{side}Shoulder"), Some(top), [0.06 * x, 0.1, 0.0]);
            let arm = add(&format!("{side}Arm"), Some(sh), [0.12 * x, 0.0, 0.0]);
            let fore = add(&format!("{side}ForeArm"), Some(arm), [0.27 * x, 0.0, 0.0]);
            let hand = add(&format!("{side}Hand"), Some(fore), [0.25 * x, 0.0, 0.0]);
            let t1 = add(
                &format!("{side}HandThumb1"),
                Some(hand),
                [0.03 * x, -0.02, 0.02],
            );
            add(&format!("{side}HandThumb2"), Some(t1), [0.03 * x, 0.0, 0.0]);
            add(
                &format!("{side}HandIndex1"),
                Some(hand),
                [0.09 * x, 0.0, 0.0],
            );
        }
        Skeleton::new(js).unwrap()
    }

    #[test]
    fn mixamo_layout_is_174_and_roundtrips_kept_joints() {
        let clip = animate(mixamo_skeleton(false), 60, &[]);
        let opts = EncodeOptions {
            layout: LayoutKind::Mixamo,
            ..EncodeOptions::default()
        };
        let (features, meta) = encode(&clip, &opts).unwrap();
        assert_eq!(meta.channels(), 174);
        assert_eq!(features.dim(), 174);
        assert_eq!(feature_slice_for_metrics(&meta), 0..168);
        let r = meta.reduction.as_ref().unwrap();
        let names: Vec<&str> = r
            .kept
            .iter()
            .map(|&j| match_name(&clip.skeleton.joint(j).name))
            .collect();
        assert_eq!(names, MIXAMO_CORPS.to_vec());
        assert!(r.collapsed.is_empty());
        let contact_names: Vec<&str> = meta
            .contacts
            .joints
            .iter()
            .map(|&j| match_name(&clip.skeleton.joint(j).name))
            .collect();
        assert_eq!(
            contact_names,
            ["LeftToe_End", "RightToe_End", "LeftToeBase", "RightToeBase"]
        );
        assert_eq!(meta.layout.slots[24].offset, 144);
        assert_eq!(
            meta.layout.slots[28],
            Slot {
                kind: SlotKind::Root,
                offset: 168
            }
        );

        // Full decode: the kept joints follow the clip exactly; dropped ones hold frame 0.
        let (back, _) = decode(&features, &meta).unwrap();
        assert_eq!(back.skeleton, clip.skeleton);
        let pairs: Vec<(usize, usize)> = r.kept.iter().map(|&j| (j, j)).collect();
        let err = assert_fk_close(&clip, &back, &pairs, 1e-4 * 1.7);
        println!("mixamo round trip (kept joints): max FK error {err:.3e} m");
        let thumb = clip.skeleton.find("mixamorig:LeftHandThumb1").unwrap();
        assert!(back.poses[30].rotations[thumb].abs_diff_eq(clip.poses[0].rotations[thumb], 1e-12));
        // Model-skeleton decode matches the same kept joints.
        let (model, _) = decode_model(&features, &meta).unwrap();
        let pairs: Vec<(usize, usize)> = r.kept.iter().enumerate().map(|(m, &j)| (j, m)).collect();
        assert_fk_close(&clip, &model, &pairs, 1e-4 * 1.7);
    }

    #[test]
    fn mixamo_absorbs_a_dropped_root_above_hips() {
        // An `Armature` root above Hips (as Blender exports): Hips becomes the model root and its
        // world transform is kept exactly.
        let mut js = vec![joint("Armature", None, [0.0, 0.0, 0.0], true)];
        for j in mixamo_skeleton(false).joints() {
            js.push(Joint {
                parent: Some(j.parent.map_or(0, |p| p + 1)),
                ..j.clone()
            });
        }
        let clip = animate(Skeleton::new(js).unwrap(), 30, &[]);
        let opts = EncodeOptions {
            layout: LayoutKind::Mixamo,
            ..EncodeOptions::default()
        };
        let (features, meta) = encode(&clip, &opts).unwrap();
        assert_eq!(meta.channels(), 174);
        assert_eq!(meta.root_joint(), 1);
        let (back, _) = decode(&features, &meta).unwrap();
        let kept = &meta.reduction.as_ref().unwrap().kept;
        let pairs: Vec<(usize, usize)> = kept.iter().map(|&j| (j, j)).collect();
        let err = assert_fk_close(&clip, &back, &pairs, 1e-4 * 1.7);
        println!("mixamo with a dropped root: max FK error {err:.3e} m");
    }

    #[test]
    fn mixamo_rejects_missing_and_between_joints() {
        let mut js = mixamo_skeleton(false).joints().to_vec();
        let i = js
            .iter()
            .position(|j| j.name == "mixamorig:LeftToe_End")
            .unwrap();
        js[i].name = "mixamorig:LeftToe_Tip".into();
        let clip = animate(Skeleton::new(js).unwrap(), 3, &[]);
        let opts = EncodeOptions {
            layout: LayoutKind::Mixamo,
            ..EncodeOptions::default()
        };
        let err = encode(&clip, &opts).unwrap_err().to_string();
        assert!(
            err.contains("Problem in this skeleton") && err.contains("'LeftToe_End'"),
            "{err}"
        );

        let clip = animate(mixamo_skeleton(true), 30, &[]);
        let err = encode(&clip, &opts).unwrap_err().to_string();
        assert!(
            err.contains("mixamorig:Spine3") && err.contains("--allow-collapse"),
            "{err}"
        );
        let (features, meta) = encode(
            &clip,
            &EncodeOptions {
                allow_collapse: true,
                ..opts
            },
        )
        .unwrap();
        assert_eq!(meta.channels(), 174);
        let spine3 = clip.skeleton.find("mixamorig:Spine3").unwrap();
        assert_eq!(meta.reduction.as_ref().unwrap().collapsed, vec![spine3]);
        // Collapsing composes rotations, so joints below the collapse keep their orientation
        // relative to Spine2 but lose Spine3's bone: the model-skeleton Neck sits at Spine2 +
        // R·(offset sum), close to but not exactly the original.
        let (model, _) = decode_model(&features, &meta).unwrap();
        assert_eq!(model.skeleton.len(), 24);
    }
}
