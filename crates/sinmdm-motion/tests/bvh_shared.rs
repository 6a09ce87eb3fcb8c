//! Round trips over every BVH file of the shared data set (`<shared>/data/bvh`, searched
//! recursively) and the repository's `data/*.bvh`:
//! * parse → write → parse keeps names, offsets, End Sites, channels, frame count and frame time
//!   exactly, values to ≤ 1e-6, and joint world positions to ≤ 1e-5·H on every frame;
//! * file → working form (metres, Y-up, trimmed) → file form reproduces FK to ≤ 1e-5·H, which
//!   checks the inverse conversion and Euler continuity;
//! * the detected up axis matches the ground truth of `SOURCES.md` for every shared file
//!   ([`EXPECTED_UP`]; other files are only printed), and the converted Mesh2Motion files come
//!   out in metres (u = 1, not assumed).
//!
//! H is the rest height in file units ([`skeleton_height`]). The shared folder is
//! `$SINMDM_SHARED`, else `<workspace>/../shared`; absent, the shared part is skipped.

use glam::DVec3;
use sinmdm_motion::bvh::{self, ReadOptions};
use sinmdm_motion::fk::world_positions;
use sinmdm_motion::rotation::euler_to_quat;
use sinmdm_motion::units::{
    self, ConvertOptions, TrimStart, UpAxis, skeleton_height, to_clip, to_motion,
};
use sinmdm_motion::{Motion, TranslationMode};
use std::path::{Path, PathBuf};

/// Ground-truth up axis of every shared file (`<shared>/data/bvh/SOURCES.md`): Y-up unless
/// listed as Z-up. `pybvh/bvh_test3.bvh` stands along Y in its rest pose while a root rotation
/// lays its motion along Z; Y counts as right for it.
const EXPECTED_UP: &[(&str, UpAxis)] = &[
    ("bvh_anim/test_mocapbank.bvh", UpAxis::Y),
    ("bvh_anim/test_simple.bvh", UpAxis::Y),
    ("fairmotion/01_01.bvh", UpAxis::Y),
    ("fairmotion/sinusoidal.bvh", UpAxis::Y),
    ("khronos_fox_converted/Fox-Survey.bvh", UpAxis::Y),
    ("makehuman/10_01.bvh", UpAxis::Y),
    ("makehuman/tpose.bvh", UpAxis::Z),
    ("makehuman/zombieWalk1.bvh", UpAxis::Z),
    ("mesh2motion_converted/bird-Idle.bvh", UpAxis::Y),
    ("mesh2motion_converted/fox-Bark.bvh", UpAxis::Y),
    ("mesh2motion_converted/horse-Turn_Left.bvh", UpAxis::Y),
    ("mesh2motion_converted/kaiju-Walk_RM.bvh", UpAxis::Y),
    ("mesh2motion_converted/m2m_human-Backflip.bvh", UpAxis::Y),
    (
        "mesh2motion_converted/m2m_human-Dance_Body_Roll.bvh",
        UpAxis::Y,
    ),
    (
        "mesh2motion_converted/quaternius_human-Jump_Start.bvh",
        UpAxis::Y,
    ),
    (
        "mesh2motion_converted/quaternius_human-Punch_Cross.bvh",
        UpAxis::Y,
    ),
    (
        "mesh2motion_converted/quaternius_human-Sprint_Loop.bvh",
        UpAxis::Y,
    ),
    (
        "mesh2motion_converted/quaternius_human-Walk_Loop.bvh",
        UpAxis::Y,
    ),
    ("mesh2motion_converted/shark-Swim_Vertical.bvh", UpAxis::Y),
    ("mesh2motion_converted/snake-Side_winding.bvh", UpAxis::Y),
    ("pybvh/bvh_test1.bvh", UpAxis::Z),
    ("pybvh/bvh_test3.bvh", UpAxis::Y),
    ("pybvh/cmu_12_01_walk.bvh", UpAxis::Y),
    ("pymo/AV_8Walk_Meredith_HVHA_Rep1.bvh", UpAxis::Y),
];

