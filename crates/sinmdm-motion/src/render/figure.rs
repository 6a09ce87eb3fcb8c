//! What the renderer draws of one clip, computed once: world positions of every joint and End
//! Site on every frame, the bones between them, which side of the body each bone is on, the
//! head, the contact joints and their per-frame labels, the floor height and the body height.
//!
//! Conventions: metres, Y-up (a [`Clip`]); point indices are joints in skeleton order followed
//! by End Sites in joint order (as [`fk::end_site_positions`] lists them).

use super::camera::{Bounds2, Camera, View};
use crate::contacts;
use crate::fk;
use crate::motion::Clip;
use glam::{DVec2, DVec3};

/// Which side of the body a joint is on, from its name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// Spine, head, root, tails.
    Center,
    /// Names with "left", `L…` prefixes, `.L`/`_l` suffixes.
    Left,
    /// Names with "right", `R…` prefixes, `.R`/`_r` suffixes.
    Right,
}

impl Side {
    /// The side a joint name denotes (`LeftArm`, `LHipJoint`, `upper_arm.L`, `l_hand`, …).
    pub fn of_name(name: &str) -> Side {
        // Namespaces (`mixamorig:`) and rig prefixes (`DEF-`) say nothing about the side.
        let base = name.rsplit([':', '|']).next().unwrap_or(name);
        let lower = base.to_ascii_lowercase();
        if lower.contains("left") {
            return Side::Left;
        }
        if lower.contains("right") {
            return Side::Right;
        }
        for (side, c) in [(Side::Left, 'l'), (Side::Right, 'r')] {
            let suffixed = [".", "_", "-", " "].iter().any(|sep| {
                lower.ends_with(&format!("{sep}{c}")) || lower.contains(&format!("{sep}{c}."))
            });
            let prefixed = [".", "_", "-", " "]
                .iter()
                .any(|sep| lower.starts_with(&format!("{c}{sep}")));
            // CMU style: an upper-case L or R followed by another capital (`LHipJoint`).
            let mut chars = base.chars();
            let camel = chars.next() == Some(c.to_ascii_uppercase())
                && chars.next().is_some_and(|n| n.is_ascii_uppercase());
            if suffixed || prefixed || camel {
                return side;
            }
        }
        Side::Center
    }
}

/// A line between two points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bone {
    /// Parent point.
    pub from: usize,
    /// Child point (joint or End Site).
    pub to: usize,
    /// Side of the child.
    pub side: Side,
}

/// The head: a joint and, where known, the point at its top.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Head {
    /// The head joint's point.
    pub joint: usize,
    /// Its End Site or first child, when there is one.
    pub tip: Option<usize>,
}

/// Everything drawn of one clip.
#[derive(Clone, Debug)]
pub struct Figure {
    /// `[frame][point]`, metres, Y-up.
    pub points: Vec<Vec<DVec3>>,
    /// Number of joints (points `0..joints`; End Sites follow).
    pub joints: usize,
    /// Side of each point.
    pub sides: Vec<Side>,
    /// The lines to draw.
    pub bones: Vec<Bone>,
    /// The head, if a joint is named like one.
    pub head: Option<Head>,
    /// Contact joints (points).
    pub contacts: Vec<usize>,
    /// `[frame][k]`: whether contact joint k is in contact.
    pub in_contact: Vec<Vec<bool>>,
    /// Lowest height reached by any point on any frame (the ground), metres.
    pub floor: f64,
    /// Typical body height above the floor, metres (for line widths and grid spacing).
    pub height: f64,
    /// Seconds per frame.
    pub frame_time: f64,
}

