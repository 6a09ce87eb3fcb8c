//! Conversion between the file form ([`Motion`]: file units, file axes, Euler degrees) and the
//! working form ([`Clip`]: metres, Y-up, quaternions), and back.
//!
//! [`to_clip`] applies, in this order (MOTION.md §5): reference-frame trim (§5.4) → up axis
//! (§5.3) → units (§5.2). Frame-rate changes are not done here (see `resample`).
//! * **Translation mode** (§4, §8 #13): position channels on non-root joints are absolute (they
//!   replace OFFSET components) or deltas (added to OFFSET); `auto` votes per joint on frame 0.
//!   The root is always absolute, so its OFFSET is ignored on the axes it has channels for.
//! * **Up axis**: conjugation by the rotation A taking the file's up direction to +Y:
//!   `o′ = A·o`, `R′ = A·R·Aᵀ`, `t′ = A·t`. For Z-up, `A = R_x(−90°)`, (x, y, z) → (x, z, −y).
//! * **Up-axis detection** (`auto`): +Y unless the root-height cue of §5.3 and ground contact
//!   (distant limbs sharing the bottom of the rest pose) agree on another axis, in the rest pose
//!   and over the frames alike; see `detect_up_axis`.
//! * **Units**: u metres per file unit; offsets and translations are multiplied by u.
//!
//! [`to_motion`] inverts all of it using the [`Conversion`] record and the source file as template
//! (channel lists, orders and frame-0 angles): quaternions go back to Euler angles in each joint's
//! channel order with continuity (MOTION.md §2), so unwrapped angles (436°) round-trip.

use crate::bvh::Warning;
use crate::error::{Error, Result};
use crate::fk::{rest_pose, world_pose};
use crate::motion::{Clip, Frames, Motion, Pose};
use crate::rotation::{euler_to_quat, quat_to_euler};
use crate::skeleton::{Axis, Channel, Skeleton, TranslationMode};
use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// A signed coordinate axis of the file that points up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum UpAxis {
    /// +X is up.
    X,
    /// −X is up.
    NegX,
    /// +Y is up (the BVH convention; no conversion).
    Y,
    /// −Y is up.
    NegY,
    /// +Z is up (MakeHuman, some mocap exports).
    Z,
    /// −Z is up.
    NegZ,
}

impl UpAxis {
    /// All six signed axes, +Y first.
    pub const ALL: [UpAxis; 6] = [
        UpAxis::Y,
        UpAxis::Z,
        UpAxis::X,
        UpAxis::NegY,
        UpAxis::NegZ,
        UpAxis::NegX,
    ];

    /// The up direction in file coordinates.
    pub fn direction(self) -> DVec3 {
        match self {
            UpAxis::X => DVec3::X,
            UpAxis::NegX => DVec3::NEG_X,
            UpAxis::Y => DVec3::Y,
            UpAxis::NegY => DVec3::NEG_Y,
            UpAxis::Z => DVec3::Z,
            UpAxis::NegZ => DVec3::NEG_Z,
        }
    }

    /// The rotation A that maps file coordinates to Y-up coordinates (`A·direction() = +Y`).
    pub fn to_y_up(self) -> DQuat {
        match self {
            UpAxis::Y => DQuat::IDENTITY,
            UpAxis::NegY => DQuat::from_rotation_x(PI),
            UpAxis::Z => DQuat::from_rotation_x(-FRAC_PI_2),
            UpAxis::NegZ => DQuat::from_rotation_x(FRAC_PI_2),
            UpAxis::X => DQuat::from_rotation_z(FRAC_PI_2),
            UpAxis::NegX => DQuat::from_rotation_z(-FRAC_PI_2),
        }
    }

    /// Parses `x`, `y`, `z`, optionally with a leading `+` or `-` (case-insensitive).
    pub fn parse(s: &str) -> Option<UpAxis> {
        Some(match s.to_ascii_lowercase().as_str() {
            "x" | "+x" => UpAxis::X,
            "-x" => UpAxis::NegX,
            "y" | "+y" => UpAxis::Y,
            "-y" => UpAxis::NegY,
            "z" | "+z" => UpAxis::Z,
            "-z" => UpAxis::NegZ,
            _ => return None,
        })
    }

    /// The short name (`y`, `-z`, ...), as accepted by [`UpAxis::parse`].
    pub fn name(self) -> &'static str {
        match self {
            UpAxis::X => "x",
            UpAxis::NegX => "-x",
            UpAxis::Y => "y",
            UpAxis::NegY => "-y",
            UpAxis::Z => "z",
            UpAxis::NegZ => "-z",
        }
    }
}

/// Whether to drop leading reference (T-pose) frames (MOTION.md §5.4).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrimStart {
    /// Drop frame 0 when it looks like a reference pose (the §5.4 rule).
    #[default]
    Auto,
    /// Drop exactly this many leading frames.
    Frames(usize),
    /// Keep every frame.
    None,
}

/// How to convert a file-form [`Motion`] into a working-form [`Clip`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ConvertOptions {
    /// Metres per file unit; `None` applies the height heuristic of MOTION.md §5.2.
    pub unit_scale: Option<f64>,
    /// The file's up axis; `None` detects it (MOTION.md §5.3).
    pub up_axis: Option<UpAxis>,
    /// Meaning of non-root position channels; `None` decides per file (MOTION.md §8 #13).
    pub translation_mode: Option<TranslationMode>,
    /// Leading-frame trim.
    pub trim_start: TrimStart,
}

impl ConvertOptions {
    /// No conversion at all: unit scale 1, Y-up, no trim, automatic translation mode. FK on the
    /// resulting clip is FK of the file in its own units and axes.
    pub fn file_units() -> ConvertOptions {
        ConvertOptions {
            unit_scale: Some(1.0),
            up_axis: Some(UpAxis::Y),
            translation_mode: None,
            trim_start: TrimStart::None,
        }
    }
}

/// Everything [`to_clip`] decided, enough to invert it; stored in model files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Conversion {
    /// Metres per file unit (u).
    pub unit_scale: f64,
    /// Whether u came from the fallback `1.7/H` (no rule applied), which deserves a warning.
    pub unit_scale_assumed: bool,
    /// The file's up axis; A = `up_axis.to_y_up()`.
    pub up_axis: UpAxis,
    /// Whether the up axis was detected (rather than given).
    pub up_axis_detected: bool,
    /// Relative margin of the detected up axis over the runner-up, `(best − second)/best`, where
    /// +Y competes with its prior (MOTION.md §5.3; see the up-axis rule in this module).
    pub up_axis_margin: Option<f64>,
    /// Meaning of non-root position channels.
    pub translation_mode: TranslationMode,
    /// Leading frames dropped.
    pub trimmed_frames: usize,
    /// Why frames were or were not dropped.
    pub trim_reason: String,
    /// The source file's frame time (s).
    pub source_frame_time: f64,
    /// The source file's frame count (before the trim).
    pub source_frame_count: usize,
    /// Rest-pose height H in file units, along the up axis, as used by the unit heuristic.
    pub height_file_units: f64,
}

/// The local pose of one frame row in the file's units and axes (rotations from the Euler
/// channels in degrees; translations per [`TranslationMode`], the root always absolute).
pub fn local_pose(skeleton: &Skeleton, row: &[f64], mode: TranslationMode) -> Pose {
    let n = skeleton.len();
    let mut rotations = Vec::with_capacity(n);
    let mut translations = Vec::with_capacity(n);
    let mut axes = Vec::with_capacity(3);
    let mut angles = Vec::with_capacity(3);
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let start = skeleton.channel_start(j);
        let values = &row[start..start + joint.channels.len()];
        axes.clear();
        angles.clear();
        let mut t = joint.offset;
        let delta = joint.parent.is_some() && mode == TranslationMode::Delta;
        for (c, &v) in joint.channels.iter().zip(values) {
            if let Some(a) = c.rotation_axis() {
                axes.push(a);
                angles.push(v.to_radians());
            } else if let Some(a) = c.position_axis() {
                let i = a.index();
                t[i] = if delta { joint.offset[i] + v } else { v };
            }
        }
        rotations.push(euler_to_quat(&axes, &angles));
        translations.push(t);
    }
    Pose {
        rotations,
        translations,
    }
}

