//! glTF 2.0 import of one skeleton animation into a [`Clip`] (for previews and checks of our own
//! exports; MOTION.md §11 is the export side), read with the `gltf` crate.
//!
//! What is read: the joints of the first skin (or, without a skin, the node tree that holds the
//! first animated node), parents before children; End Sites are leaf nodes marked
//! `extras.end_site_of` (as [`crate::gltf`] writes them); joint names are `extras.joint` when
//! present (crowd exports), else the node name. Rest offsets are the nodes' translations;
//! frames come from one animation, sampled on a uniform grid whose step is the keyframe spacing
//! of its densest sampler. LINEAR and STEP samplers are evaluated exactly (rotations by slerp);
//! CUBICSPLINE is evaluated linearly between its keyframe values (its tangents are ignored).
//! Transforms of nodes above the root joint are folded into the root's rotation and
//! translation; scales are ignored (with a warning when not 1).
//!
//! Conventions: glTF is metres, Y-up, right-handed — the [`Clip`] convention — so values are
//! taken as they are.

use crate::error::{Error, Result};
use crate::motion::{Clip, Pose};
use crate::skeleton::{Channel, Joint, Skeleton};
use glam::{DQuat, DVec3};
use gltf::animation::util::ReadOutputs;
use gltf::animation::{Interpolation, Property};
use std::collections::{HashMap, HashSet};
use std::path::Path;

/// A clip read from a glTF file.
#[derive(Clone, Debug)]
pub struct Imported {
    /// The motion (metres, Y-up).
    pub clip: Clip,
    /// The animation's name, if it has one.
    pub animation: Option<String>,
    /// Names of all animations in the file, in file order.
    pub animations: Vec<String>,
    /// What was approximated or ignored.
    pub warnings: Vec<String>,
}

fn invalid(path: &Path, message: impl Into<String>) -> Error {
    Error::Invalid {
        field: path.display().to_string(),
        message: message.into(),
    }
}

/// Reads animation `animation` (default: the first) of a `.glb` or `.gltf` file.
pub fn read_file(path: &Path, animation: Option<usize>) -> Result<Imported> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_slice(&bytes, animation, path)
}

/// A string field of a node's `extras` object.
fn extra(node: &gltf::Node, key: &str) -> Option<String> {
    let raw = node.extras().as_ref()?;
    let v: serde_json::Value = serde_json::from_str(raw.get()).ok()?;
    v.get(key)?.as_str().map(str::to_string)
}

/// A node's rest transform.
fn rest(node: &gltf::Node) -> (DVec3, DQuat, DVec3) {
    let (t, r, s) = node.transform().decomposed();
    (
        DVec3::from(t.map(f64::from)),
        DQuat::from_array(r.map(f64::from)).normalize(),
        DVec3::from(s.map(f64::from)),
    )
}

/// One animated property of one node: keyframe times and values (3 or 4 wide).
struct Track {
    times: Vec<f64>,
    values: Vec<Vec<f64>>,
    interpolation: Interpolation,
}

impl Track {
    /// The value at time `t` (held before the first and after the last keyframe).
    fn at(&self, t: f64, rotation: bool) -> Vec<f64> {
        let n = self.times.len();
        if n == 1 || t <= self.times[0] {
            return self.values[0].clone();
        }
        if t >= self.times[n - 1] {
            return self.values[n - 1].clone();
        }
        let k = self
            .times
            .partition_point(|&x| x <= t)
            .saturating_sub(1)
            .min(n - 2);
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let a = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        // Exact keyframe hits (the common case) need no blending.
        if a < 1e-9 || self.interpolation == Interpolation::Step {
            return self.values[k].clone();
        }
        if a > 1.0 - 1e-9 {
            return self.values[k + 1].clone();
        }
        let (v0, v1) = (&self.values[k], &self.values[k + 1]);
        if rotation {
            let q0 = DQuat::from_slice(v0);
            let q1 = DQuat::from_slice(v1);
            q0.slerp(q1, a).to_array().to_vec()
        } else {
            v0.iter().zip(v1).map(|(x, y)| x + (y - x) * a).collect()
        }
    }
}

