//! Foot-contact labels (MOTION.md §6, paper Eq. 4): which joints are contact joints, and the 0/1
//! label per frame and contact joint.
//!
//! Conventions: positions are FK world positions in **metres, Y-up** (a [`Clip`]'s convention),
//! `[frame][joint]`. A label is `1` when the joint moved less than `ε` metres since the previous
//! frame, with `ε = speed·frame_time` (default 0.54 m/s, i.e. 0.018 m per 30-fps frame) and
//! `L[0] = 0`. Labels are `f32` because they go straight into the feature matrix.
//!
//! **Body size.** The threshold is an absolute speed, as in the reference: 0.54 m/s suits
//! human-sized bodies (H ≈ 1.7 m). It is *not* scaled with the body by default, so that a human
//! clip gets exactly the reference labels. For very small or very large creatures a caller may opt
//! in to [`body_scaled_speed`], which scales the speed linearly with the rest height
//! (`0.54·H/1.7` m/s); the reference does the same by hand (crab 0.006 m per frame).

use crate::error::{Error, Result};
use crate::fk;
use crate::motion::Clip;
use crate::skeleton::Skeleton;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// The reference contact speed, m/s (0.018 m per 30-fps frame).
pub const DEFAULT_CONTACT_SPEED_MPS: f64 = 0.54;

/// The human height (m) that [`DEFAULT_CONTACT_SPEED_MPS`] is tuned for.
pub const REFERENCE_HEIGHT_M: f64 = 1.7;

/// Which joints get contact labels, and how slow a joint must move to count as in contact.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactConfig {
    /// Contact joints (skeleton indices), in slot order.
    pub joints: Vec<usize>,
    /// Speed below which a joint is in contact, m/s.
    pub speed_mps: f64,
}

impl ContactConfig {
    /// The per-frame displacement threshold ε in metres for a clip with `frame_time` seconds per
    /// frame.
    pub fn threshold(&self, frame_time: f64) -> f64 {
        self.speed_mps * frame_time
    }

    /// Labels `[frame][contact joint]` of a clip, computed by FK.
    pub fn labels_of(&self, clip: &Clip) -> Vec<Vec<f32>> {
        labels(
            &fk::world_positions(clip),
            &self.joints,
            self.threshold(clip.frame_time),
        )
    }
}

/// A contact speed (m/s) scaled with the body's rest height `height_m`: `0.54·H/1.7`. Opt-in for
/// creatures far from human size (see the module header).
pub fn body_scaled_speed(height_m: f64) -> f64 {
    DEFAULT_CONTACT_SPEED_MPS * height_m / REFERENCE_HEIGHT_M
}

/// Extent along Y (min, max) of a set of positions.
fn extent_y(points: &[DVec3]) -> (f64, f64) {
    let lo = points.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
    (lo, hi)
}

/// The default contact joints (MOTION.md §6, generic mode): the leaf joints whose rest height is
/// within `0.1·H` of the lowest rest joint, in file order; `H` is the rest joints' extent along Y.
/// When the rest pose is flat (extent below 1e-6 m, e.g. all offsets zero) frame 0 is used
/// instead. Returns an empty list when nothing qualifies (no contact slots).
///
/// This relies on the clip being Y-up: on the shared files with the right up axis it picks the
/// feet of every human and animal (toe tips, paws, fin tips for the shark).
pub fn default_contact_joints(clip: &Clip) -> Vec<usize> {
    let skeleton = &clip.skeleton;
    let mut positions = fk::world_pose(skeleton, &fk::rest_pose(skeleton)).positions;
    let (mut lo, mut hi) = extent_y(&positions);
    if hi - lo < 1e-6 {
        if let Some(pose) = clip.poses.first() {
            positions = fk::world_pose(skeleton, pose).positions;
            (lo, hi) = extent_y(&positions);
        }
        if hi - lo < 1e-6 {
            return Vec::new();
        }
    }
    let tolerance = 0.1 * (hi - lo);
    (0..skeleton.len())
        .filter(|&j| skeleton.is_leaf(j) && positions[j].y - lo <= tolerance)
        .collect()
}