/// Decides the translation mode from frame 0 (MOTION.md §8 #13): a joint votes absolute when its
/// position channels ≈ OFFSET, delta when they ≈ 0 with a non-zero OFFSET; majority wins, ties
/// and no votes give absolute. Returns the mode and the (absolute, delta) vote counts.
pub fn detect_translation_mode(motion: &Motion) -> (TranslationMode, usize, usize) {
    let skel = &motion.skeleton;
    if motion.frame_count == 0 || skel.channel_count() == 0 {
        return (TranslationMode::Absolute, 0, 0);
    }
    let row = motion.frames.row(0);
    let (mut abs, mut delta) = (0usize, 0usize);
    for (j, joint) in skel.joints().iter().enumerate().skip(1) {
        let start = skel.channel_start(j);
        let (mut d_abs, mut d_delta, mut o_len) = (0.0f64, 0.0f64, 0.0f64);
        let mut any = false;
        for (k, c) in joint.channels.iter().enumerate() {
            if let Some(a) = c.position_axis() {
                let v = row[start + k];
                let o = joint.offset[a.index()];
                d_abs = d_abs.max((v - o).abs());
                d_delta = d_delta.max(v.abs());
                o_len = o_len.max(o.abs());
                any = true;
            }
        }
        if !any || o_len <= 0.0 {
            continue;
        }
        // A clear winner only: animated joints whose frame 0 is far from both do not vote.
        if d_abs < 0.5 * d_delta && d_abs < 0.5 * o_len {
            abs += 1;
        } else if d_delta < 0.5 * d_abs && d_delta < 0.5 * o_len {
            delta += 1;
        }
    }
    let mode = if delta > abs {
        TranslationMode::Delta
    } else {
        TranslationMode::Absolute
    };
    (mode, abs, delta)
}

/// Angle (radians) of the rotation between two unit quaternions.
fn angle_between(a: DQuat, b: DQuat) -> f64 {
    2.0 * a.dot(b).abs().clamp(0.0, 1.0).acos()
}

/// The §5.4 decision: how many leading frames to drop and why.
fn decide_trim(motion: &Motion, mode: TranslationMode, trim: TrimStart) -> Result<(usize, String)> {
    let n = motion.frame_count;
    match trim {
        TrimStart::None => return Ok((0, "trim disabled".into())),
        TrimStart::Frames(k) => {
            if k >= n {
                return Err(Error::Invalid {
                    field: "trim_start".into(),
                    message: format!("cannot drop {k} of {n} frames"),
                });
            }
            return Ok((k, format!("dropped {k} leading frame(s) as requested")));
        }
        TrimStart::Auto => {}
    }
    if n < 2 {
        return Ok((0, "kept frame 0 (fewer than 2 frames)".into()));
    }
    let skel = &motion.skeleton;
    // Rule 2: ≥ 90% of frame 0's rotation channels are exactly 0 and frame 1's are not.
    let rot_cols: Vec<usize> = skel
        .joints()
        .iter()
        .enumerate()
        .flat_map(|(j, joint)| {
            let s = skel.channel_start(j);
            joint
                .channels
                .iter()
                .enumerate()
                .filter(|(_, c)| c.rotation_axis().is_some())
                .map(move |(k, _)| s + k)
        })
        .collect();
    if !rot_cols.is_empty() {
        let zero_frac = |f: usize| {
            let row = motion.frames.row(f);
            rot_cols.iter().filter(|&&c| row[c] == 0.0).count() as f64 / rot_cols.len() as f64
        };
        let (z0, z1) = (zero_frac(0), zero_frac(1));
        if z0 >= 0.9 && z1 < 0.9 {
            return Ok((
                1,
                format!(
                    "dropped frame 0: {:.0}% of its rotation channels are exactly 0 (frame 1: {:.0}%)",
                    z0 * 100.0,
                    z1 * 100.0
                ),
            ));
        }
    }
    // Rule 1: a jump > 45° from frame 0 to 1 while the motion after it is smooth.
    if n < 3 {
        return Ok((0, "kept frame 0 (too few frames to judge)".into()));
    }
    let rot_joints: Vec<usize> = (0..skel.len())
        .filter(|&j| skel.joint(j).has_rotation())
        .collect();
    if rot_joints.is_empty() {
        return Ok((0, "kept frame 0 (no rotation channels)".into()));
    }
    let poses: Vec<Pose> = (0..n)
        .map(|f| local_pose(skel, motion.frames.row(f), mode))
        .collect();
    let max_change = |f: usize| {
        rot_joints
            .iter()
            .map(|&j| angle_between(poses[f].rotations[j], poses[f + 1].rotations[j]))
            .fold(0.0f64, f64::max)
    };
    let first = max_change(0);
    let mut later: Vec<f64> = (1..n - 1).map(max_change).collect();
    later.sort_by(f64::total_cmp);
    let idx = ((0.99 * later.len() as f64).ceil() as usize).clamp(1, later.len()) - 1;
    let p99 = later[idx];
    let (first_deg, p99_deg) = (first.to_degrees(), p99.to_degrees());
    if first_deg > 45.0 && p99_deg < 15.0 {
        Ok((
            1,
            format!(
                "dropped frame 0: {first_deg:.1}° jump to frame 1, 99th percentile of later changes {p99_deg:.1}°"
            ),
        ))
    } else {
        Ok((
            0,
            format!(
                "kept frame 0: jump to frame 1 {first_deg:.1}°, 99th percentile of later changes {p99_deg:.1}°"
            ),
        ))
    }
}

/// Extent (max − min) of points along a direction.
fn extent_along(points: &[DVec3], d: DVec3) -> f64 {
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let v = p.dot(d);
            (lo.min(v), hi.max(v))
        });
    if lo.is_finite() { hi - lo } else { 0.0 }
}

/// Joint and End Site world positions of a pose.
fn pose_points(skel: &Skeleton, pose: &Pose) -> Vec<DVec3> {
    let w = world_pose(skel, pose);
    let mut pts = w.positions.clone();
    pts.extend(crate::fk::end_site_positions(skel, &w));
    pts
}

// Tunables of the up-axis rule (MOTION.md §5.3 as refined here; see `detect_up_axis`).
/// Contact band: points within this fraction of the pose's largest extent above its lowest point.
const CONTACT_BAND: f64 = 0.05;
/// Contact asymmetry (fraction of the skeleton's diameter) below which an axis shows no ground
/// contact, and from which it shows full contact; linear in between.
const CONTACT_NONE: f64 = 0.2;
/// See [`CONTACT_NONE`].
const CONTACT_FULL: f64 = 0.5;
/// A challenger must beat the evidence for +Y by this factor (the BVH convention is +Y).
const UP_PRIOR: f64 = 1.2;
/// Weight of +Y's root height when its rest pose shows no ground contact (fish, snakes, spread
/// wings): +Y keeps half its credit without contact, all of it with contact.
const Y_WITHOUT_CONTACT: f64 = 0.5;
/// Floor on +Y's evidence (fraction of the pose size), so ratios stay finite.
const EVIDENCE_FLOOR: f64 = 0.02;
/// The rest pose is used only when it is at least this fraction of the frames' size (a
/// collapsed rest pose says nothing about the figure).
const REST_MIN_SIZE: f64 = 0.25;

/// The frames alone must favour another axis by this margin to earn a warning: weaker
/// disagreements are common (folded wings, a sprint's lean) and mean nothing.
const FRAMES_NOTE_MARGIN: f64 = 0.6;

/// Index of +Y in [`UpAxis::ALL`].
const Y_INDEX: usize = 0;
/// Opposite of `UpAxis::ALL[k]` is `UpAxis::ALL[(k + 3) % 6]`.
fn opposite(k: usize) -> usize {
    (k + 3) % 6
}

/// The skeleton as an undirected tree over joints then End Sites (the order of [`pose_points`]),
/// with rest bone lengths as edge weights, for distances along the bones.
struct BoneTree {
    /// Neighbours and bone lengths per node.
    adjacency: Vec<Vec<(usize, f64)>>,
    /// The largest distance along the bones between two nodes (0 for a point-like skeleton).
    diameter: f64,
}