impl Figure {
    /// The figure of a clip; `contact_joints` `None` detects them
    /// ([`contacts::default_contact_joints`]), `contact_speed_mps` sets the contact threshold.
    pub fn new(clip: &Clip, contact_joints: Option<&[usize]>, contact_speed_mps: f64) -> Figure {
        let skeleton = &clip.skeleton;
        let n = skeleton.len();
        let mut points = Vec::with_capacity(clip.frame_count());
        for pose in &clip.poses {
            let world = fk::world_pose(skeleton, pose);
            let mut p = world.positions.clone();
            p.extend(fk::end_site_positions(skeleton, &world));
            points.push(p);
        }
        let mut sides: Vec<Side> = skeleton
            .joints()
            .iter()
            .map(|j| Side::of_name(&j.name))
            .collect();
        let mut bones = Vec::new();
        let mut first_end = vec![None; n];
        let mut next = n;
        for (j, joint) in skeleton.joints().iter().enumerate() {
            if let Some(p) = joint.parent {
                bones.push(Bone {
                    from: p,
                    to: j,
                    side: sides[j],
                });
            }
            for _ in &joint.end_sites {
                first_end[j].get_or_insert(next);
                sides.push(sides[j]);
                bones.push(Bone {
                    from: j,
                    to: next,
                    side: sides[j],
                });
                next += 1;
            }
        }
        let head = skeleton
            .joints()
            .iter()
            .position(|j| {
                let l = j.name.to_ascii_lowercase();
                l.contains("head") && !l.contains("end") && !l.contains("top")
            })
            .map(|j| Head {
                joint: j,
                tip: first_end[j].or_else(|| skeleton.children(j).next()),
            });
        let contacts = match contact_joints {
            Some(c) => c.iter().copied().filter(|&j| j < n).collect(),
            None => contacts::default_contact_joints(clip),
        };
        let joint_positions: Vec<Vec<DVec3>> = points.iter().map(|p| p[..n].to_vec()).collect();
        let labels = contacts::labels(
            &joint_positions,
            &contacts,
            contact_speed_mps * clip.frame_time,
        );
        let in_contact = labels
            .iter()
            .map(|row| row.iter().map(|&v| v > 0.5).collect())
            .collect();
        let floor = points
            .iter()
            .flatten()
            .map(|p| p.y)
            .fold(f64::INFINITY, f64::min);
        let floor = if floor.is_finite() { floor } else { 0.0 };
        let mean_top = if points.is_empty() {
            0.0
        } else {
            points
                .iter()
                .map(|f| f.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max))
                .sum::<f64>()
                / points.len() as f64
        };
        let rest = crate::units::skeleton_height(skeleton);
        let height = if mean_top - floor > 1e-6 {
            mean_top - floor
        } else {
            rest.max(1e-3)
        };
        Figure {
            points,
            joints: n,
            sides,
            bones,
            head,
            contacts,
            in_contact,
            floor,
            height,
            frame_time: clip.frame_time,
        }
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.points.len()
    }

    /// Duration in seconds (`frames · frame_time`).
    pub fn duration(&self) -> f64 {
        self.frames() as f64 * self.frame_time
    }

    /// The frame shown at time `t` seconds: the nearest, held at the ends.
    pub fn frame_at(&self, t: f64) -> usize {
        let f = (t / self.frame_time).round();
        (f.max(0.0) as usize).min(self.frames().saturating_sub(1))
    }

    /// The root's ground position (x, 0, z) on frame `f`.
    pub fn ground_root(&self, f: usize) -> DVec3 {
        let r = self.points[f][0];
        DVec3::new(r.x, 0.0, r.z)
    }

    /// View bounds of every point on every frame; with `follow`, of every point relative to
    /// that frame's [`Figure::ground_root`] (a camera that tracks the root).
    pub fn bounds(&self, camera: &Camera, follow: bool) -> Bounds2 {
        let mut b = Bounds2::empty();
        for (f, frame) in self.points.iter().enumerate() {
            let shift = if follow {
                self.ground_root(f)
            } else {
                DVec3::ZERO
            };
            for &p in frame {
                b.add(camera.to_view(p - shift));
            }
        }
        b
    }

    /// The default view: side-on to the direction of travel when the root travels more than
    /// half the body height, else a three-quarter front view of the way the body faces (from
    /// its left and right joints), else azimuth 30°.
    pub fn auto_view(&self) -> View {
        const ELEVATION: f64 = 12.0;
        let roots: Vec<DVec2> = self
            .points
            .iter()
            .map(|f| DVec2::new(f[0].x, f[0].z))
            .collect();
        if roots.len() >= 2 {
            let mean = roots.iter().copied().sum::<DVec2>() / roots.len() as f64;
            let (mut sxx, mut sxz, mut szz) = (0.0, 0.0, 0.0);
            for r in &roots {
                let d = *r - mean;
                sxx += d.x * d.x;
                sxz += d.x * d.y;
                szz += d.y * d.y;
            }
            // Principal axis of the root path (2×2 symmetric eigenvector).
            let angle = 0.5 * (2.0 * sxz).atan2(sxx - szz);
            let mut axis = DVec2::new(angle.cos(), angle.sin());
            let along: Vec<f64> = roots.iter().map(|r| r.dot(axis)).collect();
            let extent = along.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - along.iter().copied().fold(f64::INFINITY, f64::min);
            if extent > 0.5 * self.height {
                if (roots[roots.len() - 1] - roots[0]).dot(axis) < 0.0 {
                    axis = -axis;
                }
                // Camera right = travel direction: right = (cos az, 0, −sin az).
                return View {
                    azimuth_deg: (-axis.y).atan2(axis.x).to_degrees(),
                    elevation_deg: ELEVATION,
                };
            }
        }
        let mut lateral = DVec3::ZERO;
        for frame in &self.points {
            let mean_of = |side: Side| {
                let pts: Vec<DVec3> = frame
                    .iter()
                    .zip(&self.sides)
                    .filter(|(_, s)| **s == side)
                    .map(|(p, _)| *p)
                    .collect();
                (!pts.is_empty()).then(|| pts.iter().copied().sum::<DVec3>() / pts.len() as f64)
            };
            if let (Some(l), Some(r)) = (mean_of(Side::Left), mean_of(Side::Right)) {
                lateral += l - r;
            }
        }
        let lateral = DVec3::new(lateral.x, 0.0, lateral.z);
        if lateral.length() > 1e-9 {
            // Facing direction = left × up (a body facing +Z has its left on +X).
            let facing = lateral.cross(DVec3::Y);
            return View {
                azimuth_deg: facing.x.atan2(facing.z).to_degrees() + 30.0,
                elevation_deg: ELEVATION,
            };
        }
        View {
            azimuth_deg: 30.0,
            elevation_deg: ELEVATION,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sides_from_common_naming_schemes() {
        for l in [
            "LeftUpLeg",
            "mixamorig:LeftHand",
            "LHipJoint",
            "DEF-upper_arm.L",
            "l_hand",
            "thigh_l",
            "toe1-1.L",
        ] {
            assert_eq!(Side::of_name(l), Side::Left, "{l}");
        }
        for r in ["RightArm", "RHipJoint", "DEF-toe.R", "r_foot", "hand_r"] {
            assert_eq!(Side::of_name(r), Side::Right, "{r}");
        }
        for c in [
            "Hips",
            "Spine1",
            "LowerBack",
            "Head",
            "DEF-hips",
            "Root",
            "neck",
            "Tail",
        ] {
            assert_eq!(Side::of_name(c), Side::Center, "{c}");
        }
    }
}
