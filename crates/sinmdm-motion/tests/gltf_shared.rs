//! glTF export checked by reading it back: write → `gltf::import_slice` → evaluate the node
//! hierarchy with the animation's keyframes → compare world joint positions with our FK on every
//! frame. Synthetic clips always; every shared BVH when `$SINMDM_SHARED` or
//! `<workspace>/../shared` exists. The written files are also checked with the Khronos validator
//! (`node scripts/validate-gltf.mjs`) when node and `node_modules/gltf-validator` are present
//! (required when `SINMDM_REQUIRE_VALIDATOR=1`). Finally the shared `Fox.glb` and
//! `bird-animations.glb` are evaluated with the same reader and compared with their paired BVHs.

use glam::{DQuat, DVec3};
use sinmdm_motion::bvh::{self, ReadOptions};
use sinmdm_motion::gltf::{
    Arrangement, ExportClip, ExportOptions, to_glb_bytes, write_glb, write_gltf,
};
use sinmdm_motion::skeleton::{Channel, Joint, Skeleton};
use sinmdm_motion::units::{self, ConvertOptions};
use sinmdm_motion::{Clip, fk};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root: the nearest ancestor of this crate whose Cargo.toml has `[workspace]`.
fn workspace_root() -> PathBuf {
    let mut dir = Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf();
    loop {
        if std::fs::read_to_string(dir.join("Cargo.toml")).is_ok_and(|t| t.contains("[workspace]"))
        {
            return dir;
        }
        assert!(
            dir.pop(),
            "no workspace Cargo.toml above {}",
            env!("CARGO_MANIFEST_DIR")
        );
    }
}

/// `$SINMDM_SHARED`, else `<workspace>/../shared`, if it exists.
fn shared_dir() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("SINMDM_SHARED") {
        return Some(PathBuf::from(p)).filter(|p| p.is_dir());
    }
    let shared = workspace_root().join("..").join("shared");
    shared.is_dir().then_some(shared)
}

/// A fresh output directory for this test.
fn out_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("gltf_shared")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

// ---------------------------------------------------------------------------------------------
// A small glTF animation evaluator (independent of the writer): node TRS, animated by the
// LINEAR/STEP samplers of one animation at a time t, composed from the scene roots.

/// One animated property of one node.
enum Track {
    Translation(Vec<[f32; 3]>),
    Rotation(Vec<[f32; 4]>),
    Scale(Vec<[f32; 3]>),
}

struct Sampled {
    node: usize,
    times: Vec<f32>,
    step: bool,
    track: Track,
}

struct Evaluator {
    parents: Vec<Option<usize>>,
    /// Node indices in an order where parents come first.
    order: Vec<usize>,
    rest: Vec<(DVec3, DQuat, DVec3)>,
    names: Vec<String>,
    /// Verbatim joint names from `extras.joint` (else the node name).
    joint_names: Vec<String>,
    animations: Vec<(String, Vec<Sampled>)>,
    skins: Vec<Vec<usize>>,
}