impl BoneTree {
    fn new(skel: &Skeleton) -> BoneTree {
        let n = skel.len();
        let mut adjacency: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        let link = |adj: &mut Vec<Vec<(usize, f64)>>, a: usize, b: usize, len: f64| {
            adj[a].push((b, len));
            adj[b].push((a, len));
        };
        for (j, joint) in skel.joints().iter().enumerate() {
            if let Some(p) = joint.parent {
                link(&mut adjacency, j, p, joint.offset.length());
            }
        }
        for (j, joint) in skel.joints().iter().enumerate() {
            for e in &joint.end_sites {
                adjacency.push(Vec::new());
                let node = adjacency.len() - 1;
                link(&mut adjacency, node, j, e.length());
            }
        }
        let mut tree = BoneTree {
            adjacency,
            diameter: 0.0,
        };
        let all: Vec<usize> = (0..tree.adjacency.len()).collect();
        tree.diameter = tree.spread(&all);
        tree
    }

    /// Distances along the bones from `source` to every node.
    fn distances_from(&self, source: usize) -> Vec<f64> {
        let mut dist = vec![f64::NAN; self.adjacency.len()];
        dist[source] = 0.0;
        let mut stack = vec![source];
        while let Some(u) = stack.pop() {
            for &(v, len) in &self.adjacency[u] {
                if dist[v].is_nan() {
                    dist[v] = dist[u] + len;
                    stack.push(v);
                }
            }
        }
        dist
    }

    /// Largest distance along the bones between two of `nodes`. A double sweep is exact on a
    /// tree: the node farthest from any node of the set is an end of the set's longest path.
    fn spread(&self, nodes: &[usize]) -> f64 {
        let farthest = |from: usize| {
            let d = self.distances_from(from);
            nodes
                .iter()
                .map(|&k| (k, d[k]))
                .fold(
                    (from, 0.0f64),
                    |best, c| if c.1 > best.1 { c } else { best },
                )
        };
        match nodes.first() {
            Some(&first) => farthest(farthest(first).0).1,
            None => 0.0,
        }
    }
}

/// What one view (the rest pose, or the animated frames) says about each signed axis of
/// [`UpAxis::ALL`], averaged over its poses; lengths are fractions of each pose's largest extent.
#[derive(Clone, Copy, Debug)]
struct AxisEvidence {
    /// How far the root sits above the lowest point along the axis (the §5.3 cue).
    root_height: [f64; 6],
    /// Spread along the bones of the points in the contact band at the bottom, over the
    /// skeleton's diameter: ≈ 1 when distant limbs (feet) touch the floor together, ≈ 0 when the
    /// bottom is one tip (a nose, a tail, a head).
    contact: [f64; 6],
    /// Mean largest extent of the poses (file units).
    size: f64,
}

impl AxisEvidence {
    /// Contact at the bottom minus contact at the top: the sign-asymmetric part. A thin axis has
    /// wide bands at both ends and a bilateral axis has mirror-image ends, so both cancel.
    fn contact_asymmetry(&self, k: usize) -> f64 {
        self.contact[k] - self.contact[opposite(k)]
    }
}

/// Evidence from poses given as point sets ([`pose_points`] order); `None` when every pose is
/// a single point.
fn axis_evidence(tree: &BoneTree, poses: &[Vec<DVec3>]) -> Option<AxisEvidence> {
    let mut ev = AxisEvidence {
        root_height: [0.0; 6],
        contact: [0.0; 6],
        size: 0.0,
    };
    let mut count = 0usize;
    let mut band = Vec::new();
    for pts in poses {
        let size = [DVec3::X, DVec3::Y, DVec3::Z]
            .iter()
            .map(|&d| extent_along(pts, d))
            .fold(0.0f64, f64::max);
        if size <= 0.0 {
            continue;
        }
        count += 1;
        ev.size += size;
        for (k, ax) in UpAxis::ALL.iter().enumerate() {
            let d = ax.direction();
            let lowest = pts.iter().map(|p| p.dot(d)).fold(f64::INFINITY, f64::min);
            ev.root_height[k] += (pts[0].dot(d) - lowest) / size;
            band.clear();
            band.extend((0..pts.len()).filter(|&i| pts[i].dot(d) - lowest <= CONTACT_BAND * size));
            if tree.diameter > 0.0 {
                ev.contact[k] += tree.spread(&band) / tree.diameter;
            }
        }
    }
    if count == 0 {
        return None;
    }
    let n = count as f64;
    for k in 0..6 {
        ev.root_height[k] /= n;
        ev.contact[k] /= n;
    }
    ev.size /= n;
    Some(ev)
}

/// 0 below [`CONTACT_NONE`], 1 from [`CONTACT_FULL`], linear in between.
fn contact_weight(asymmetry: f64) -> f64 {
    ((asymmetry - CONTACT_NONE) / (CONTACT_FULL - CONTACT_NONE)).clamp(0.0, 1.0)
}

/// The outcome of up-axis detection.
#[derive(Clone, Debug)]
struct UpAxisDecision {
    /// The chosen axis.
    axis: UpAxis,
    /// How far the decision is from flipping, relative: `(best − runner-up)/best`, with +Y
    /// scored at [`UP_PRIOR`].
    margin: f64,
    /// Evidence per axis relative to +Y's (+Y itself is 1); a challenger needs ≥ [`UP_PRIOR`].
    scores: [(UpAxis, f64); 6],
}

/// Combines views: a challenger's evidence is its root height times its contact weight, over
/// +Y's root height (weighted by +Y's own contact, at least [`Y_WITHOUT_CONTACT`]); it must hold
/// in every view, so the smallest ratio counts. `contact` is the view whose contact is trusted;
/// `views` is not empty.
fn decide_up_axis(views: &[AxisEvidence], contact: &AxisEvidence) -> UpAxisDecision {
    let weights: [f64; 6] = std::array::from_fn(|k| contact_weight(contact.contact_asymmetry(k)));
    let mut ratio = [f64::INFINITY; 6];
    for v in views {
        let y =
            (v.root_height[Y_INDEX] * weights[Y_INDEX].max(Y_WITHOUT_CONTACT)).max(EVIDENCE_FLOOR);
        for k in 0..6 {
            ratio[k] = ratio[k].min(v.root_height[k] * weights[k] / y);
        }
    }
    ratio[Y_INDEX] = 1.0;
    let scores: [(UpAxis, f64); 6] = std::array::from_fn(|k| (UpAxis::ALL[k], ratio[k]));
    let mut challengers: Vec<(UpAxis, f64)> = scores[1..].to_vec();
    challengers.sort_by(|a, b| b.1.total_cmp(&a.1));
    let (best, second) = (challengers[0], challengers[1]);
    let (axis, margin) = if best.1 >= UP_PRIOR {
        (best.0, (best.1 - second.1.max(UP_PRIOR)) / best.1)
    } else {
        (UpAxis::Y, (UP_PRIOR - best.1) / UP_PRIOR)
    };
    UpAxisDecision {
        axis,
        margin,
        scores,
    }
}

/// Detects the up axis (MOTION.md §5.3) from file-unit poses, with a strong prior for +Y (the
/// BVH convention, and what Blender assumes). Another signed axis d is chosen only when, in the
/// rest pose and averaged over the frames alike, the root sits at least [`UP_PRIOR`] times
/// higher above the lowest point along d than along +Y, *and* the rest pose is grounded along
/// d: distant limbs share the contact band at the bottom but not at the top. The root cue alone
/// fails on animals whose root is at one end of a long body or on the ground; the contact cue
/// alone fails on fish, snakes and spread wings, where the prior decides.
///
/// Contact comes from the rest pose (a standing bind pose; jumps and sprints have few feet
/// down), or from the frames when the rest pose is collapsed. Also returns, when the frames
/// alone would pick another axis by a margin of at least [`FRAMES_NOTE_MARGIN`], that axis and
/// its margin (e.g. a root rotation that lays a Y-up rest pose along Z).
fn detect_up_axis(skel: &Skeleton, poses: &[Pose]) -> (UpAxisDecision, Option<(UpAxis, f64)>) {
    let tree = BoneTree::new(skel);
    // At most ~256 evenly spaced frames: the evidence is an average, not a per-frame property.
    let step = poses.len().div_ceil(256).max(1);
    let frame_points: Vec<Vec<DVec3>> = poses
        .iter()
        .step_by(step)
        .map(|p| pose_points(skel, p))
        .collect();
    let frames = axis_evidence(&tree, &frame_points);
    let rest = axis_evidence(&tree, &[pose_points(skel, &rest_pose(skel))])
        .filter(|r| frames.is_none_or(|f| r.size >= REST_MIN_SIZE * f.size));
    match (rest, frames) {
        (Some(r), Some(f)) => {
            let decision = decide_up_axis(&[r, f], &r);
            let alone = decide_up_axis(&[f], &f);
            let note = (alone.axis != decision.axis && alone.margin >= FRAMES_NOTE_MARGIN)
                .then_some((alone.axis, alone.margin));
            (decision, note)
        }
        (Some(v), None) | (None, Some(v)) => (decide_up_axis(&[v], &v), None),
        // No extent anywhere: nothing to go on but the convention.
        (None, None) => (
            UpAxisDecision {
                axis: UpAxis::Y,
                margin: 0.0,
                scores: UpAxis::ALL.map(|a| (a, if a == UpAxis::Y { 1.0 } else { 0.0 })),
            },
            None,
        ),
    }
}

