//! The joint hierarchy of a clip: names (verbatim), parents, rest offsets, End Sites and each
//! joint's BVH channel list in file order.
//!
//! Conventions: joints are stored in file order, so a parent always precedes its children and
//! joint 0 is the root. Offsets are in the units of whatever produced the skeleton (file units for
//! a parsed BVH; metres, Y-up, once [`crate::units::Conversion`] has been applied).

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// One BVH channel: a translation, rotation or scale along one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Channel {
    /// `Xposition`
    Xposition,
    /// `Yposition`
    Yposition,
    /// `Zposition`
    Zposition,
    /// `Xrotation`, degrees in files
    Xrotation,
    /// `Yrotation`, degrees in files
    Yrotation,
    /// `Zrotation`, degrees in files
    Zrotation,
    /// `Xscale` (accepted and ignored)
    Xscale,
    /// `Yscale` (accepted and ignored)
    Yscale,
    /// `Zscale` (accepted and ignored)
    Zscale,
}

/// A coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Axis {
    /// x
    X,
    /// y
    Y,
    /// z
    Z,
}

impl Axis {
    /// 0 for x, 1 for y, 2 for z.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

impl Channel {
    /// Parses a BVH channel name exactly as written (`Xposition`, `Zrotation`, ...).
    pub fn from_bvh_name(name: &str) -> Option<Channel> {
        Some(match name {
            "Xposition" => Channel::Xposition,
            "Yposition" => Channel::Yposition,
            "Zposition" => Channel::Zposition,
            "Xrotation" => Channel::Xrotation,
            "Yrotation" => Channel::Yrotation,
            "Zrotation" => Channel::Zrotation,
            "Xscale" => Channel::Xscale,
            "Yscale" => Channel::Yscale,
            "Zscale" => Channel::Zscale,
            _ => return None,
        })
    }

    /// The BVH spelling of the channel.
    pub fn bvh_name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
            Channel::Xscale => "Xscale",
            Channel::Yscale => "Yscale",
            Channel::Zscale => "Zscale",
        }
    }

    /// The axis of a position channel, if it is one.
    pub fn position_axis(self) -> Option<Axis> {
        match self {
            Channel::Xposition => Some(Axis::X),
            Channel::Yposition => Some(Axis::Y),
            Channel::Zposition => Some(Axis::Z),
            _ => None,
        }
    }

    /// The axis of a rotation channel, if it is one.
    pub fn rotation_axis(self) -> Option<Axis> {
        match self {
            Channel::Xrotation => Some(Axis::X),
            Channel::Yrotation => Some(Axis::Y),
            Channel::Zrotation => Some(Axis::Z),
            _ => None,
        }
    }
}

/// How position channels on non-root joints are read (MOTION.md §4, pitfall 13).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum TranslationMode {
    /// Channel values replace the matching OFFSET components (Blender, three.js, bvhio).
    #[default]
    Absolute,
    /// Channel values are added to the OFFSET (`makehuman/tpose.bvh`).
    Delta,
}

/// One joint of a [`Skeleton`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    /// The name exactly as in the file (`mixamorig:Hips`, `toe1-1.R`, `End`).
    pub name: String,
    /// Index of the parent joint; `None` for the root.
    pub parent: Option<usize>,
    /// The rest offset from the parent (`OFFSET`).
    pub offset: DVec3,
    /// The channels in file order.
    pub channels: Vec<Channel>,
    /// The End Site offsets of this joint, in file order (usually zero or one).
    pub end_sites: Vec<DVec3>,
}

impl Joint {
    /// Whether any rotation channel is present.
    pub fn has_rotation(&self) -> bool {
        self.channels.iter().any(|c| c.rotation_axis().is_some())
    }

    /// Whether any position channel is present.
    pub fn has_position(&self) -> bool {
        self.channels.iter().any(|c| c.position_axis().is_some())
    }

    /// The rotation axes in channel order (length 0 to 3).
    pub fn rotation_axes(&self) -> Vec<Axis> {
        self.channels
            .iter()
            .filter_map(|c| c.rotation_axis())
            .collect()
    }
}

/// A joint hierarchy in file order (parents before children, joint 0 is the root).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Skeleton {
    joints: Vec<Joint>,
    /// Start of each joint's values in a frame row.
    channel_starts: Vec<usize>,
    channel_count: usize,
}