impl Evaluator {
    fn new(bytes: &[u8]) -> Evaluator {
        let (doc, buffers, _) =
            gltf::import_slice(bytes).expect("the glTF must import (and validate)");
        let n = doc.nodes().count();
        let mut parents = vec![None; n];
        for node in doc.nodes() {
            for c in node.children() {
                parents[c.index()] = Some(node.index());
            }
        }
        let mut order = Vec::with_capacity(n);
        let mut stack: Vec<usize> = (0..n).filter(|&i| parents[i].is_none()).collect();
        while let Some(i) = stack.pop() {
            order.push(i);
            stack.extend(doc.nodes().nth(i).unwrap().children().map(|c| c.index()));
        }
        let rest = doc
            .nodes()
            .map(|node| {
                let (t, r, s) = node.transform().decomposed();
                (
                    DVec3::from(t.map(f64::from)),
                    DQuat::from_xyzw(r[0].into(), r[1].into(), r[2].into(), r[3].into()),
                    DVec3::from(s.map(f64::from)),
                )
            })
            .collect();
        let names: Vec<String> = doc
            .nodes()
            .map(|n| n.name().unwrap_or("").to_string())
            .collect();
        let joint_names = doc
            .as_json()
            .nodes
            .iter()
            .zip(&names)
            .map(|(node, name)| {
                node.extras
                    .as_ref()
                    .and_then(|raw| serde_json::from_str::<serde_json::Value>(raw.get()).ok())
                    .and_then(|v| v.get("joint").and_then(|j| j.as_str()).map(String::from))
                    .unwrap_or_else(|| name.clone())
            })
            .collect();
        let animations = doc
            .animations()
            .map(|anim| {
                let tracks = anim
                    .channels()
                    .filter_map(|ch| {
                        let reader = ch.reader(|b| Some(&buffers[b.index()]));
                        let times: Vec<f32> = reader.read_inputs()?.collect();
                        use gltf::animation::util::ReadOutputs;
                        let track = match reader.read_outputs()? {
                            ReadOutputs::Translations(t) => Track::Translation(t.collect()),
                            ReadOutputs::Rotations(r) => Track::Rotation(r.into_f32().collect()),
                            ReadOutputs::Scales(s) => Track::Scale(s.collect()),
                            ReadOutputs::MorphTargetWeights(_) => return None,
                        };
                        let interpolation = ch.sampler().interpolation();
                        assert_ne!(interpolation, gltf::animation::Interpolation::CubicSpline);
                        Some(Sampled {
                            node: ch.target().node().index(),
                            times,
                            step: interpolation == gltf::animation::Interpolation::Step,
                            track,
                        })
                    })
                    .collect();
                (anim.name().unwrap_or("").to_string(), tracks)
            })
            .collect();
        let skins = doc
            .skins()
            .map(|s| s.joints().map(|j| j.index()).collect())
            .collect();
        Evaluator {
            parents,
            order,
            rest,
            names,
            joint_names,
            animations,
            skins,
        }
    }