/// Rest-pose extent along +Y (joints and End Sites) of a skeleton whose offsets are Y-up, in its
/// own units — the "H" of tolerances like `1e-5·H`. Flat creatures (extent along Y below 10% of
/// the largest extent) use the largest extent instead. 0 only when every rest point coincides.
pub fn skeleton_height(skeleton: &Skeleton) -> f64 {
    let pts = pose_points(skeleton, &rest_pose(skeleton));
    let ey = extent_along(&pts, DVec3::Y);
    let emax = [DVec3::X, DVec3::Y, DVec3::Z]
        .iter()
        .map(|&d| extent_along(&pts, d))
        .fold(0.0f64, f64::max);
    if ey < 0.1 * emax { emax } else { ey }
}

/// Height H (file units) along `up` used by the unit heuristic: the rest pose, or frame 0 when the
/// rest pose is degenerate (below 20% of its largest extent along up), or else the largest
/// extent (creatures that lie flat). Also returns which fallback was used, if any, and whether H
/// is then a body length rather than a height.
fn heuristic_height(
    skel: &Skeleton,
    first: Option<&Pose>,
    up: DVec3,
) -> (f64, Option<&'static str>, bool) {
    let rest = pose_points(skel, &rest_pose(skel));
    let emax = [DVec3::X, DVec3::Y, DVec3::Z]
        .iter()
        .map(|&d| extent_along(&rest, d))
        .fold(0.0f64, f64::max);
    let h = extent_along(&rest, up);
    if h >= 0.2 * emax {
        return (h, None, false);
    }
    if let Some(p) = first {
        let h0 = extent_along(&pose_points(skel, p), up);
        if h0 >= 0.2 * emax {
            return (h0, Some("frame 0 (the rest pose is flat along up)"), false);
        }
    }
    (
        emax,
        Some("the largest rest extent (the skeleton is flat along up)"),
        true,
    )
}

/// Converts a file-form motion into a working-form clip: trim → up axis → units (MOTION.md §5).
/// Angles become quaternions; offsets and translations become metres, Y-up.
pub fn to_clip(motion: &Motion, opts: &ConvertOptions) -> Result<(Clip, Conversion, Vec<Warning>)> {
    let mut warnings = Vec::new();
    let skel = &motion.skeleton;
    if let Some(u) = opts.unit_scale
        && !(u.is_finite() && u > 0.0)
    {
        return Err(Error::Invalid {
            field: "unit_scale".into(),
            message: format!("must be a positive finite number of metres per file unit, got {u}"),
        });
    }

    let mode = match opts.translation_mode {
        Some(m) => m,
        None => {
            let (m, a, d) = detect_translation_mode(motion);
            if a > 0 && d > 0 {
                warnings.push(Warning::general(format!(
                    "non-root position channels: {a} joint(s) look absolute and {d} look like deltas; using {m:?}"
                )));
            }
            m
        }
    };

    let (trimmed, trim_reason) = decide_trim(motion, mode, opts.trim_start)?;
    if trimmed > 0 && opts.trim_start == TrimStart::Auto {
        warnings.push(Warning::general(format!(
            "{trim_reason} (keep it with trim_start = none; on the command line, --trim-start none)"
        )));
    }

    let poses: Vec<Pose> = (trimmed..motion.frame_count)
        .map(|f| {
            if skel.channel_count() == 0 {
                rest_pose(skel)
            } else {
                local_pose(skel, motion.frames.row(f), mode)
            }
        })
        .collect();

    let (up, detected, margin) = match opts.up_axis {
        Some(a) => (a, false, None),
        None => {
            let (decision, frames_suggest) = detect_up_axis(skel, &poses);
            let (a, m) = (decision.axis, decision.margin);
            if m < 0.2 {
                let list: Vec<String> = decision
                    .scores
                    .iter()
                    .map(|(ax, s)| format!("{}: {s:.3}", ax.name()))
                    .collect();
                warnings.push(Warning::general(format!(
                    "up axis detected as {} with a margin of only {:.0}% (evidence relative to +y, {UP_PRIOR} needed: {}); set the up axis explicitly if this is wrong",
                    a.name(),
                    m * 100.0,
                    list.join(", ")
                )));
            }
            if let Some((other, om)) = frames_suggest {
                warnings.push(Warning::general(format!(
                    "up axis detected as {} from the rest pose and frames together, but the frames alone suggest {} (margin {:.0}%), e.g. a root rotation that reorients the figure; set the up axis explicitly if {} is right",
                    a.name(),
                    other.name(),
                    om * 100.0,
                    other.name()
                )));
            }
            (a, true, Some(m))
        }
    };

    let (height, fallback, is_length) = heuristic_height(skel, poses.first(), up.direction());
    if let Some(why) = fallback {
        warnings.push(Warning::general(format!(
            "height for the unit heuristic taken from {why}: {height:.4} file units"
        )));
    }
    // A flat creature's length is judged against body lengths (a 4 m snake), not heights.
    let max_metres = if is_length { 10.0 } else { 3.0 };
    let (u, assumed) = match opts.unit_scale {
        Some(u) => (u, false),
        None if (0.3..=max_metres).contains(&height) => (1.0, false),
        None if (100.0..=100.0 * max_metres).contains(&height) => (0.01, false),
        None if height > 0.0 => {
            let u = 1.7 / height;
            warnings.push(Warning::general(format!(
                "units unknown: rest height is {height:.4} file units; assuming a 1.7 m tall subject, u = {u:.6} m per unit (set the unit scale to override)"
            )));
            (u, true)
        }
        None => {
            warnings.push(Warning::general(
                "the skeleton has no extent; assuming metres (u = 1)",
            ));
            (1.0, true)
        }
    };

    let a = up.to_y_up();
    let a_inv = a.conjugate();
    let mut out_skel = skel.clone();
    for joint in out_skel.joints_mut() {
        joint.offset = (a * joint.offset) * u;
        for e in &mut joint.end_sites {
            *e = (a * *e) * u;
        }
    }
    let poses = poses
        .into_iter()
        .map(|p| Pose {
            rotations: p
                .rotations
                .iter()
                .map(|&q| (a * q * a_inv).normalize())
                .collect(),
            translations: p.translations.iter().map(|&t| (a * t) * u).collect(),
        })
        .collect();

    let conv = Conversion {
        unit_scale: u,
        unit_scale_assumed: assumed,
        up_axis: up,
        up_axis_detected: detected,
        up_axis_margin: margin,
        translation_mode: mode,
        trimmed_frames: trimmed,
        trim_reason,
        source_frame_time: motion.frame_time,
        source_frame_count: motion.frame_count,
        height_file_units: height,
    };
    Ok((
        Clip {
            skeleton: out_skel,
            poses,
            frame_time: motion.frame_time,
        },
        conv,
        warnings,
    ))
}

/// The Euler triple equivalent to `cand` nearest (L1, per component 2π shifts) to `prev`.
fn shift_near(cand: [f64; 3], prev: [f64; 3]) -> ([f64; 3], f64) {
    let mut out = cand;
    let mut dist = 0.0;
    for k in 0..3 {
        out[k] = cand[k] + TAU * ((prev[k] - cand[k]) / TAU).round();
        dist += (out[k] - prev[k]).abs();
    }
    (out, dist)
}

/// Wraps an angle to (−π, π].
fn wrap(a: f64) -> f64 {
    let w = a - TAU * (a / TAU).round();
    if w <= -PI { w + TAU } else { w }
}