/// Reads animation `animation` (default: the first) of glTF bytes; `path` names them in errors.
pub fn from_slice(bytes: &[u8], animation: Option<usize>, path: &Path) -> Result<Imported> {
    let (doc, buffers, _) = gltf::import_slice(bytes).map_err(|e| invalid(path, e.to_string()))?;
    let mut warnings = Vec::new();
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    let mut parent: Vec<Option<usize>> = vec![None; nodes.len()];
    for n in &nodes {
        for c in n.children() {
            parent[c.index()] = Some(n.index());
        }
    }
    let animations: Vec<gltf::Animation> = doc.animations().collect();
    let names: Vec<String> = animations
        .iter()
        .map(|a| a.name().unwrap_or("").to_string())
        .collect();
    let anim = match animation {
        Some(i) => Some(animations.get(i).cloned().ok_or_else(|| {
            invalid(
                path,
                format!("animation {i} requested, the file has {}", animations.len()),
            )
        })?),
        None => animations.first().cloned(),
    };

    // The node set of the skeleton.
    let set: Vec<usize> = if let Some(skin) = doc.skins().next() {
        skin.joints().map(|j| j.index()).collect()
    } else {
        let first_animated = anim
            .as_ref()
            .and_then(|a| a.channels().next())
            .map(|c| c.target().node().index())
            .ok_or_else(|| {
                invalid(
                    path,
                    "no skin and no animation: nothing to read as a skeleton",
                )
            })?;
        let mut top = first_animated;
        while let Some(p) = parent[top] {
            top = p;
        }
        let mut out = vec![];
        let mut stack = vec![top];
        while let Some(n) = stack.pop() {
            if nodes[n].mesh().is_none() {
                out.push(n);
            }
            stack.extend(nodes[n].children().map(|c| c.index()));
        }
        out
    };
    let in_set: HashSet<usize> = set.iter().copied().collect();
    let is_end = |n: usize| {
        extra(&nodes[n], "end_site_of").is_some() && nodes[n].children().next().is_none()
    };
    let roots: Vec<usize> = set
        .iter()
        .copied()
        .filter(|&n| !parent[n].is_some_and(|p| in_set.contains(&p)) && !is_end(n))
        .collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => return Err(invalid(path, "the skeleton has no root joint")),
        many => {
            return Err(invalid(
                path,
                format!(
                    "the skeleton has {} root joints; one is supported",
                    many.len()
                ),
            ));
        }
    };
    // Parents first: depth-first from the root, children in file order.
    let mut order = vec![];
    let mut stack = vec![root];
    while let Some(n) = stack.pop() {
        order.push(n);
        let kids: Vec<usize> = nodes[n]
            .children()
            .map(|c| c.index())
            .filter(|c| in_set.contains(c) && !is_end(*c))
            .collect();
        stack.extend(kids.into_iter().rev());
    }
    let joint_of: HashMap<usize, usize> = order.iter().enumerate().map(|(j, &n)| (n, j)).collect();

    // Transform of the nodes above the root.
    let (mut above_r, mut above_t) = (DQuat::IDENTITY, DVec3::ZERO);
    let mut chain = vec![];
    let mut p = parent[root];
    while let Some(n) = p {
        chain.push(n);
        p = parent[n];
    }
    for &n in chain.iter().rev() {
        let (t, r, s) = rest(&nodes[n]);
        if (s - DVec3::ONE).abs().max_element() > 1e-6 {
            warnings.push(format!(
                "node '{}' above the root has scale {s}; ignored",
                nodes[n].name().unwrap_or("")
            ));
        }
        above_t += above_r * t;
        above_r = (above_r * r).normalize();
    }

    // Tracks per joint.
    let mut rot_tracks: HashMap<usize, Track> = HashMap::new();
    let mut pos_tracks: HashMap<usize, Track> = HashMap::new();
    if let Some(a) = &anim {
        for ch in a.channels() {
            let Some(&j) = joint_of.get(&ch.target().node().index()) else {
                continue;
            };
            let reader = ch.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let times: Vec<f64> = match reader.read_inputs() {
                Some(i) => i.map(f64::from).collect(),
                None => continue,
            };
            let interpolation = ch.sampler().interpolation();
            let mut values: Vec<Vec<f64>> = match reader.read_outputs() {
                Some(ReadOutputs::Rotations(r)) => {
                    r.into_f32().map(|q| q.map(f64::from).to_vec()).collect()
                }
                Some(ReadOutputs::Translations(t)) => {
                    t.map(|v| v.map(f64::from).to_vec()).collect()
                }
                Some(ReadOutputs::Scales(_)) => {
                    warnings.push(format!("scale animation of joint {j} ignored"));
                    continue;
                }
                _ => continue,
            };
            if interpolation == Interpolation::CubicSpline {
                // [in-tangent, value, out-tangent] per keyframe.
                values = values.chunks(3).filter_map(|c| c.get(1).cloned()).collect();
                warnings.push("CUBICSPLINE tangents ignored (linear between keyframes)".into());
            }
            if times.is_empty() || values.len() != times.len() {
                return Err(invalid(
                    path,
                    format!(
                        "an animation channel of joint {j} has {} times and {} values",
                        times.len(),
                        values.len()
                    ),
                ));
            }
            let track = Track {
                times,
                values,
                interpolation,
            };
            match ch.target().property() {
                Property::Rotation => {
                    rot_tracks.insert(j, track);
                }
                Property::Translation => {
                    pos_tracks.insert(j, track);
                }
                _ => {}
            }
        }
    }

    // The time grid: the densest track's spacing over the span of all tracks.
    let all: Vec<&Track> = rot_tracks.values().chain(pos_tracks.values()).collect();
    let (frames, frame_time, t0) = if all.is_empty() {
        warnings.push("no animation of the skeleton: one rest frame at 30 fps".into());
        (1, 1.0 / 30.0, 0.0)
    } else {
        let t0 = all.iter().map(|t| t.times[0]).fold(f64::INFINITY, f64::min);
        let t1 = all
            .iter()
            .map(|t| t.times[t.times.len() - 1])
            .fold(f64::NEG_INFINITY, f64::max);
        let densest = all
            .iter()
            .max_by_key(|t| t.times.len())
            .map_or(&all[0], |t| t);
        let n = densest.times.len();
        let span = densest.times[n - 1] - densest.times[0];
        if n < 2 || span <= 0.0 {
            (1, 1.0 / 30.0, t0)
        } else {
            let dt = span / (n - 1) as f64;
            (((t1 - t0) / dt).round() as usize + 1, dt, t0)
        }
    };

    // Skeleton.
    let mut joints = Vec::with_capacity(order.len());
    for (j, &n) in order.iter().enumerate() {
        let node = &nodes[n];
        let name = extra(node, "joint")
            .or_else(|| node.name().map(str::to_string))
            .unwrap_or_else(|| format!("node{n}"));
        let (t, _, _) = rest(node);
        let offset = if j == 0 { above_t + above_r * t } else { t };
        let mut channels = vec![];
        if j == 0 || pos_tracks.contains_key(&j) {
            channels.extend([Channel::Xposition, Channel::Yposition, Channel::Zposition]);
        }
        channels.extend([Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]);
        let end_sites = node
            .children()
            .filter(|c| in_set.contains(&c.index()) && is_end(c.index()))
            .map(|c| rest(&c).0)
            .collect();
        joints.push(Joint {
            name,
            parent: parent[n]
                .and_then(|p| joint_of.get(&p).copied())
                .filter(|_| j > 0),
            offset,
            channels,
            end_sites,
        });
    }
    let skeleton = Skeleton::new(joints).map_err(|source| Error::Skeleton {
        path: path.to_path_buf(),
        source,
    })?;

    // Poses.
    let rests: Vec<(DVec3, DQuat)> = order
        .iter()
        .map(|&n| {
            let (t, r, _) = rest(&nodes[n]);
            (t, r)
        })
        .collect();
    let mut poses = Vec::with_capacity(frames);
    for k in 0..frames {
        let t = t0 + k as f64 * frame_time;
        let mut rotations = Vec::with_capacity(order.len());
        let mut translations = Vec::with_capacity(order.len());
        for (j, (rt, rr)) in rests.iter().enumerate() {
            let r = rot_tracks
                .get(&j)
                .map_or(*rr, |tr| DQuat::from_slice(&tr.at(t, true)).normalize());
            let p = pos_tracks
                .get(&j)
                .map_or(*rt, |tr| DVec3::from_slice(&tr.at(t, false)));
            if j == 0 {
                rotations.push((above_r * r).normalize());
                translations.push(above_t + above_r * p);
            } else {
                rotations.push(r);
                translations.push(p);
            }
        }
        poses.push(Pose {
            rotations,
            translations,
        });
    }
    Ok(Imported {
        clip: Clip {
            skeleton,
            poses,
            frame_time,
        },
        animation: anim.and_then(|a| a.name().map(str::to_string)),
        animations: names,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk;
    use crate::gltf::{Arrangement, ExportClip, ExportOptions, to_glb_bytes, to_gltf_string};

    /// A three-joint chain swinging about Z, walking along +X.
    fn clip() -> Clip {
        let j = |name: &str, parent, offset, ends: Vec<DVec3>| Joint {
            name: name.into(),
            parent,
            offset,
            channels: vec![Channel::Zrotation],
            end_sites: ends,
        };
        let skeleton = Skeleton::new(vec![
            j("hips", None, DVec3::new(0.0, 1.0, 0.0), vec![]),
            j("leg.L", Some(0), DVec3::new(0.1, -0.5, 0.0), vec![]),
            j(
                "foot.L",
                Some(1),
                DVec3::new(0.0, -0.45, 0.0),
                vec![DVec3::new(0.0, 0.0, 0.12)],
            ),
        ])
        .unwrap();
        let poses = (0..12)
            .map(|f| {
                let a = 0.4 * (f as f64 * 0.5).sin();
                Pose {
                    rotations: vec![
                        DQuat::from_rotation_y(0.05 * f as f64),
                        DQuat::from_rotation_z(a),
                        DQuat::from_rotation_x(-a),
                    ],
                    translations: vec![
                        DVec3::new(0.03 * f as f64, 1.0, 0.0),
                        DVec3::new(0.1, -0.5, 0.0),
                        DVec3::new(0.0, -0.45, 0.0),
                    ],
                }
            })
            .collect();
        Clip {
            skeleton,
            poses,
            frame_time: 1.0 / 30.0,
        }
    }

    fn max_fk_error(a: &Clip, b: &Clip) -> f64 {
        let mut worst: f64 = 0.0;
        for (pa, pb) in a.poses.iter().zip(&b.poses) {
            let wa = fk::world_pose(&a.skeleton, pa);
            let wb = fk::world_pose(&b.skeleton, pb);
            let ea = fk::end_site_positions(&a.skeleton, &wa);
            let eb = fk::end_site_positions(&b.skeleton, &wb);
            for (x, y) in wa
                .positions
                .iter()
                .chain(&ea)
                .zip(wb.positions.iter().chain(&eb))
            {
                worst = worst.max((*x - *y).length());
            }
        }
        worst
    }

    #[test]
    fn our_glb_and_gltf_read_back_to_the_same_motion() {
        let c = clip();
        let opts = ExportOptions::default();
        let ex = [ExportClip {
            clip: &c,
            name: "walk".into(),
            root_offset: DVec3::ZERO,
        }];
        for bytes in [
            to_glb_bytes(&ex, &opts).unwrap(),
            to_gltf_string(&ex, &opts).unwrap().into_bytes(),
        ] {
            let back = from_slice(&bytes, None, Path::new("mem.glb")).unwrap();
            assert_eq!(back.clip.frame_count(), 12);
            assert!(
                (back.clip.frame_time - 1.0 / 30.0).abs() < 1e-6,
                "{}",
                back.clip.frame_time
            );
            let names: Vec<&str> = back
                .clip
                .skeleton
                .joints()
                .iter()
                .map(|j| j.name.as_str())
                .collect();
            assert_eq!(names, ["hips", "leg.L", "foot.L"]);
            assert_eq!(back.clip.skeleton.joint(2).end_sites.len(), 1);
            assert_eq!(back.animation.as_deref(), Some("walk"));
            let err = max_fk_error(&c, &back.clip);
            println!("glTF read-back FK error {err:.2e} m");
            assert!(err < 1e-5, "{err}");
        }
    }

    #[test]
    fn crowd_instance_parent_offset_is_folded_into_the_root() {
        let c = clip();
        let ex = [ExportClip {
            clip: &c,
            name: "a".into(),
            root_offset: DVec3::new(2.0, 0.0, -1.0),
        }];
        let opts = ExportOptions {
            arrangement: Arrangement::Crowd,
            ..ExportOptions::default()
        };
        let back = from_slice(
            &to_glb_bytes(&ex, &opts).unwrap(),
            None,
            Path::new("crowd.glb"),
        )
        .unwrap();
        // Verbatim names come back from extras.joint.
        assert_eq!(back.clip.skeleton.joint(1).name, "leg.L");
        let shift = back.clip.poses[3].translations[0] - c.poses[3].translations[0];
        assert!(
            shift.abs_diff_eq(DVec3::new(2.0, 0.0, -1.0), 1e-6),
            "{shift}"
        );
        assert!(from_slice(b"not a gltf", None, Path::new("x.glb")).is_err());
    }
}