/// Resolves contact joint names (exact, verbatim) to indices, keeping the given order. An unknown
/// name is an error that lists the closest joint names.
pub fn contact_joints_by_name(skeleton: &Skeleton, names: &[String]) -> Result<Vec<usize>> {
    names
        .iter()
        .map(|name| {
            skeleton.find(name).ok_or_else(|| Error::Invalid {
                field: "contact joints".into(),
                message: format!(
                    "no joint named '{name}'{}",
                    close_matches_message(skeleton, name)
                ),
            })
        })
        .collect()
}

/// `"; close matches: a, b"` or `"; joints are: …"` for an error message.
pub(crate) fn close_matches_message(skeleton: &Skeleton, name: &str) -> String {
    let matches = close_matches(skeleton, name);
    if matches.is_empty() {
        let all: Vec<&str> = skeleton.joints().iter().map(|j| j.name.as_str()).collect();
        format!("; joints are: {}", all.join(", "))
    } else {
        format!("; close matches: {}", matches.join(", "))
    }
}

/// Joint names close to `name`: case-insensitive equality or containment either way, or an edit
/// distance of at most `max(2, len/3)`. At most 5, closest first.
fn close_matches(skeleton: &Skeleton, name: &str) -> Vec<String> {
    let wanted = name.to_lowercase();
    let limit = (wanted.chars().count() / 3).max(2);
    let mut scored: Vec<(usize, &str)> = skeleton
        .joints()
        .iter()
        .filter_map(|j| {
            let have = j.name.to_lowercase();
            let d = edit_distance(&wanted, &have);
            let contains = !wanted.is_empty() && (have.contains(&wanted) || wanted.contains(&have));
            (d <= limit || contains).then_some((d, j.name.as_str()))
        })
        .collect();
    scored.sort_by_key(|&(d, _)| d);
    scored
        .into_iter()
        .take(5)
        .map(|(_, n)| n.to_string())
        .collect()
}