/// The workspace root: the nearest ancestor of this crate whose Cargo.toml has `[workspace]`.
fn workspace_root() -> Option<PathBuf> {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        let toml = dir.join("Cargo.toml");
        if std::fs::read_to_string(&toml).is_ok_and(|t| t.contains("[workspace]")) {
            return Some(dir);
        }
        if !dir.pop() {
            return None;
        }
    }
}

fn shared_dir() -> Option<PathBuf> {
    if let Ok(s) = std::env::var("SINMDM_SHARED") {
        let p = PathBuf::from(s);
        return p.is_dir().then_some(p);
    }
    let p = workspace_root()?.join("..").join("shared");
    p.is_dir().then_some(p)
}

fn collect_bvh(dir: &Path, recursive: bool, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            if recursive {
                collect_bvh(&p, true, out);
            }
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")) {
            out.push(p);
        }
    }
}

fn all_files() -> Vec<PathBuf> {
    let mut files = Vec::new();
    match shared_dir() {
        Some(s) => collect_bvh(&s.join("data").join("bvh"), true, &mut files),
        None => println!("skipping: ../shared not found"),
    }
    if let Some(root) = workspace_root() {
        collect_bvh(&root.join("data"), false, &mut files);
    }
    files
}

/// FK of a file-form motion in its own units and axes, `[frame][joint]`.
fn file_fk(m: &Motion, mode: TranslationMode) -> Vec<Vec<DVec3>> {
    let opts = ConvertOptions {
        translation_mode: Some(mode),
        ..ConvertOptions::file_units()
    };
    let (clip, _, _) = to_clip(m, &opts).expect("file-form conversion");
    world_positions(&clip)
}

fn max_fk_diff(a: &[Vec<DVec3>], b: &[Vec<DVec3>]) -> f64 {
    assert_eq!(a.len(), b.len(), "frame counts differ");
    a.iter()
        .zip(b)
        .flat_map(|(fa, fb)| fa.iter().zip(fb).map(|(p, q)| (*p - *q).length()))
        .fold(0.0, f64::max)
}

fn assert_same_hierarchy(a: &Motion, b: &Motion, name: &str) {
    assert_eq!(a.skeleton, b.skeleton, "{name}: hierarchy changed");
    assert_eq!(a.frame_count, b.frame_count, "{name}: frame count changed");
    assert_eq!(a.frame_time, b.frame_time, "{name}: frame time changed");
}

/// Largest angle difference (degrees) and position-channel difference between `a`'s frames from
/// `skip` on and `b`, after a file → clip → file conversion. Where the angles differ by more than
/// 1e-4° the rotation matrices must agree to 1e-9 and the event is counted: this happens where the
/// file itself switches Euler branch (near branch lock) or wraps by 360° between frames, which
/// the continuity rule of MOTION.md §2 does not reproduce.
fn value_diff(a: &Motion, skip: usize, b: &Motion) -> (f64, f64, usize) {
    let skel = &a.skeleton;
    let (mut ang, mut pos, mut branch) = (0.0f64, 0.0f64, 0usize);
    for f in 0..b.frame_count {
        let (ra, rb) = (a.frames.row(f + skip), b.frames.row(f));
        for (j, joint) in skel.joints().iter().enumerate() {
            let s = skel.channel_start(j);
            let mut jang: f64 = 0.0;
            let (mut ea, mut eb) = (vec![], vec![]);
            for (k, c) in joint.channels.iter().enumerate() {
                let d = (ra[s + k] - rb[s + k]).abs();
                if c.rotation_axis().is_some() {
                    jang = jang.max(d);
                    ea.push(ra[s + k].to_radians());
                    eb.push(rb[s + k].to_radians());
                } else if c.position_axis().is_some() {
                    pos = pos.max(d);
                }
            }
            if jang > 1e-4 {
                let axes = joint.rotation_axes();
                let qa = glam::DMat3::from_quat(euler_to_quat(&axes, &ea));
                let qb = glam::DMat3::from_quat(euler_to_quat(&axes, &eb));
                let md = (qa - qb)
                    .to_cols_array()
                    .iter()
                    .fold(0.0f64, |m, v| m.max(v.abs()));
                assert!(
                    md <= 1e-9,
                    "frame {f} joint '{}': angles differ by {jang}° and matrices by {md}",
                    joint.name
                );
                branch += 1;
            } else {
                ang = ang.max(jang);
            }
        }
    }
    (ang, pos, branch)
}

