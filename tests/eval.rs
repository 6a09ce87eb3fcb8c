//! `sinmdm eval` end to end: raw feature arrays (.npy), BVH samples cut from a shipped clip, a
//! tiny trained model, and the error messages for bad inputs.

use crate::util::{data, scratch, sinmdm, sinmdm_fails, sinmdm_ok, stderr};
use std::path::{Path, PathBuf};

/// A `.npy` (v1, `<f4`, C order) of `data` with `shape`.
fn write_npy(path: &Path, shape: &[usize], data: &[f32]) {
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}{}), }}",
        dims.join(", "),
        if dims.len() == 1 { "," } else { "" }
    );
    let used = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - used % 64) % 64));
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
}

/// A smooth random walk `[frames, dim]` (deterministic).
fn random_walk(frames: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) as f32
    };
    let mut x = vec![0f32; dim];
    let mut out = Vec::with_capacity(frames * dim);
    for _ in 0..frames {
        for v in x.iter_mut() {
            *v += 0.2 * next();
        }
        out.extend_from_slice(&x);
    }
    out
}

fn json_of(stdout: &[u8]) -> serde_json::Value {
    serde_json::from_slice(stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}): {}",
            String::from_utf8_lossy(stdout)
        )
    })
}

fn mean(j: &serde_json::Value, metric: &str) -> f64 {
    j[metric]["mean"]
        .as_f64()
        .unwrap_or_else(|| panic!("no {metric}.mean in {j}"))
}