/// Euler angles (radians) for the joint's rotation axes (1 to 3, channel order) of `q`, nearest
/// to `prev` (same length) among the equivalent solutions (MOTION.md §2 continuity).
/// Subsets of 1 or 2 axes are decomposed with the missing axes appended, which are then dropped
/// (they are ≈ 0 for rotations that came from such a joint).
pub fn euler_near(q: DQuat, axes: &[Axis], prev: &[f64]) -> Vec<f64> {
    let k = axes.len();
    if k == 0 {
        return Vec::new();
    }
    let mut order = [Axis::X; 3];
    order[..k].copy_from_slice(axes);
    let mut m = k;
    for a in [Axis::X, Axis::Y, Axis::Z] {
        if m < 3 && !axes.contains(&a) {
            order[m] = a;
            m += 1;
        }
    }
    let p = quat_to_euler(q, order);
    let alt = [p[0] + PI, PI - p[1], p[2] + PI];
    let mut prev3 = [0.0; 3];
    prev3[..k].copy_from_slice(&prev[..k]);
    let mut best: Option<(f64, f64, [f64; 3])> = None;
    for c in [p, alt] {
        // Dropped axes must be ≡ 0; keep the candidate that makes them smallest first.
        let dropped: f64 = (k..3).map(|i| wrap(c[i]).abs()).sum();
        let (s, d) = shift_near(c, prev3);
        let dist: f64 = (0..k).map(|i| (s[i] - prev3[i]).abs()).sum();
        let _ = d;
        let better = match best {
            None => true,
            Some((bd, bdist, _)) => {
                if (dropped - bd).abs() > 1e-6 {
                    dropped < bd
                } else {
                    dist < bdist
                }
            }
        };
        if better {
            best = Some((dropped, dist, s));
        }
    }
    let (_, _, s) = best.unwrap_or((0.0, 0.0, p));
    s[..k].to_vec()
}