    fn animation(&self, name: &str) -> usize {
        self.animations
            .iter()
            .position(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no animation {name}"))
    }

    /// Key times of animation `a` (the first track's; ours share one input).
    fn key_times(&self, a: usize) -> &[f32] {
        &self.animations[a].1[0].times
    }

    /// World positions of every node at time `t` of animation `a`.
    fn world_positions(&self, a: usize, t: f32) -> Vec<DVec3> {
        let mut local = self.rest.clone();
        for s in &self.animations[a].1 {
            // Segment and weight; clamped outside the key range.
            let k = s.times.partition_point(|&x| x <= t);
            let (i, w) = if k == 0 {
                (0, 0.0)
            } else if k >= s.times.len() {
                (s.times.len() - 1, 0.0)
            } else if s.step {
                (k - 1, 0.0)
            } else {
                let (t0, t1) = (f64::from(s.times[k - 1]), f64::from(s.times[k]));
                (k - 1, (f64::from(t) - t0) / (t1 - t0))
            };
            let j = (i + 1).min(s.times.len() - 1);
            let v3 = |v: &[[f32; 3]]| {
                DVec3::from(v[i].map(f64::from)).lerp(DVec3::from(v[j].map(f64::from)), w)
            };
            match &s.track {
                Track::Translation(v) => local[s.node].0 = v3(v),
                Track::Scale(v) => local[s.node].2 = v3(v),
                Track::Rotation(v) => {
                    let q = |k: usize| {
                        DQuat::from_xyzw(
                            v[k][0].into(),
                            v[k][1].into(),
                            v[k][2].into(),
                            v[k][3].into(),
                        )
                        .normalize()
                    };
                    local[s.node].1 = if w == 0.0 { q(i) } else { q(i).slerp(q(j), w) };
                }
            }
        }
        let mut world = vec![glam::DMat4::IDENTITY; local.len()];
        for &n in &self.order {
            let (t, r, s) = local[n];
            let m = glam::DMat4::from_scale_rotation_translation(s, r, t);
            world[n] = match self.parents[n] {
                Some(p) => world[p] * m,
                None => m,
            };
        }
        world.iter().map(|m| m.w_axis.truncate()).collect()
    }
}

// ---------------------------------------------------------------------------------------------

/// Max over frames and joints of ‖glTF world − our FK (+ shift)‖, with joint j of the clip at
/// node `nodes[j]` and frame k at key k of animation `a`.
fn max_error(ev: &Evaluator, a: usize, clip: &Clip, nodes: &[usize], shift: DVec3) -> f64 {
    let ours = fk::world_positions(clip);
    let times = ev.key_times(a);
    assert_eq!(times.len(), clip.frame_count());
    let mut worst = 0.0f64;
    for (k, &t) in times.iter().enumerate() {
        assert!(
            (f64::from(t) - k as f64 * clip.frame_time).abs() < 1e-5,
            "key time {k}"
        );
        let world = ev.world_positions(a, t);
        for (j, &node) in nodes.iter().enumerate() {
            worst = worst.max((world[node] - (ours[k][j] + shift)).length());
        }
    }
    worst
}

/// Runs the Khronos validator on `files` if available; see the module header.
fn validate(files: &[PathBuf]) {
    let root = workspace_root();
    let required = std::env::var("SINMDM_REQUIRE_VALIDATOR").is_ok_and(|v| v == "1");
    let have_node = Command::new("node")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    let have_validator = root.join("node_modules").join("gltf-validator").is_dir();
    if !(have_node && have_validator) {
        assert!(
            !required,
            "SINMDM_REQUIRE_VALIDATOR=1 but node or node_modules/gltf-validator is missing: run npm install gltf-validator"
        );
        println!("skipping validator: run npm install gltf-validator");
        return;
    }
    let out = Command::new("node")
        .arg(root.join("scripts").join("validate-gltf.mjs"))
        .args(files)
        .current_dir(&root)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    print!("{text}");
    eprint!("{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "the glTF validator reported errors");
}

/// A synthetic clip with an awkward skeleton: a namespace, names that collide after sanitizing,
/// a zero-length bone, a leaf without End Site, a channel-less joint and an animated non-root
/// translation; rotations wander past ±180° and flip sign between frames.
fn synthetic() -> Clip {
    let rot = vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    let j = |name: &str,
             parent: Option<usize>,
             offset: [f64; 3],
             channels: Vec<Channel>,
             ends: Vec<DVec3>| Joint {
        name: name.into(),
        parent,
        offset: DVec3::from_array(offset),
        channels,
        end_sites: ends,
    };
    let mut root_ch = vec![Channel::Xposition, Channel::Yposition, Channel::Zposition];
    root_ch.extend(rot.clone());
    let mut slide = vec![Channel::Xposition, Channel::Yposition, Channel::Zposition];
    slide.extend(rot.clone());
    let skeleton = Skeleton::new(vec![
        j("rig:Hips", None, [0.0, 0.9, 0.0], root_ch, vec![]),
        j("Spine", Some(0), [0.0, 0.2, 0.0], slide, vec![]),
        j("Neck Aux", Some(1), [0.0, 0.0, 0.0], vec![], vec![]),
        j(
            "Head",
            Some(2),
            [0.0, 0.3, 0.05],
            rot.clone(),
            vec![DVec3::new(0.0, 0.2, 0.0)],
        ),
        j("Leg.L", Some(0), [0.1, -0.45, 0.0], rot.clone(), vec![]),
        j("LegL", Some(0), [-0.1, -0.45, 0.0], rot.clone(), vec![]),
        j(
            "Foot",
            Some(4),
            [0.0, -0.4, 0.1],
            rot,
            vec![DVec3::new(0.0, 0.0, 0.1)],
        ),
    ])
    .unwrap();
    let poses = (0..45)
        .map(|f| {
            let t = f as f64 / 30.0;
            let mut p = fk::rest_pose(&skeleton);
            for (k, joint) in skeleton.joints().iter().enumerate() {
                if joint.has_rotation() {
                    let a = 4.0 * t + k as f64;
                    let q = DQuat::from_euler(
                        glam::EulerRot::ZXY,
                        2.0 * a.sin(),
                        0.7 * a.cos(),
                        3.5 * t,
                    );
                    p.rotations[k] = if f % 3 == 1 { -q } else { q };
                }
            }
            p.translations[0] = DVec3::new(0.8 * t, 0.9 + 0.03 * (9.0 * t).sin(), -0.2 * t);
            p.translations[1] += DVec3::new(0.0, 0.02 * (5.0 * t).sin(), 0.01);
            p
        })
        .collect();
    Clip {
        skeleton,
        poses,
        frame_time: 1.0 / 30.0,
    }
}

/// Node index per joint, from the skin (joints in file order, then End Sites).
fn skin_nodes(ev: &Evaluator, skin: usize, joints: usize) -> Vec<usize> {
    ev.skins[skin][..joints].to_vec()
}

/// Node index per joint, by verbatim joint name (for files without a skin).
fn named_nodes(ev: &Evaluator, clip: &Clip) -> Vec<usize> {
    clip.skeleton
        .joints()
        .iter()
        .map(|j| ev.joint_names.iter().position(|n| *n == j.name).unwrap())
        .collect()
}

#[test]
fn synthetic_clips_roundtrip_in_every_arrangement() {
    let dir = out_dir("synthetic");
    let clip = synthetic();
    let mut other = clip.clone();
    other.poses.truncate(20);
    other.frame_time = 1.0 / 24.0;
    let height = units::skeleton_height(&clip.skeleton);
    let shift = DVec3::new(1.5, 0.0, -2.0);
    let clips = [
        ExportClip {
            clip: &clip,
            name: "sample_00".into(),
            root_offset: DVec3::ZERO,
        },
        ExportClip {
            clip: &other,
            name: "sample_01".into(),
            root_offset: shift,
        },
    ];
    let mut files = Vec::new();

    // Samples: one skeleton, one animation each (root_offset shifts the root track).
    let glb = dir.join("samples.glb");
    write_glb(&glb, &clips, &ExportOptions::default()).unwrap();
    let ev = Evaluator::new(&std::fs::read(&glb).unwrap());
    let nodes = skin_nodes(&ev, 0, clip.skeleton.len());
    assert_eq!(nodes, named_nodes(&ev, &clip));
    assert!(ev.names.contains(&"LegL_1".to_string()), "{:?}", ev.names);
    for (c, s) in [(&clip, DVec3::ZERO), (&other, shift)] {
        let a = ev.animation(if s == DVec3::ZERO {
            "sample_00"
        } else {
            "sample_01"
        });
        let err = max_error(&ev, a, c, &nodes, s);
        println!(
            "samples.glb animation {a}: max error {err:.2e} m = {:.2e}·H",
            err / height
        );
        assert!(err <= 1e-5 * height, "error {err}");
    }
    files.push(glb);

    // Crowd: one instance per clip, one animation.
    let glb = dir.join("crowd.glb");
    let crowd = ExportOptions {
        arrangement: Arrangement::Crowd,
        ..ExportOptions::default()
    };
    write_glb(&glb, &clips, &crowd).unwrap();
    let ev = Evaluator::new(&std::fs::read(&glb).unwrap());
    let a = ev.animation("crowd");
    for (i, (c, s)) in [(&clip, DVec3::ZERO), (&other, shift)]
        .into_iter()
        .enumerate()
    {
        let nodes = skin_nodes(&ev, i, c.skeleton.len());
        // The crowd animation has keys for both instances; evaluate this instance's keys.
        let ours = fk::world_positions(c);
        let mut worst = 0.0f64;
        for (k, pose) in ours.iter().enumerate() {
            let world = ev.world_positions(a, (k as f64 * c.frame_time) as f32);
            for (j, &n) in nodes.iter().enumerate() {
                worst = worst.max((world[n] - (pose[j] + s)).length());
            }
        }
        println!("crowd.glb instance {i}: max error {worst:.2e} m");
        assert!(worst <= 1e-5 * height);
    }
    files.push(glb);

    // Embedded .gltf and skeleton-only .glb.
    let gltf = dir.join("samples.gltf");
    write_gltf(&gltf, &clips[..1], &ExportOptions::default()).unwrap();
    let ev = Evaluator::new(&std::fs::read(&gltf).unwrap());
    let err = max_error(&ev, 0, &clip, &named_nodes(&ev, &clip), DVec3::ZERO);
    assert!(err <= 1e-5 * height);
    files.push(gltf);
    let bare = dir.join("bare.glb");
    let opts = ExportOptions {
        mesh: false,
        end_sites: false,
        ..ExportOptions::default()
    };
    write_glb(&bare, &clips[..1], &opts).unwrap();
    let ev = Evaluator::new(&std::fs::read(&bare).unwrap());
    assert!(ev.skins.is_empty());
    let err = max_error(&ev, 0, &clip, &named_nodes(&ev, &clip), DVec3::ZERO);
    assert!(err <= 1e-5 * height);
    files.push(bare);
    assert!(!dir.join("bare.glb.tmp").exists());
    validate(&files);
}

/// Every `.bvh` under `dir`, sorted.
fn bvh_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "bvh") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn every_shared_bvh_roundtrips_through_glb() {
    let Some(shared) = shared_dir() else {
        println!("skipping: ../shared not found");
        return;
    };
    let dir = out_dir("shared");
    let root = shared.join("data").join("bvh");
    let mut files = Vec::new();
    let mut worst = 0.0f64;
    for path in bvh_files(&root) {
        let name = path.strip_prefix(&root).unwrap().display().to_string();
        let (motion, _) = bvh::read_file(&path, &ReadOptions::default()).unwrap();
        let (clip, _, _) = units::to_clip(&motion, &ConvertOptions::default()).unwrap();
        let height = units::skeleton_height(&clip.skeleton);
        let export = [ExportClip {
            clip: &clip,
            name: "sample_00".into(),
            root_offset: DVec3::ZERO,
        }];
        let bytes = to_glb_bytes(&export, &ExportOptions::default()).unwrap();
        let ev = Evaluator::new(&bytes);
        let nodes = skin_nodes(&ev, 0, clip.skeleton.len());
        let err = max_error(&ev, 0, &clip, &nodes, DVec3::ZERO);
        println!(
            "{name}: {} frames, {} joints, {} bytes, max error {err:.2e} m = {:.2e}·H",
            clip.frame_count(),
            clip.skeleton.len(),
            bytes.len(),
            err / height
        );
        assert!(err <= 1e-5 * height, "{name}: error {err} > 1e-5·H");
        worst = worst.max(err / height);
        let out = dir.join(name.replace(['/', '\\'], "__").replace(".bvh", ".glb"));
        std::fs::write(&out, &bytes).unwrap();
        files.push(out);
    }
    println!("worst: {worst:.2e}·H");
    validate(&files);
}

/// The shared glTF files against their paired BVHs (file units, no axis change): the world
/// position of every BVH joint, matched by name, on every BVH frame k, at the clip's k-th key.
#[test]
fn shared_gltf_matches_paired_bvh() {
    let Some(shared) = shared_dir() else {
        println!("skipping: ../shared not found");
        return;
    };
    let data = shared.join("data");
    let pairs = [
        (
            "gltf/Fox.glb",
            "Survey",
            "bvh/khronos_fox_converted/Fox-Survey.bvh",
        ),
        (
            "gltf/bird-animations.glb",
            "Idle",
            "bvh/mesh2motion_converted/bird-Idle.bvh",
        ),
    ];
    for (glb, anim, bvh_path) in pairs {
        let ev = Evaluator::new(&std::fs::read(data.join(glb)).unwrap());
        let a = ev.animation(anim);
        let (motion, _) = bvh::read_file(&data.join(bvh_path), &ReadOptions::default()).unwrap();
        let (clip, _, _) = units::to_clip(&motion, &ConvertOptions::file_units()).unwrap();
        let nodes: Vec<usize> = clip
            .skeleton
            .joints()
            .iter()
            .map(|j| {
                ev.names
                    .iter()
                    .position(|n| *n == j.name)
                    .unwrap_or_else(|| panic!("{glb}: no node {}", j.name))
            })
            .collect();
        let ours = fk::world_positions(&clip);
        let mut worst = 0.0f64;
        // BVH frame k is key k of the densest track (the bird's Idle starts at 1/24 s); the
        // BVH's printed frame time (0.0416667) would drift by 3e-6 s over the fox clip.
        let dense = ev.animations[a]
            .1
            .iter()
            .max_by_key(|s| s.times.len())
            .unwrap();
        assert_eq!(
            dense.times.len(),
            clip.frame_count(),
            "{glb}: keys vs BVH frames"
        );
        for (k, pose) in ours.iter().enumerate() {
            let world = ev.world_positions(a, dense.times[k]);
            for (j, &n) in nodes.iter().enumerate() {
                worst = worst.max((world[n] - pose[j]).length());
            }
        }
        println!(
            "{glb} '{anim}' vs {bvh_path}: {} frames, max joint error {worst:.2e} file units",
            clip.frame_count()
        );
        assert!(worst <= 3.5e-5, "{glb}: {worst}");
    }
}