#[test]
fn eval_features_gt_against_itself() {
    let dir = scratch("eval_features");
    let (m, d) = (60, 8);
    let gt = random_walk(m, d, 3);
    write_npy(&dir.join("gt.npy"), &[m, d], &gt);
    // Two samples, each the GT played twice (L = 2M).
    let twice: Vec<f32> = gt.iter().chain(&gt).copied().collect();
    let both: Vec<f32> = twice.iter().chain(&twice).copied().collect();
    write_npy(&dir.join("samples.npy"), &[2, 2 * m, d], &both);
    let out = sinmdm([
        "eval".as_ref(),
        "--features".as_ref(),
        dir.join("gt.npy").as_os_str(),
        dir.join("samples.npy").as_os_str(),
        "--json".as_ref(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.starts_with("{\"coverage\":"),
        "metrics come first, in order: {text}"
    );
    let j = json_of(&out.stdout);
    for key in [
        "coverage",
        "global_diversity",
        "local_diversity",
        "inter_diversity",
        "intra_diversity_diff",
        "nearest_frame",
        "info",
        "notes",
        "fidelity",
    ] {
        assert!(j.get(key).is_some(), "missing {key}: {j}");
    }
    println!(
        "GT vs itself: coverage {}, GD {}, LD {}, NF {}",
        mean(&j, "coverage"),
        mean(&j, "global_diversity"),
        mean(&j, "local_diversity"),
        mean(&j, "nearest_frame")
    );
    assert_eq!(mean(&j, "coverage"), 100.0);
    assert_eq!(mean(&j, "global_diversity"), 0.0);
    assert_eq!(mean(&j, "nearest_frame"), 0.0);
    assert_eq!(j["coverage"]["per_sample"].as_array().unwrap().len(), 2);
    assert_eq!(j["info"]["samples"], 2);
    assert_eq!(j["info"]["gt_frames"], m);
    assert_eq!(j["info"]["sample_frames"], 2 * m);
    assert_eq!(j["info"]["protocol"], "sinmdm");
    assert_eq!(j["info"]["feature_slice"], "[0, 8) of 8");
    assert!(
        j["info"]["sources"]["samples"][0]
            .as_str()
            .unwrap()
            .ends_with("samples.npy")
    );

    // The table form, with --drop-last.
    let out = sinmdm([
        "eval".as_ref(),
        "--features".as_ref(),
        dir.join("gt.npy").as_os_str(),
        dir.join("samples.npy").as_os_str(),
        "--drop-last".as_ref(),
        "2".as_ref(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let table = String::from_utf8_lossy(&out.stdout);
    println!("{table}");
    assert!(table.contains("coverage") && table.contains(" ± ") && table.contains("fidelity:"));
    assert!(table.contains("[0, 6) of 8"), "{table}");
}

#[test]
fn eval_features_errors_are_clear() {
    let dir = scratch("eval_features_errors");
    write_npy(&dir.join("short.npy"), &[20, 4], &random_walk(20, 4, 1));
    write_npy(&dir.join("gt.npy"), &[40, 4], &random_walk(40, 4, 1));
    write_npy(&dir.join("d3.npy"), &[80, 3], &random_walk(80, 3, 2));
    write_npy(&dir.join("ok.npy"), &[80, 4], &random_walk(80, 4, 2));
    let run = |gt: &str, s: &str| {
        sinmdm_fails([
            "eval".as_ref(),
            "--features".as_ref(),
            dir.join(gt).as_os_str(),
            dir.join(s).as_os_str(),
        ])
    };
    let e = run("short.npy", "ok.npy");
    assert!(
        e.contains("GT has 20 frames") && e.contains("at least 31"),
        "{e}"
    );
    let e = run("gt.npy", "d3.npy");
    assert!(e.contains("expected 4 channels, found 3"), "{e}");
    let e = run("gt.npy", "missing.npy");
    assert!(e.contains("missing.npy: no such file"), "{e}");
    let e = sinmdm_fails([
        "eval",
        "--features",
        data("cmu_12_01_walk.bvh").to_str().unwrap(),
        "x.npy",
    ]);
    assert!(e.contains("expected a .npy or .safetensors"), "{e}");
    let e = sinmdm_fails(["eval", "model.model"]);
    assert!(e.contains("--gt"), "{e}");
}

/// Writes the BVH `src` with its motion rows replaced by the `segments` (ranges of source rows)
/// one after the other, and its frame time set to `frame_time` when given. With `continuous`,
/// each segment's root x/z is shifted to continue the previous one (no teleport at the seam).
fn recut_bvh(
    src: &Path,
    segments: &[std::ops::Range<usize>],
    continuous: bool,
    frame_time: Option<&str>,
    out: &Path,
) {
    let text = std::fs::read_to_string(src).unwrap();
    let (head, motion) = text.split_at(text.find("MOTION").unwrap());
    let mut lines = motion.lines();
    lines.next(); // MOTION
    let _frames = lines.next();
    let time_line = lines.next().unwrap().to_string();
    let body: Vec<Vec<f64>> = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for seg in segments {
        let (mut dx, mut dz) = (0.0, 0.0);
        if continuous && rows.len() >= 2 {
            // The file's root channels are Xposition Yposition Zposition first.
            let (last, prev) = (&rows[rows.len() - 1], &rows[rows.len() - 2]);
            dx = 2.0 * last[0] - prev[0] - body[seg.start][0];
            dz = 2.0 * last[2] - prev[2] - body[seg.start][2];
        }
        for r in seg.clone() {
            let mut row = body[r].clone();
            row[0] += dx;
            row[2] += dz;
            rows.push(row);
        }
    }
    let mut s = format!("{head}MOTION\nFrames: {}\n", rows.len());
    match frame_time {
        Some(t) => s.push_str(&format!("Frame Time: {t}\n")),
        None => s.push_str(&(time_line + "\n")),
    }
    for row in rows {
        let vals: Vec<String> = row.iter().map(|v| format!("{v:.6}")).collect();
        s.push_str(&vals.join(" "));
        s.push('\n');
    }
    std::fs::write(out, s).unwrap();
}

#[test]
fn eval_bvh_samples_recut_from_the_gt() {
    let dir = scratch("eval_bvh");
    let gt = data("cmu_12_01_walk.bvh");
    // Row 0 is the T-pose the GT read drops; 520-row seams keep the 120 → 30 fps decimation
    // phase, so every sample frame is a GT frame.
    let twice = [1..521, 1..521];
    let recut = [201..521, 1..521, 1..201];
    let eval = |name: &str, segments: &[std::ops::Range<usize>], continuous: bool| {
        let (a, b) = (
            dir.join(format!("{name}_a.bvh")),
            dir.join(format!("{name}_b.bvh")),
        );
        recut_bvh(&gt, &twice, continuous, None, &a);
        recut_bvh(&gt, segments, continuous, None, &b);
        let out = sinmdm([
            "eval".as_ref(),
            "--gt".as_ref(),
            gt.as_os_str(),
            a.as_os_str(),
            b.as_os_str(),
            "--json".as_ref(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let j = json_of(&out.stdout);
        println!(
            "re-cut GT ({name}): coverage {}, GD {}, LD {}, NF {}, smoothness {:e}, skate {} \
             (GT {}), fidelity {}",
            mean(&j, "coverage"),
            mean(&j, "global_diversity"),
            mean(&j, "local_diversity"),
            mean(&j, "nearest_frame"),
            mean(&j, "smoothness_diff"),
            mean(&j, "foot_skate"),
            j["info"]["gt_foot_skate"],
            j["fidelity"]["pass"]
        );
        j
    };
    let j = eval("stitched", &recut, true);
    assert_eq!(mean(&j, "coverage"), 100.0);
    assert_eq!(j["info"]["gt_frames"], 131);
    assert_eq!(j["info"]["sample_frames"], 260);
    // Every sample frame is a GT frame, up to the contact labels at the seams.
    assert!(
        mean(&j, "nearest_frame") < 0.05,
        "{}",
        mean(&j, "nearest_frame")
    );
    assert!(mean(&j, "global_diversity") < 0.05);
    assert_eq!(j["fidelity"]["pass"], true, "{}", j["fidelity"]);
    let skate = mean(&j, "foot_skate");
    let gt_skate = j["info"]["gt_foot_skate"].as_f64().unwrap();
    assert!((skate - gt_skate).abs() < 0.02, "{skate} vs {gt_skate}");
    // The same cuts with the root teleporting at each seam: the features (root excluded) are
    // the same, the FK smoothness error is not.
    let t = eval("teleport", &recut, false);
    assert_eq!(mean(&t, "nearest_frame"), mean(&j, "nearest_frame"));
    let (smooth, jumpy) = (mean(&j, "smoothness_diff"), mean(&t, "smoothness_diff"));
    assert!(
        jumpy > 100.0 * smooth,
        "stitched {smooth:e}, teleporting {jumpy:e}"
    );
}

#[test]
fn eval_bvh_frame_time_and_skeleton_checks() {
    let dir = scratch("eval_bvh_checks");
    let gt = data("cmu_12_01_walk.bvh");
    let s = dir.join("one_fps.bvh");
    recut_bvh(&gt, std::slice::from_ref(&(1..41)), false, Some("1.0"), &s);
    // Without --sample-fps: a warning, and the 40 rows are read as 40 s of motion.
    let out = sinmdm([
        "eval".as_ref(),
        "--gt".as_ref(),
        gt.as_os_str(),
        s.as_os_str(),
        "--json".as_ref(),
    ]);
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("'Frame Time: 1.0'") && err.contains("--sample-fps"),
        "{err}"
    );
    assert_eq!(json_of(&out.stdout)["info"]["sample_frames"], 39 * 30 + 1);
    // With it: 40 rows at 120 fps are 10 frames at 30 fps, too short for the metrics.
    let e = sinmdm_fails([
        "eval".as_ref(),
        "--gt".as_ref(),
        gt.as_os_str(),
        s.as_os_str(),
        "--sample-fps".as_ref(),
        "120".as_ref(),
    ]);
    assert!(!e.contains("Frame Time: 1.0"), "{e}");
    assert!(e.contains("sample has 10 frames"), "{e}");
    // Another skeleton.
    let e = sinmdm_fails([
        "eval".as_ref(),
        "--gt".as_ref(),
        gt.as_os_str(),
        data("quaternius_human-Walk_Loop.bvh").as_os_str(),
    ]);
    assert!(e.contains("same skeleton"), "{e}");
    let e = sinmdm_fails([
        "eval".as_ref(),
        "--gt".as_ref(),
        gt.as_os_str(),
        "nope.bvh".as_ref(),
    ]);
    assert!(e.contains("nope.bvh: no such file"), "{e}");
}

#[test]
fn eval_model_samples_and_scores() {
    let dir = scratch("eval_model");
    let clip = data("cmu_12_01_walk.bvh");
    let model: PathBuf = dir.join("walk.model");
    sinmdm_ok([
        "train".as_ref(),
        clip.as_os_str(),
        "-o".as_ref(),
        model.as_os_str(),
        "--preset".as_ref(),
        "tiny".as_ref(),
        "--steps".as_ref(),
        "10".as_ref(),
    ]);
    let run = |extra: &[&str]| {
        let mut args: Vec<std::ffi::OsString> = vec![
            "eval".into(),
            model.clone().into(),
            "--gt".into(),
            clip.clone().into(),
            "--samples".into(),
            "2".into(),
            "--steps".into(),
            "4".into(),
            "--json".into(),
        ];
        args.extend(extra.iter().map(Into::into));
        let out = sinmdm(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        json_of(&out.stdout)
    };
    let j = run(&[]);
    println!(
        "tiny model: coverage {}, GD {}, fidelity {}",
        mean(&j, "coverage"),
        mean(&j, "global_diversity"),
        j["fidelity"]["pass"]
    );
    assert_eq!(j["info"]["samples"], 2);
    assert_eq!(j["info"]["gt_frames"], 131);
    assert_eq!(j["info"]["sample_frames"], 262);
    assert_eq!(j["info"]["seed"], 10);
    assert!(
        j["info"]["sampler"]
            .as_str()
            .unwrap()
            .contains("Dpm2mSde { steps: 4 }")
    );
    assert!(
        j["info"]["sources"]["model"]
            .as_str()
            .unwrap()
            .ends_with("walk.model")
    );
    assert_eq!(
        j["smoothness_diff"]["per_sample"].as_array().unwrap().len(),
        2
    );
    // A 10-step model is far from the data: the fidelity verdict must say so.
    assert_eq!(j["fidelity"]["pass"], false);
    let j = run(&["--length", "100", "--seed", "3"]);
    assert_eq!(j["info"]["sample_frames"], 100);
    assert_eq!(j["info"]["seed"], 3);
    let out = dir.join("report.json");
    let j2 = run(&["--length", "4s", "-o", out.to_str().unwrap()]);
    assert_eq!(j2["info"]["sample_frames"], 120);
    let saved: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(saved["coverage"], j2["coverage"]);
    // The wrong GT for this model.
    let e = sinmdm_fails([
        "eval".as_ref(),
        model.as_os_str(),
        "--gt".as_ref(),
        data("quaternius_human-Walk_Loop.bvh").as_os_str(),
    ]);
    assert!(e.contains("same skeleton"), "{e}");
}