/// Converts a working-form clip back to the file form of `template` (the source file): metres →
/// file units, Y-up → file axes, quaternions → Euler degrees in each joint's channel order with
/// continuity (frame 0 nearest the template's first kept frame), positions only where the file
/// has position channels, with the same absolute/delta meaning. Scale channels are written as 1.
pub fn to_motion(clip: &Clip, template: &Motion, conv: &Conversion) -> Result<Motion> {
    let skel = &template.skeleton;
    if clip.skeleton.len() != skel.len() {
        return Err(Error::Invalid {
            field: "clip".into(),
            message: format!(
                "the clip has {} joints but the template skeleton has {}",
                clip.skeleton.len(),
                skel.len()
            ),
        });
    }
    if !(conv.unit_scale.is_finite() && conv.unit_scale > 0.0) {
        return Err(Error::Invalid {
            field: "unit_scale".into(),
            message: format!("must be positive and finite, got {}", conv.unit_scale),
        });
    }
    for (f, p) in clip.poses.iter().enumerate() {
        if p.rotations.len() != skel.len() || p.translations.len() != skel.len() {
            return Err(Error::Invalid {
                field: "clip".into(),
                message: format!("pose {f} does not have one rotation and translation per joint"),
            });
        }
    }
    let n = skel.channel_count();
    let inv_u = 1.0 / conv.unit_scale;
    let a = conv.up_axis.to_y_up();
    let a_inv = a.conjugate();
    let delta = conv.translation_mode == TranslationMode::Delta;

    // Previous angles (radians) per joint, seeded from the template's first kept frame.
    let seed_row = if template.frame_count > 0 && n > 0 {
        Some(
            template
                .frames
                .row(conv.trimmed_frames.min(template.frame_count - 1)),
        )
    } else {
        None
    };
    let joint_axes: Vec<Vec<Axis>> = skel.joints().iter().map(|j| j.rotation_axes()).collect();
    let mut prev: Vec<Vec<f64>> = skel
        .joints()
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            let start = skel.channel_start(j);
            joint
                .channels
                .iter()
                .enumerate()
                .filter(|(_, c)| c.rotation_axis().is_some())
                .map(|(k, _)| seed_row.map_or(0.0, |r| r[start + k].to_radians()))
                .collect()
        })
        .collect();

    let mut values = Vec::with_capacity(clip.poses.len() * n);
    for pose in &clip.poses {
        for (j, joint) in skel.joints().iter().enumerate() {
            let q_file = (a_inv * pose.rotations[j] * a).normalize();
            let angles = if joint_axes[j].is_empty() {
                Vec::new()
            } else {
                euler_near(q_file, &joint_axes[j], &prev[j])
            };
            let t_file = (a_inv * pose.translations[j]) * inv_u;
            let mut r = 0usize;
            for c in &joint.channels {
                let v = if c.rotation_axis().is_some() {
                    let v = angles[r].to_degrees();
                    r += 1;
                    v
                } else if let Some(ax) = c.position_axis() {
                    let i = ax.index();
                    if delta && joint.parent.is_some() {
                        t_file[i] - joint.offset[i]
                    } else {
                        t_file[i]
                    }
                } else {
                    debug_assert!(matches!(
                        c,
                        Channel::Xscale | Channel::Yscale | Channel::Zscale
                    ));
                    1.0
                };
                values.push(v);
            }
            prev[j] = angles;
        }
    }
    let frames = Frames::new(n, clip.poses.len(), values).ok_or_else(|| Error::Invalid {
        field: "clip".into(),
        message: "inconsistent frame values".into(),
    })?;
    Ok(Motion {
        skeleton: skel.clone(),
        frames,
        frame_count: clip.poses.len(),
        frame_time: clip.frame_time,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::{ReadOptions, parse_str};
    use crate::fk::world_positions;
    use std::path::Path;

    fn parse(text: &str) -> Motion {
        parse_str(text, Path::new("t.bvh"), &ReadOptions::default())
            .unwrap()
            .0
    }

    /// A biped-ish chain: root (pelvis) with a leg going down and a spine going up, along `up`
    /// (a BVH axis letter), in units where the subject is `h` tall. Rows are appended verbatim.
    fn biped(up: char, h: f64, rows: &[&str]) -> String {
        let v = |a: f64| match up {
            'y' => format!("0 {a} 0"),
            'z' => format!("0 0 {a}"),
            _ => unreachable!(),
        };
        format!(
            "HIERARCHY\nROOT Hips\n{{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\tJOINT Leg\n\t{{\n\t\tOFFSET {}\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{{\n\t\t\tOFFSET {}\n\t\t}}\n\t}}\n\tJOINT Spine\n\t{{\n\t\tOFFSET {}\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{{\n\t\t\tOFFSET {}\n\t\t}}\n\t}}\n}}\nMOTION\nFrames: {}\nFrame Time: 0.0333333\n{}\n",
            v(-0.25 * h),
            v(-0.25 * h),
            v(0.2 * h),
            v(0.2 * h),
            rows.len(),
            rows.join("\n")
        )
    }

    /// One joint of a test figure: name, parent index (parents come first), OFFSET and an
    /// optional End Site offset.
    type Spec = (&'static str, Option<usize>, [f64; 3], Option<[f64; 3]>);

    /// BVH text for a figure: the root has 6 channels, every other joint 3, all
    /// `Zrotation Xrotation Yrotation`; `rows` are the frame values.
    fn figure(joints: &[Spec], rows: &[Vec<f64>]) -> String {
        fn write(joints: &[Spec], j: usize, depth: usize, out: &mut String) {
            let tab = "\t".repeat(depth);
            let (name, parent, o, end) = joints[j];
            let kind = if parent.is_none() { "ROOT" } else { "JOINT" };
            let channels = if parent.is_none() {
                "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
            } else {
                "3 Zrotation Xrotation Yrotation"
            };
            out.push_str(&format!(
                "{tab}{kind} {name}\n{tab}{{\n{tab}\tOFFSET {} {} {}\n{tab}\tCHANNELS {channels}\n",
                o[0], o[1], o[2]
            ));
            if let Some(e) = end {
                out.push_str(&format!(
                    "{tab}\tEnd Site\n{tab}\t{{\n{tab}\t\tOFFSET {} {} {}\n{tab}\t}}\n",
                    e[0], e[1], e[2]
                ));
            }
            for c in (0..joints.len()).filter(|&c| joints[c].1 == Some(j)) {
                write(joints, c, depth + 1, out);
            }
            out.push_str(&format!("{tab}}}\n"));
        }
        let mut text = String::from("HIERARCHY\n");
        write(joints, 0, 0, &mut text);
        text.push_str(&format!(
            "MOTION\nFrames: {}\nFrame Time: 0.0333333\n",
            rows.len()
        ));
        for r in rows {
            assert_eq!(r.len(), 3 + 3 * joints.len(), "row length");
            let v: Vec<String> = r.iter().map(|x| x.to_string()).collect();
            text.push_str(&v.join(" "));
            text.push('\n');
        }
        text
    }

    /// Y-up design coordinates (x lateral, y up, z forward) unchanged.
    fn yup(v: [f64; 3]) -> [f64; 3] {
        v
    }

    /// Y-up design coordinates written as a Z-up file: (x, y, z) → (x, −z, y).
    fn zup(v: [f64; 3]) -> [f64; 3] {
        [v[0], -v[2], v[1]]
    }

    /// A standing figure `h` tall: pelvis root, two legs down (0.1·h to each side) and a spine
    /// up; its rest height is 0.9·h.
    fn legs_and_spine(h: f64, axes: fn([f64; 3]) -> [f64; 3]) -> Vec<Spec> {
        vec![
            ("Hips", None, [0.0; 3], None),
            (
                "LeftLeg",
                Some(0),
                axes([0.1 * h, -0.25 * h, 0.0]),
                Some(axes([0.0, -0.25 * h, 0.0])),
            ),
            (
                "RightLeg",
                Some(0),
                axes([-0.1 * h, -0.25 * h, 0.0]),
                Some(axes([0.0, -0.25 * h, 0.0])),
            ),
            (
                "Spine",
                Some(0),
                axes([0.0, 0.2 * h, 0.0]),
                Some(axes([0.0, 0.2 * h, 0.0])),
            ),
        ]
    }

    /// A Y-up quadruped in metres whose root is at the tail end of a 1.2 m long body (as in the
    /// Khronos fox), facing +Z, with four 0.5 m legs and a raised head.
    fn quadruped() -> Vec<Spec> {
        vec![
            ("Tail", None, [0.0; 3], None),
            ("HindLeft", Some(0), [0.1, 0.0, 0.1], Some([0.0, -0.5, 0.0])),
            (
                "HindRight",
                Some(0),
                [-0.1, 0.0, 0.1],
                Some([0.0, -0.5, 0.0]),
            ),
            ("Spine", Some(0), [0.0, 0.0, 0.5], None),
            ("Neck", Some(3), [0.0, 0.0, 0.5], Some([0.0, 0.1, 0.2])),
            (
                "FrontLeft",
                Some(4),
                [0.1, 0.0, 0.0],
                Some([0.0, -0.5, 0.0]),
            ),
            (
                "FrontRight",
                Some(4),
                [-0.1, 0.0, 0.0],
                Some([0.0, -0.5, 0.0]),
            ),
        ]
    }

    /// `n` frames of a figure with `joints` joints: root at `pos` (drifting along x), root
    /// rotation `root_rot` (Z, X, Y degrees), every other joint alternating by ±`swing.1` degrees
    /// on its rotation channel `swing.0` (0 = Z, 1 = X, 2 = Y).
    fn rows_for(
        joints: usize,
        n: usize,
        pos: [f64; 3],
        root_rot: [f64; 3],
        swing: (usize, f64),
    ) -> Vec<Vec<f64>> {
        (0..n)
            .map(|f| {
                let mut r = vec![pos[0] + 0.01 * f as f64, pos[1], pos[2]];
                r.extend(root_rot);
                for j in 1..joints {
                    let mut rot = [0.0; 3];
                    rot[swing.0] = if (j + f) % 2 == 0 { swing.1 } else { -swing.1 };
                    r.extend(rot);
                }
                r
            })
            .collect()
    }

    fn fk_err(a: &[Vec<DVec3>], b: &[Vec<DVec3>]) -> f64 {
        a.iter()
            .zip(b)
            .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (*p - *q).length()))
            .fold(0.0, f64::max)
    }

    #[test]
    fn up_axis_matrices_map_up_to_y() {
        for ax in UpAxis::ALL {
            let a = ax.to_y_up();
            assert!((a * ax.direction()).abs_diff_eq(DVec3::Y, 1e-15), "{ax:?}");
            assert_eq!(UpAxis::parse(ax.name()), Some(ax));
        }
        // Z-up: (x, y, z) → (x, z, −y).
        let p = UpAxis::Z.to_y_up() * DVec3::new(1.0, 2.0, 3.0);
        assert!(p.abs_diff_eq(DVec3::new(1.0, 3.0, -2.0), 1e-15));
    }

    #[test]
    fn z_up_file_in_centimetres_becomes_y_up_metres_and_back() {
        let rows = [
            vec![
                10., 20., 95., 3., -4., 5., 10., 20., 30., 8., -9., 10., -5., 15., 25.,
            ],
            vec![
                12., 21., 96., 3.5, -4.5, 5.5, 15., 25., 35., 7., -8., 9., -6., 16., 26.,
            ],
        ];
        let m = parse(&figure(&legs_and_spine(170.0, zup), &rows));
        let (clip, conv, warnings) = to_clip(&m, &ConvertOptions::default()).unwrap();
        println!("{conv:?} {warnings:?}");
        assert_eq!(conv.up_axis, UpAxis::Z);
        assert!(conv.up_axis_detected);
        assert_eq!(conv.unit_scale, 0.01);
        assert!(!conv.unit_scale_assumed);
        assert!((conv.height_file_units - 153.0).abs() < 1e-9);
        assert!(
            clip.skeleton
                .joint(1)
                .offset
                .abs_diff_eq(DVec3::new(0.17, -0.425, 0.0), 1e-12)
        );
        // FK in the working form is A·p·u of FK in the file form.
        let file = to_clip(&m, &ConvertOptions::file_units()).unwrap().0;
        let want: Vec<Vec<DVec3>> = world_positions(&file)
            .iter()
            .map(|f| {
                f.iter()
                    .map(|p| DVec3::new(p.x, p.z, -p.y) * 0.01)
                    .collect()
            })
            .collect();
        assert!(fk_err(&world_positions(&clip), &want) < 1e-12);
        // The root height is the file's z in metres.
        assert!((clip.poses[0].translations[0].y - 0.95).abs() < 1e-12);
        // And back: the same channel values.
        let back = to_motion(&clip, &m, &conv).unwrap();
        let err = back
            .frames
            .values()
            .iter()
            .zip(m.frames.values())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "{err}");
    }

    #[test]
    fn quadruped_with_root_at_the_tail_is_y_up_in_metres() {
        let joints = quadruped();
        let m = parse(&figure(
            &joints,
            &rows_for(joints.len(), 10, [0.0, 0.5, 0.0], [0.0; 3], (0, 5.0)),
        ));
        let (clip, conv, w) = to_clip(&m, &ConvertOptions::default()).unwrap();
        println!("{conv:?} {w:?}");
        // The §5.3 root cue alone points along the body: the root is 1.2 m behind the head but
        // only 0.5 m above the feet.
        let (d, _) = detect_up_axis(&m.skeleton, &clip.poses);
        let tree = BoneTree::new(&m.skeleton);
        let rest =
            axis_evidence(&tree, &[pose_points(&m.skeleton, &rest_pose(&m.skeleton))]).unwrap();
        let k_neg_z = UpAxis::ALL.iter().position(|&a| a == UpAxis::NegZ).unwrap();
        assert!((rest.root_height[k_neg_z] - 1.0).abs() < 1e-12);
        assert!((rest.root_height[Y_INDEX] - 0.5 / 1.2).abs() < 1e-12);
        // But the four feet share the floor (contact 1 at the bottom, 0 at the head), the ends
        // of the body are single tips, and the flanks mirror each other.
        assert!((rest.contact_asymmetry(Y_INDEX) - 1.0).abs() < 1e-12);
        assert!(rest.contact_asymmetry(k_neg_z).abs() < 1e-12);
        let k_x = UpAxis::ALL.iter().position(|&a| a == UpAxis::X).unwrap();
        assert!(
            (rest.contact[k_x] - 1.0).abs() < 1e-12 && rest.contact_asymmetry(k_x).abs() < 1e-12
        );
        assert_eq!(d.axis, UpAxis::Y);
        assert_eq!(conv.up_axis, UpAxis::Y);
        assert_eq!(conv.up_axis_margin, Some(1.0));
        assert!(w.iter().all(|w| !w.message.contains("up axis")), "{w:?}");
        // Metres: the rest height (0.6 m) gives u = 1.
        assert!((conv.height_file_units - 0.6).abs() < 1e-12);
        assert_eq!((conv.unit_scale, conv.unit_scale_assumed), (1.0, false));
        // An explicit axis wins over detection and is recorded as given.
        let opts = ConvertOptions {
            up_axis: Some(UpAxis::NegZ),
            ..ConvertOptions::default()
        };
        let (_, conv, _) = to_clip(&m, &opts).unwrap();
        assert_eq!(
            (conv.up_axis, conv.up_axis_detected, conv.up_axis_margin),
            (UpAxis::NegZ, false, None)
        );
    }

    #[test]
    fn limbless_chain_lying_flat_keeps_y_and_metres() {
        // A snake: head root, a 4.5 m chain along +Z at floor level winding sideways (about Y),
        // no limbs. The root is at one end (root cue: −Z); no axis shows grounded contact, so
        // the prior decides. Flat along up, its length gives the units: metres.
        let mut joints: Vec<Spec> = vec![("Head", None, [0.0; 3], None)];
        let names = ["S1", "S2", "S3", "S4", "S5", "S6", "S7", "S8"];
        for (k, name) in names.iter().enumerate() {
            let end = (k + 1 == names.len()).then_some([0.0, 0.0, 0.5]);
            joints.push((name, Some(k), [0.0, 0.0, 0.5], end));
        }
        let m = parse(&figure(
            &joints,
            &rows_for(joints.len(), 6, [0.0, 0.05, 0.0], [0.0; 3], (2, 8.0)),
        ));
        let (clip, conv, w) = to_clip(&m, &ConvertOptions::default()).unwrap();
        println!("{conv:?} {w:?}");
        let lateral = world_positions(&clip)[0]
            .iter()
            .map(|p| p.x.abs())
            .fold(0.0, f64::max);
        assert!(lateral > 0.1, "the chain should wind sideways: {lateral}");
        assert_eq!(conv.up_axis, UpAxis::Y);
        assert!(conv.up_axis_margin.unwrap() >= 0.99);
        assert!(w.iter().all(|w| !w.message.contains("up axis")), "{w:?}");
        assert!((conv.height_file_units - 4.5).abs() < 1e-12);
        assert_eq!((conv.unit_scale, conv.unit_scale_assumed), (1.0, false));
        assert!(w.iter().any(|w| w.message.contains("largest rest extent")));
    }

    #[test]
    fn z_up_figure_is_detected_and_y_up_figure_is_kept() {
        for (axes, want) in [
            (yup as fn([f64; 3]) -> [f64; 3], UpAxis::Y),
            (zup, UpAxis::Z),
        ] {
            let joints = legs_and_spine(1.7, axes);
            let pos = axes([0.0, 0.85, 0.0]);
            let m = parse(&figure(
                &joints,
                &rows_for(joints.len(), 8, pos, [0.0; 3], (0, 10.0)),
            ));
            let (_, conv, w) = to_clip(&m, &ConvertOptions::default()).unwrap();
            println!("{conv:?} {w:?}");
            assert_eq!(conv.up_axis, want);
            assert!(conv.up_axis_margin.unwrap() > 0.5);
            assert_eq!((conv.unit_scale, conv.unit_scale_assumed), (1.0, false));
        }
    }

    #[test]
    fn frames_that_lay_a_y_up_rest_pose_along_z_keep_y_with_a_warning() {
        // pybvh/bvh_test3.bvh: the rest pose stands along +Y, a root rotation of 90° about X
        // stands every frame along +Z. The rest pose must agree for another axis to win.
        let joints = legs_and_spine(1.7, yup);
        let m = parse(&figure(
            &joints,
            &rows_for(
                joints.len(),
                8,
                [0.0, 0.0, 0.85],
                [0.0, 90.0, 0.0],
                (0, 10.0),
            ),
        ));
        let (_, conv, w) = to_clip(&m, &ConvertOptions::default()).unwrap();
        println!("{conv:?} {w:?}");
        assert_eq!(conv.up_axis, UpAxis::Y);
        assert!(conv.up_axis_margin.unwrap() > 0.9);
        assert!(
            w.iter()
                .any(|w| w.message.contains("the frames alone suggest z")),
            "{w:?}"
        );
        // The same frames over a Z-up rest pose are Z-up, without that warning.
        let joints = legs_and_spine(1.7, zup);
        let m = parse(&figure(
            &joints,
            &rows_for(joints.len(), 8, [0.0, 0.0, 0.85], [0.0; 3], (0, 10.0)),
        ));
        let (_, conv, w) = to_clip(&m, &ConvertOptions::default()).unwrap();
        assert_eq!(conv.up_axis, UpAxis::Z);
        assert!(w.iter().all(|w| !w.message.contains("up axis")), "{w:?}");
    }

    /// Evidence with the given root heights and contact per axis (UpAxis::ALL order).
    fn evidence(root: [f64; 6], contact: [f64; 6]) -> AxisEvidence {
        AxisEvidence {
            root_height: root,
            contact,
            size: 1.0,
        }
    }

    #[test]
    fn decision_thresholds_and_margins() {
        // ALL = [Y, Z, X, −Y, −Z, −X]. Both Y and Z grounded (asymmetry 1).
        let contact = [1.0, 1.0, 0.3, 0.0, 0.0, 0.3];
        // Z's root 1.25× higher than Y's: Z wins by (1.25 − 1.2)/1.25 = 4%.
        let v = evidence([0.4, 0.5, 0.2, 0.3, 0.3, 0.2], contact);
        let d = decide_up_axis(&[v], &v);
        assert_eq!(d.axis, UpAxis::Z);
        assert!((d.margin - 0.04).abs() < 1e-12, "{}", d.margin);
        assert!((d.scores[1].1 - 1.25).abs() < 1e-12);
        // 1.15×: not enough to overturn +Y; margin (1.2 − 1.15)/1.2.
        let v = evidence([0.4, 0.46, 0.2, 0.3, 0.3, 0.2], contact);
        let d = decide_up_axis(&[v], &v);
        assert_eq!(d.axis, UpAxis::Y);
        assert!((d.margin - 0.05 / 1.2).abs() < 1e-12, "{}", d.margin);
        // A second view that does not support Z vetoes it (the smallest ratio counts).
        let a = evidence([0.4, 0.8, 0.2, 0.3, 0.3, 0.2], contact);
        let b = evidence([0.4, 0.3, 0.2, 0.3, 0.3, 0.2], contact);
        assert_eq!(decide_up_axis(&[a, b], &a).axis, UpAxis::Y);
        assert_eq!(decide_up_axis(&[a], &a).axis, UpAxis::Z);
        // Without grounded contact along Z (asymmetry 0.2 or less) even a far higher root loses.
        let flat = [1.0, 0.4, 0.3, 0.0, 0.2, 0.3];
        let v = evidence([0.1, 0.9, 0.2, 0.3, 0.1, 0.2], flat);
        let d = decide_up_axis(&[v], &v);
        assert_eq!((d.axis, d.margin), (UpAxis::Y, 1.0));
        // +Y without contact of its own keeps half its credit: Z at 0.5 vs Y at 0.4·0.5.
        let no_y = [0.5, 1.0, 0.3, 0.5, 0.0, 0.3];
        let v = evidence([0.4, 0.5, 0.2, 0.3, 0.3, 0.2], no_y);
        let d = decide_up_axis(&[v], &v);
        assert_eq!(d.axis, UpAxis::Z);
        assert!((d.scores[1].1 - 2.5).abs() < 1e-12);
    }

    #[test]
    fn y_up_biped_is_detected_as_y_and_units_follow_height() {
        let rows = [
            "0 0.9 0 0 0 0 10 0 0 -10 0 0",
            "0.1 0.9 0 0 0 0 -10 0 0 10 0 0",
        ];
        let (_, conv, _) =
            to_clip(&parse(&biped('y', 1.7, &rows)), &ConvertOptions::default()).unwrap();
        assert_eq!(conv.up_axis, UpAxis::Y);
        assert_eq!(conv.unit_scale, 1.0);
        // 25 units tall (CMU-like): u = 1.7/H, flagged as assumed, with a warning.
        let (_, conv, w) = to_clip(
            &parse(&biped('y', 25.0 / 0.9, &rows)),
            &ConvertOptions::default(),
        )
        .unwrap();
        assert!(conv.unit_scale_assumed);
        assert!(
            (conv.unit_scale - 1.7 / 25.0).abs() < 1e-12,
            "{}",
            conv.unit_scale
        );
        assert!(
            w.iter().any(|w| w.message.contains("units unknown")),
            "{w:?}"
        );
        // An explicit scale wins and is not assumed; a bad one is an error.
        let opts = ConvertOptions {
            unit_scale: Some(0.0564),
            ..ConvertOptions::default()
        };
        let (_, conv, _) = to_clip(&parse(&biped('y', 25.0, &rows)), &opts).unwrap();
        assert_eq!((conv.unit_scale, conv.unit_scale_assumed), (0.0564, false));
        let opts = ConvertOptions {
            unit_scale: Some(-1.0),
            ..ConvertOptions::default()
        };
        assert!(matches!(
            to_clip(&parse(&biped('y', 25.0, &rows)), &opts),
            Err(Error::Invalid { .. })
        ));
    }

    #[test]
    fn continuity_keeps_unwrapped_and_flipped_angles() {
        // Root Y turns past 360° (436°); Leg holds a β beyond ±90° (the alternative branch).
        let rows: Vec<String> = (0..=8)
            .map(|k| {
                let yaw = 54.5 * k as f64;
                format!("0 0.9 0 0 0 {yaw} 170 120 -160 0 0 0")
            })
            .collect();
        let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
        let m = parse(&biped('y', 1.7, &rows));
        assert_eq!(m.frames.row(8)[5], 436.0);
        let (clip, conv, _) = to_clip(
            &m,
            &ConvertOptions {
                trim_start: TrimStart::None,
                ..ConvertOptions::default()
            },
        )
        .unwrap();
        let back = to_motion(&clip, &m, &conv).unwrap();
        let err = back
            .frames
            .values()
            .iter()
            .zip(m.frames.values())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "max channel difference {err}");
    }

    #[test]
    fn rotation_subsets_write_back() {
        let text = "HIERARCHY\nROOT r\n{\n\tOFFSET 0 0 0\n\tCHANNELS 4 Yposition Zrotation Xrotation Yposition\n}\nMOTION\nFrames: 0\nFrame Time: 0.1\n"
            .replace("Zrotation Xrotation Yposition", "Zrotation Xrotation");
        let text = text.replace("CHANNELS 4", "CHANNELS 3") + "";
        let mut text = text.replace(
            "}\nMOTION",
            "\tJOINT a\n\t{\n\t\tOFFSET 0 1 0\n\t\tCHANNELS 1 Yrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 1 0\n\t\t}\n\t}\n}\nMOTION",
        );
        text = text.replace("Frames: 0", "Frames: 4");
        for row in [
            "1 30 100 400",
            "1 60 130 380",
            "1 100 170 350",
            "1 150 200 300",
        ] {
            text.push_str(row);
            text.push('\n');
        }
        let m = parse(&text);
        assert_eq!(m.skeleton.channel_count(), 4);
        let (clip, conv, _) = to_clip(
            &m,
            &ConvertOptions {
                trim_start: TrimStart::None,
                ..ConvertOptions::file_units()
            },
        )
        .unwrap();
        let back = to_motion(&clip, &m, &conv).unwrap();
        let err = back
            .frames
            .values()
            .iter()
            .zip(m.frames.values())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            err < 1e-9,
            "{:?} vs {:?}",
            back.frames.values(),
            m.frames.values()
        );
        // The two-axis decomposition alone: R = Rz(a)·Rx(b) with |b| > 90°.
        let q = euler_to_quat(&[Axis::Z, Axis::X], &[0.4, 2.5]);
        let e = euler_near(q, &[Axis::Z, Axis::X], &[0.0, 0.0]);
        assert!(
            (e[0] - 0.4).abs() < 1e-12 && (e[1] - 2.5).abs() < 1e-12,
            "{e:?}"
        );
    }

    #[test]
    fn translation_modes_delta_and_absolute() {
        let base = "HIERARCHY\nROOT r\n{\n\tOFFSET 5 5 5\n\tCHANNELS 3 Xposition Yposition Zposition\n\tJOINT a\n\t{\n\t\tOFFSET 0 2 0\n\t\tCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\n\t}\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n";
        let delta = parse(&format!(
            "{base}1 2 3 0 0.001 0 0 0 0\n1 2 3 0.1 0.2 0.3 0 0 0\n"
        ));
        let absolute = parse(&format!(
            "{base}1 2 3 0 2.001 0 0 0 0\n1 2 3 0.1 2.2 0.3 0 0 0\n"
        ));
        assert_eq!(detect_translation_mode(&delta).0, TranslationMode::Delta);
        assert_eq!(
            detect_translation_mode(&absolute).0,
            TranslationMode::Absolute
        );
        for m in [&delta, &absolute] {
            let (clip, conv, _) = to_clip(m, &ConvertOptions::file_units()).unwrap();
            // Root OFFSET (5, 5, 5) is ignored: the channels are the root position.
            assert_eq!(clip.poses[0].translations[0], DVec3::new(1.0, 2.0, 3.0));
            // Frame 1: both read as (0.1, 2.2, 0.3) relative to the root.
            assert!(clip.poses[1].translations[1].abs_diff_eq(DVec3::new(0.1, 2.2, 0.3), 1e-12));
            let back = to_motion(&clip, m, &conv).unwrap();
            let err = back
                .frames
                .values()
                .iter()
                .zip(m.frames.values())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-12, "{err}");
        }
    }

    #[test]
    fn trim_rules() {
        let smooth: Vec<String> = (0..20)
            .map(|k| format!("0 0.9 0 {} 3 3 3 3 3 3 3 3", k as f64))
            .collect();
        let smooth_refs: Vec<&str> = smooth.iter().map(String::as_str).collect();
        let m = parse(&biped('y', 1.7, &smooth_refs));
        let (_, conv, _) = to_clip(&m, &ConvertOptions::default()).unwrap();
        assert_eq!(conv.trimmed_frames, 0, "{}", conv.trim_reason);
        // Rule 1: a 60° jump then smooth motion.
        let mut jump = smooth.clone();
        jump[0] = "0 0.9 0 -59 3 3 3 3 3 3 3 3".into();
        let refs: Vec<&str> = jump.iter().map(String::as_str).collect();
        let (clip, conv, w) =
            to_clip(&parse(&biped('y', 1.7, &refs)), &ConvertOptions::default()).unwrap();
        assert_eq!(conv.trimmed_frames, 1, "{}", conv.trim_reason);
        assert_eq!(clip.frame_count(), 19);
        assert!(w.iter().any(|w| w.message.contains("dropped frame 0")));
        // Rule 2: frame 0 all zero rotations, frame 1 not.
        let mut zero: Vec<String> = (0..20)
            .map(|k| format!("0 0.9 0 {} 5 5 5 5 5 5 5 5", 10.0 + k as f64))
            .collect();
        zero[0] = "0 0.9 0 0 0 0 0 0 0 0 0 0".into();
        let refs: Vec<&str> = zero.iter().map(String::as_str).collect();
        let (_, conv, _) =
            to_clip(&parse(&biped('y', 1.7, &refs)), &ConvertOptions::default()).unwrap();
        assert_eq!(conv.trimmed_frames, 1, "{}", conv.trim_reason);
        // Explicit counts.
        let opts = ConvertOptions {
            trim_start: TrimStart::Frames(3),
            ..ConvertOptions::default()
        };
        let (clip, conv, _) = to_clip(&m, &opts).unwrap();
        assert_eq!((conv.trimmed_frames, clip.frame_count()), (3, 17));
        let back = to_motion(&clip, &m, &conv).unwrap();
        let err = back
            .frames
            .row(0)
            .iter()
            .zip(m.frames.row(3))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "{err}");
        let opts = ConvertOptions {
            trim_start: TrimStart::Frames(20),
            ..ConvertOptions::default()
        };
        assert!(matches!(to_clip(&m, &opts), Err(Error::Invalid { .. })));
    }

    #[test]
    fn skeleton_height_and_mismatched_template() {
        let m = parse(&biped('y', 2.0, &["0 1 0 0 0 0 0 0 0 0 0 0"]));
        let (clip, conv, _) = to_clip(&m, &ConvertOptions::file_units()).unwrap();
        assert!((skeleton_height(&clip.skeleton) - 1.8).abs() < 1e-12);
        let other = parse(
            "HIERARCHY\nROOT r\n{\n\tOFFSET 0 0 0\n\tCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0\n",
        );
        assert!(matches!(
            to_motion(&clip, &other, &conv),
            Err(Error::Invalid { .. })
        ));
    }
}
