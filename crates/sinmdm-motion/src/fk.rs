//! Forward kinematics: local joint transforms to world positions and rotations.
//!
//! `G_j = G_parent(j)·[R_j | t_j]`; the world position of joint j is the translation of `G_j`
//! (MOTION.md §4). Works in whatever units and axes the pose is in (metres, Y-up for a [`Clip`]).

use crate::motion::{Clip, Pose};
use crate::skeleton::Skeleton;
use glam::{DQuat, DVec3};

/// World rotation and position of every joint of one pose.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldPose {
    /// World rotation per joint.
    pub rotations: Vec<DQuat>,
    /// World position per joint.
    pub positions: Vec<DVec3>,
}

/// World transforms of one pose.
pub fn world_pose(skeleton: &Skeleton, pose: &Pose) -> WorldPose {
    let n = skeleton.len();
    let mut rotations = Vec::with_capacity(n);
    let mut positions = Vec::with_capacity(n);
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let (r, p) = match joint.parent {
            None => (pose.rotations[j], pose.translations[j]),
            Some(parent) => {
                let pr: DQuat = rotations[parent];
                let pp: DVec3 = positions[parent];
                (pr * pose.rotations[j], pp + pr * pose.translations[j])
            }
        };
        rotations.push(r);
        positions.push(p);
    }
    WorldPose {
        rotations,
        positions,
    }
}

/// World positions of every joint on every frame: `[frame][joint]`.
pub fn world_positions(clip: &Clip) -> Vec<Vec<DVec3>> {
    clip.poses
        .iter()
        .map(|p| world_pose(&clip.skeleton, p).positions)
        .collect()
}

/// World positions of every End Site on one pose, in joint order then End Site order.
pub fn end_site_positions(skeleton: &Skeleton, world: &WorldPose) -> Vec<DVec3> {
    let mut out = Vec::new();
    for (j, joint) in skeleton.joints().iter().enumerate() {
        for e in &joint.end_sites {
            out.push(world.positions[j] + world.rotations[j] * *e);
        }
    }
    out
}

/// The rest pose: identity rotations, translations equal to the offsets.
pub fn rest_pose(skeleton: &Skeleton) -> Pose {
    Pose {
        rotations: vec![DQuat::IDENTITY; skeleton.len()],
        translations: skeleton.joints().iter().map(|j| j.offset).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{Channel, Joint};

    #[test]
    fn chain_rotates_children() {
        let j = |name: &str, parent, offset| Joint {
            name: String::from(name),
            parent,
            offset,
            channels: vec![Channel::Zrotation],
            end_sites: vec![],
        };
        let s = Skeleton::new(vec![
            j("a", None, DVec3::ZERO),
            j("b", Some(0), DVec3::new(1.0, 0.0, 0.0)),
            j("c", Some(1), DVec3::new(1.0, 0.0, 0.0)),
        ])
        .unwrap();
        let mut pose = rest_pose(&s);
        pose.rotations[0] = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2);
        let w = world_pose(&s, &pose);
        assert!(w.positions[2].abs_diff_eq(DVec3::new(0.0, 2.0, 0.0), 1e-12));
    }
}