/// Why a list of joints is not a valid [`Skeleton`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SkeletonError {
    /// No joints at all.
    #[error("the skeleton has no joints")]
    Empty,
    /// A parent index does not precede its child.
    #[error("joint {index} ('{name}') has parent {parent}, which does not precede it")]
    BadParent {
        /// joint index
        index: usize,
        /// joint name
        name: String,
        /// the bad parent index
        parent: usize,
    },
    /// A second joint without parent.
    #[error("joint {index} ('{name}') is a second root; only one ROOT is supported")]
    SecondRoot {
        /// joint index
        index: usize,
        /// joint name
        name: String,
    },
}

impl Skeleton {
    /// Builds a skeleton, checking that joint 0 is the only root and that parents precede
    /// children.
    pub fn new(joints: Vec<Joint>) -> Result<Skeleton, SkeletonError> {
        if joints.is_empty() {
            return Err(SkeletonError::Empty);
        }
        for (i, j) in joints.iter().enumerate() {
            match j.parent {
                None if i != 0 => {
                    return Err(SkeletonError::SecondRoot {
                        index: i,
                        name: j.name.clone(),
                    });
                }
                Some(p) if p >= i => {
                    return Err(SkeletonError::BadParent {
                        index: i,
                        name: j.name.clone(),
                        parent: p,
                    });
                }
                _ => {}
            }
        }
        if joints[0].parent.is_some() {
            return Err(SkeletonError::BadParent {
                index: 0,
                name: joints[0].name.clone(),
                parent: joints[0].parent.unwrap_or(0),
            });
        }
        let mut channel_starts = Vec::with_capacity(joints.len());
        let mut n = 0;
        for j in &joints {
            channel_starts.push(n);
            n += j.channels.len();
        }
        Ok(Skeleton {
            joints,
            channel_starts,
            channel_count: n,
        })
    }

    /// The joints in file order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Joint `i`.
    pub fn joint(&self, i: usize) -> &Joint {
        &self.joints[i]
    }

    /// Number of joints (End Sites not counted).
    pub fn len(&self) -> usize {
        self.joints.len()
    }

    /// Always false: a skeleton has at least one joint.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Total number of channels, i.e. values per frame row.
    pub fn channel_count(&self) -> usize {
        self.channel_count
    }

    /// Index of joint `j`'s first value in a frame row.
    pub fn channel_start(&self, j: usize) -> usize {
        self.channel_starts[j]
    }

    /// Index of the first joint whose name is exactly `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Children of joint `j`, in file order.
    pub fn children(&self, j: usize) -> impl Iterator<Item = usize> + '_ {
        self.joints
            .iter()
            .enumerate()
            .filter(move |(_, c)| c.parent == Some(j))
            .map(|(i, _)| i)
    }

    /// Whether joint `j` has no child joints (End Sites do not count).
    pub fn is_leaf(&self, j: usize) -> bool {
        self.children(j).next().is_none()
    }

    /// Mutable access for unit and axis conversion, which keep the topology.
    pub(crate) fn joints_mut(&mut self) -> &mut [Joint] {
        &mut self.joints
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joint(name: &str, parent: Option<usize>, channels: Vec<Channel>) -> Joint {
        Joint {
            name: name.into(),
            parent,
            offset: DVec3::ZERO,
            channels,
            end_sites: vec![],
        }
    }

    #[test]
    fn channel_starts_follow_file_order() {
        use Channel::*;
        let s = Skeleton::new(vec![
            joint(
                "Hips",
                None,
                vec![
                    Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation,
                ],
            ),
            joint("Spine", Some(0), vec![Zrotation, Xrotation, Yrotation]),
            joint("Aux", Some(1), vec![]),
            joint("Head", Some(1), vec![Yrotation]),
        ])
        .unwrap();
        assert_eq!(s.channel_count(), 10);
        assert_eq!(s.channel_start(3), 9);
        assert_eq!(s.children(1).collect::<Vec<_>>(), vec![2, 3]);
        assert!(s.is_leaf(3));
    }

    #[test]
    fn rejects_second_root_and_forward_parent() {
        let e = Skeleton::new(vec![joint("A", None, vec![]), joint("B", None, vec![])]);
        assert!(matches!(e, Err(SkeletonError::SecondRoot { index: 1, .. })));
        let e = Skeleton::new(vec![joint("A", None, vec![]), joint("B", Some(1), vec![])]);
        assert!(matches!(e, Err(SkeletonError::BadParent { index: 1, .. })));
    }
}