/// Levenshtein distance over chars.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (k, &cb) in b.iter().enumerate() {
            let subst = prev[k] + usize::from(ca != cb);
            cur[k + 1] = subst.min(prev[k + 1] + 1).min(cur[k] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// Contact labels `[frame][k]` for the joints `joints` (indices into each frame of `positions`):
/// `L[0] = 0`, `L[n] = 1` when `‖p[n] − p[n−1]‖ < eps` (metres).
pub fn labels(positions: &[Vec<DVec3>], joints: &[usize], eps: f64) -> Vec<Vec<f32>> {
    positions
        .iter()
        .enumerate()
        .map(|(n, frame)| {
            joints
                .iter()
                .map(|&j| {
                    let still = n > 0 && (frame[j] - positions[n - 1][j]).length() < eps;
                    if still { 1.0 } else { 0.0 }
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{Channel, Joint};
    use glam::DQuat;

    fn joint(name: &str, parent: Option<usize>, offset: DVec3) -> Joint {
        Joint {
            name: name.into(),
            parent,
            offset,
            channels: vec![Channel::Xrotation, Channel::Yrotation, Channel::Zrotation],
            end_sites: vec![],
        }
    }

    /// Hips at 1 m, feet at 0.05 m, head at 1.7 m (H = 1.65 m), a hanging hand at 0.3 m.
    fn biped() -> Skeleton {
        Skeleton::new(vec![
            joint("Hips", None, DVec3::new(0.0, 1.0, 0.0)),
            joint("LeftLeg", Some(0), DVec3::new(0.1, -0.5, 0.0)),
            joint("LeftFoot", Some(1), DVec3::new(0.0, -0.45, 0.0)),
            joint("RightLeg", Some(0), DVec3::new(-0.1, -0.5, 0.0)),
            joint("RightFoot", Some(3), DVec3::new(0.0, -0.45, 0.0)),
            joint("Head", Some(0), DVec3::new(0.0, 0.7, 0.0)),
            joint("Arm", Some(0), DVec3::new(0.3, 0.3, 0.0)),
            joint("Hand", Some(6), DVec3::new(0.0, -1.0, 0.0)),
        ])
        .unwrap()
    }

    fn still_clip(skeleton: Skeleton) -> Clip {
        let pose = fk::rest_pose(&skeleton);
        Clip {
            skeleton,
            poses: vec![pose],
            frame_time: 1.0 / 30.0,
        }
    }

    #[test]
    fn default_joints_are_low_leaves() {
        // Feet at 0.05 m; the hand at 0.3 m is 0.25 m above them, outside 0.1·H = 0.165 m.
        let clip = still_clip(biped());
        assert_eq!(default_contact_joints(&clip), vec![2, 4]);
    }

    #[test]
    fn default_joints_fall_back_to_frame_zero_for_flat_rest() {
        let flat = Skeleton::new(vec![
            joint("a", None, DVec3::ZERO),
            joint("b", Some(0), DVec3::ZERO),
            joint("c", Some(0), DVec3::ZERO),
        ])
        .unwrap();
        let mut clip = still_clip(flat);
        assert!(default_contact_joints(&clip).is_empty());
        clip.poses[0].translations[2] = DVec3::new(0.0, 1.0, 0.0);
        assert_eq!(default_contact_joints(&clip), vec![1]);
    }

    #[test]
    fn names_resolve_and_unknown_names_suggest() {
        let s = biped();
        let ok = contact_joints_by_name(&s, &["RightFoot".into(), "LeftFoot".into()]).unwrap();
        assert_eq!(ok, vec![4, 2]);
        let err = contact_joints_by_name(&s, &["LeftFot".into()])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("'LeftFot'") && err.contains("close matches: LeftFoot"),
            "{err}"
        );
    }

    #[test]
    fn labels_threshold_on_displacement() {
        // One joint moving 0.01, 0.03, 0.0 m per frame; ε = 0.54/30 = 0.018 m.
        let xs = [0.0, 0.01, 0.04, 0.04];
        let positions: Vec<Vec<DVec3>> =
            xs.iter().map(|&x| vec![DVec3::new(x, 0.0, 0.0)]).collect();
        let cfg = ContactConfig {
            joints: vec![0],
            speed_mps: DEFAULT_CONTACT_SPEED_MPS,
        };
        let eps = cfg.threshold(1.0 / 30.0);
        assert!((eps - 0.018).abs() < 1e-12);
        let l = labels(&positions, &cfg.joints, eps);
        assert_eq!(l, vec![vec![0.0], vec![1.0], vec![0.0], vec![1.0]]);
    }

    #[test]
    fn labels_of_clip_uses_fk() {
        // Rotating the hips swings the feet; a still frame gives contact.
        let s = biped();
        let rest = fk::rest_pose(&s);
        let mut swung = rest.clone();
        swung.rotations[0] = DQuat::from_rotation_z(0.3);
        let clip = Clip {
            skeleton: s,
            poses: vec![rest.clone(), swung, rest.clone(), rest],
            frame_time: 1.0 / 30.0,
        };
        let cfg = ContactConfig {
            joints: vec![2, 4],
            speed_mps: DEFAULT_CONTACT_SPEED_MPS,
        };
        let l = cfg.labels_of(&clip);
        assert_eq!(l[0], vec![0.0, 0.0]);
        assert_eq!(l[1], vec![0.0, 0.0]);
        assert_eq!(l[2], vec![0.0, 0.0]);
        assert_eq!(l[3], vec![1.0, 1.0]);
    }

    #[test]
    fn body_scaling_is_linear() {
        assert!((body_scaled_speed(1.7) - 0.54).abs() < 1e-12);
        assert!((body_scaled_speed(0.17) - 0.054).abs() < 1e-12);
    }
}