#[test]
fn bvh_shared_round_trips() {
    let files = all_files();
    if files.is_empty() {
        println!("skipping: no BVH files found");
        return;
    }
    println!(
        "{:<52} {:>4} {:>5} {:>6} {:>10} {:>4} {:>5} {:>8} {:>9} {:>9} {:>9} {:>9} {:>4}",
        "file",
        "jnt",
        "frm",
        "fps",
        "u",
        "up",
        "trim",
        "mode",
        "rw/H",
        "conv/H",
        "rw val",
        "conv deg",
        "alt"
    );
    let mut worst_rw: f64 = 0.0;
    let mut worst_conv: f64 = 0.0;
    let shared_bvh = shared_dir().map(|s| s.join("data").join("bvh"));
    let mut up_checked = 0usize;
    let mut wrong = Vec::new();
    for path in &files {
        let name = path
            .strip_prefix(path.ancestors().nth(2).unwrap_or(Path::new("")))
            .unwrap_or(path)
            .display()
            .to_string();
        let (m, warnings) =
            bvh::read_file(path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
        for w in &warnings {
            println!("  {name}: warning: {w}");
        }
        let (mode, _, _) = units::detect_translation_mode(&m);
        let fk0 = file_fk(&m, mode);
        let (file_clip, _, _) = to_clip(
            &m,
            &ConvertOptions {
                translation_mode: Some(mode),
                ..ConvertOptions::file_units()
            },
        )
        .expect("file-form conversion");
        let h = skeleton_height(&file_clip.skeleton);
        assert!(h > 0.0, "{name}: zero height");

        // parse → write → parse.
        let text = bvh::write_string(&m);
        let (m2, w2) = bvh::parse_str(&text, Path::new("<written>"), &ReadOptions { strict: true })
            .unwrap_or_else(|e| panic!("{name}: re-read failed: {e}"));
        assert!(
            w2.iter().all(|w| !w.message.contains("Frames")),
            "{name}: {w2:?}"
        );
        assert_same_hierarchy(&m, &m2, &name);
        let val_err = m
            .frames
            .values()
            .iter()
            .zip(m2.frames.values())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            val_err <= 1e-6,
            "{name}: written values differ by {val_err}"
        );
        let rw = max_fk_diff(&fk0, &file_fk(&m2, mode)) / h;
        assert!(rw <= 1e-5, "{name}: write/read FK error {rw}·H");
        worst_rw = worst_rw.max(rw);

        // file → working form → file.
        let (clip, conv, conv_warnings) =
            to_clip(&m, &ConvertOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
        for w in &conv_warnings {
            println!("  {name}: conversion: {w}");
        }
        assert_eq!(conv.translation_mode, mode);
        let back = to_motion(&clip, &m, &conv).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            back.skeleton, m.skeleton,
            "{name}: to_motion changed the skeleton"
        );
        assert_eq!(back.frame_count, m.frame_count - conv.trimmed_frames);
        let (ang_err, pos_err, branch) = value_diff(&m, conv.trimmed_frames, &back);
        assert!(
            ang_err <= 1e-4,
            "{name}: to_motion angles differ by {ang_err}°"
        );
        assert!(
            pos_err <= 1e-6,
            "{name}: to_motion positions differ by {pos_err}"
        );
        let fk_back = file_fk(&back, mode);
        let conv_err = max_fk_diff(&fk0[conv.trimmed_frames..], &fk_back) / h;
        assert!(
            conv_err <= 1e-5,
            "{name}: to_clip → to_motion FK error {conv_err}·H"
        );
        worst_conv = worst_conv.max(conv_err);
        // And the written file of the converted motion reads back to the same FK.
        let (m4, _) = bvh::parse_str(
            &bvh::write_string(&back),
            Path::new("<converted>"),
            &ReadOptions { strict: true },
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        let conv_rw = max_fk_diff(&fk_back, &file_fk(&m4, mode)) / h;
        assert!(
            conv_rw <= 1e-5,
            "{name}: converted write/read FK error {conv_rw}·H"
        );

        let fps = bvh::nominal_fps(m.frame_time)
            .map_or_else(|| format!("{:.3}", 1.0 / m.frame_time), |f| f.to_string());
        println!(
            "{:<52} {:>4} {:>5} {:>6} {:>9.5}{} {:>4} {:>5} {:>8} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>4}",
            name,
            m.skeleton.len(),
            m.frame_count,
            fps,
            conv.unit_scale,
            if conv.unit_scale_assumed { "*" } else { " " },
            conv.up_axis.name(),
            conv.trimmed_frames,
            format!("{:?}", conv.translation_mode),
            rw,
            conv_err,
            val_err,
            ang_err,
            branch
        );
        // Only shared files are held to the table; the repository's data/ is printed.
        let rel = shared_bvh
            .as_ref()
            .and_then(|s| path.strip_prefix(s).ok())
            .map(|rel| rel.to_string_lossy().replace('\\', "/"));
        let expected = rel
            .as_ref()
            .and_then(|rel| EXPECTED_UP.iter().find(|(n, _)| n == rel).map(|e| e.1));
        let verdict = match expected {
            Some(want) if want == conv.up_axis => "ok",
            Some(want) => {
                wrong.push(format!(
                    "{name}: up axis detected {}, expected {}",
                    conv.up_axis.name(),
                    want.name()
                ));
                "WRONG"
            }
            None => "not in table",
        };
        up_checked += usize::from(expected.is_some());
        // Every converted Mesh2Motion file is in metres (SOURCES.md).
        if rel.is_some_and(|r| r.starts_with("mesh2motion_converted/"))
            && (conv.unit_scale != 1.0 || conv.unit_scale_assumed)
        {
            wrong.push(format!(
                "{name}: u = {} (assumed: {}), expected metres",
                conv.unit_scale, conv.unit_scale_assumed
            ));
        }
        println!(
            "  trim: {}; up {} margin {} ({verdict})",
            conv.trim_reason,
            conv.up_axis.name(),
            conv.up_axis_margin
                .map_or_else(|| "-".to_string(), |m| format!("{:.0}%", m * 100.0))
        );
    }
    println!(
        "up axis: {up_checked} shared files checked; {} wrong up axes or units",
        wrong.len()
    );
    assert!(wrong.is_empty(), "{wrong:#?}");
    if shared_bvh.as_ref().is_some_and(|s| s.is_dir()) {
        assert_eq!(
            up_checked,
            EXPECTED_UP.len(),
            "a file of the up-axis table was not found"
        );
    }
    println!(
        "{} files; worst write/read FK error {worst_rw:.2e}·H, worst conversion FK error {worst_conv:.2e}·H",
        files.len()
    );
}

/// Converting with explicit options round-trips too, and Z-up files become Y-up in metres.
#[test]
fn bvh_shared_explicit_z_up_conversion() {
    let Some(shared) = shared_dir() else {
        println!("skipping: ../shared not found");
        return;
    };
    let path = shared.join("data/bvh/makehuman/zombieWalk1.bvh");
    if !path.is_file() {
        println!("skipping: {} not found", path.display());
        return;
    }
    let (m, _) = bvh::read_file(&path, &ReadOptions::default()).expect("parse");
    let opts = ConvertOptions {
        unit_scale: Some(0.1),
        up_axis: Some(UpAxis::Z),
        translation_mode: None,
        trim_start: TrimStart::None,
    };
    let (clip, conv, _) = to_clip(&m, &opts).expect("convert");
    let h = skeleton_height(&clip.skeleton);
    println!("zombieWalk1 as Z-up decimetres: height {h:.3} m");
    assert!((1.3..2.2).contains(&h), "height {h}");
    let fk = world_positions(&clip);
    let fk_file = file_fk(&m, conv.translation_mode);
    // Y-up metres positions are A·p·u with (x, y, z) → (x, z, −y).
    let err = fk
        .iter()
        .zip(&fk_file)
        .flat_map(|(a, b)| {
            a.iter()
                .zip(b)
                .map(|(p, q)| (*p - DVec3::new(q.x, q.z, -q.y) * 0.1).length())
        })
        .fold(0.0, f64::max);
    println!("zombieWalk1: max |FK_yup − A·FK_file·u| = {err:.2e} m");
    assert!(err < 1e-9);
}
