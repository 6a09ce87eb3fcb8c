//! `sinmdm train` and `sinmdm generate` end to end on the shipped Quaternius walk loop
//! (33 frames at 24 fps → 41 model frames at 30 fps) with the `tiny` preset:
//! * an interrupted run (SIGINT, as Ctrl-C sends it) leaves a checkpoint, and `--resume` ends in
//!   the same model as an uninterrupted run (identical samples for the same seed);
//! * generate writes the asked length at the model frame rate, numbered files for `--count`,
//!   a JSON sidecar, a preview GIF; a seed reproduces the bytes, another seed changes them;
//!   its glTF passes the validator.

use crate::util::{data, read_motion, scratch, sinmdm_bin, sinmdm_fails, sinmdm_ok, validate_gltf};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn train_args(model: &Path, steps: usize) -> Vec<String> {
    [
        "train",
        &data("quaternius_human-Walk_Loop.bvh").display().to_string(),
        "-o",
        &model.display().to_string(),
        "--preset",
        "tiny",
        "--steps",
        &steps.to_string(),
        "--checkpoint-every",
        "10",
        "--seed",
        "4",
    ]
    .map(String::from)
    .to_vec()
}

/// [`train_args`] followed by `extra` flags.
fn train_args_plus(model: &Path, steps: usize, extra: &[&str]) -> Vec<String> {
    let mut args = train_args(model, steps);
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn generate(model: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "generate".to_string(),
        model.display().to_string(),
        "-o".into(),
        out.display().to_string(),
        "--steps".into(),
        "10".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    sinmdm_ok(args)
}

fn bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

#[test]
fn cli_train_interrupted_and_resumed_equals_uninterrupted() {
    let dir = scratch("train_resume");
    let steps = 300;
    // Dropout on, so the masks (drawn from the seeded device RNG) must be reproduced too.
    let train_args = |out: &Path, steps: usize| {
        let mut args = train_args(out, steps);
        args.extend(["--dropout".to_string(), "0.1".to_string()]);
        args
    };
    let straight = dir.join("straight.model");
    let log = sinmdm_ok(train_args(&straight, steps));
    assert!(log.contains(&format!("({steps} steps)")), "{log}");

    // The same run, stopped by SIGINT once its first checkpoint is on disk.
    let resumed = dir.join("resumed.model");
    let ckpt = dir.join("resumed.model.ckpt");
    let child = Command::new(sinmdm_bin())
        .args(train_args(&resumed, steps))
        .stderr(Stdio::piped())
        .spawn()
        .expect("sinmdm runs");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !ckpt.exists() {
        assert!(Instant::now() < deadline, "no checkpoint after 120 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(killed.success());
    let out = child.wait_with_output().expect("train exits");
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("continue with --resume"),
        "the run was not interrupted before its end:\n{log}"
    );
    assert!(!resumed.exists(), "an interrupted run writes no model");
    let log = sinmdm_ok(
        train_args(&resumed, steps)
            .into_iter()
            .chain(["--resume".to_string()]),
    );
    assert!(log.contains("resuming from"), "{log}");

    let (a, b) = (dir.join("a.bvh"), dir.join("b.bvh"));
    generate(&straight, &a, &["--seed", "1"]);
    generate(&resumed, &b, &["--seed", "1"]);
    assert_eq!(bytes(&a), bytes(&b), "resume changed the model");

    let e = sinmdm_fails(
        train_args(&dir.join("none.model"), steps)
            .into_iter()
            .chain(["--resume".to_string()]),
    );
    assert!(e.contains("no checkpoint"), "{e}");
}

#[test]
fn cli_generate_lengths_counts_seeds_sidecar_preview() {
    let dir = scratch("generate");
    let model = dir.join("walk.model");
    sinmdm_ok(train_args(&model, 60));

    // --seconds at the model frame rate (30 fps), two numbered files, a sidecar, a preview.
    let out = dir.join("walk.bvh");
    let log = generate(
        &model,
        &out,
        &["--seconds", "2", "--count", "2", "--seed", "5", "--preview"],
    );
    assert!(log.contains("60 frames at 30 fps"), "{log}");
    let files = [dir.join("walk_00.bvh"), dir.join("walk_01.bvh")];
    let source = read_motion(&data("quaternius_human-Walk_Loop.bvh"));
    for f in &files {
        let m = read_motion(f);
        assert_eq!(m.frame_count(), 60);
        assert!((m.frame_time - 1.0 / 30.0).abs() < 1e-9, "{}", m.frame_time);
        assert_eq!(m.skeleton.len(), source.skeleton.len());
        for (j, (a, b)) in m
            .skeleton
            .joints()
            .iter()
            .zip(source.skeleton.joints())
            .enumerate()
        {
            assert_eq!(a.name, b.name, "joint {j}");
            assert_eq!(a.channels, b.channels, "joint {j} keeps its channel layout");
        }
    }
    assert_ne!(
        bytes(&files[0]),
        bytes(&files[1]),
        "the two samples are equal"
    );
    let sidecar: serde_json::Value =
        serde_json::from_slice(&bytes(&dir.join("walk.bvh.json"))).expect("JSON sidecar");
    assert_eq!(sidecar["seed"], 5);
    assert_eq!(sidecar["count"], 2);
    assert_eq!(sidecar["frames"], 60);
    assert_eq!(sidecar["outputs"].as_array().map(Vec::len), Some(2));
    let gif = bytes(&dir.join("walk.gif"));
    assert_eq!(&gif[..6], b"GIF89a", "the preview is a GIF");

    // The same seed reproduces the bytes; another seed does not.
    let again = dir.join("again.bvh");
    generate(
        &model,
        &again,
        &["--seconds", "2", "--count", "2", "--seed", "5"],
    );
    assert_eq!(bytes(&files[0]), bytes(&dir.join("again_00.bvh")));
    let other = dir.join("other.bvh");
    generate(&model, &other, &["--frames", "60", "--seed", "6"]);
    assert_ne!(bytes(&files[0]), bytes(&other));
    assert_eq!(read_motion(&other).frame_count(), 60);

    // glTF: one rig with one animation per sample, valid.
    let glb = dir.join("walk.glb");
    generate(&model, &glb, &["--frames", "45", "--count", "2"]);
    validate_gltf(&glb);
    let doc = gltf::Gltf::open(&glb).expect("the glb reads back");
    assert_eq!(doc.skins().count(), 1);
    assert_eq!(doc.animations().count(), 2);

    let e = sinmdm_fails([
        "generate",
        &model.display().to_string(),
        "-o",
        &out.display().to_string(),
        "--seconds",
        "-1",
    ]);
    assert!(e.contains("--seconds"), "{e}");
    let e = sinmdm_fails([
        "generate",
        &dir.join("missing.model").display().to_string(),
        "-o",
        &out.display().to_string(),
    ]);
    assert!(e.contains("missing.model"), "{e}");
}

#[test]
fn cli_train_recipe_flags_are_checked() {
    let dir = scratch("cli_train_flags");
    let model = dir.join("m.model");
    let run = |extra: &[&str]| sinmdm_fails(train_args_plus(&model, 2, extra));
    let e = run(&["--dilations", "2,4"]);
    assert!(e.contains("--dilations takes three numbers"), "{e}");
    let e = run(&["--dilations", "2,0,8"]);
    assert!(e.contains("dilations must lie in 1..=64"), "{e}");
    let e = run(&["--augment", "maybe"]);
    assert!(e.contains("expected `on` or `off`"), "{e}");
    let e = run(&["--dropout", "1.5"]);
    assert!(e.contains("dropout must lie in [0, 1), got 1.5"), "{e}");
    let e = run(&["--min-snr=-1"]);
    assert!(e.contains("min_snr"), "{e}");
    assert!(!model.exists(), "a refused recipe wrote a model");
    // A wide receptive field trains and says so.
    let log = sinmdm_ok(train_args_plus(
        &model,
        2,
        &["--dilations", "2,4,8", "--augment", "off", "--min-snr", "5"],
    ));
    assert!(log.contains("receptive field 45 frames"), "{log}");
    assert!(model.exists());
}

/// The `(N steps)` of a `wrote … (N steps) in …` line.
fn steps_written(log: &str) -> usize {
    log.lines()
        .find_map(|l| {
            l.strip_prefix("wrote ")?
                .split(" (")
                .nth(1)?
                .split(' ')
                .next()
        })
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no `wrote … (N steps)` line in\n{log}"))
}

#[test]
fn cli_train_time_budget_writes_the_model_and_resumes() {
    let dir = scratch("cli_train_minutes");
    let model = dir.join("m.model");
    let args = |extra: &[&str]| train_args_plus(&model, 1_000_000, extra);
    for bad in ["0", "-2", "soon"] {
        let e = sinmdm_fails(args(&[&format!("--minutes={bad}")]));
        assert!(e.contains("expected a positive number of minutes"), "{e}");
    }
    // 1.2 s for the whole command: far from a million steps, but a model.
    let log = sinmdm_ok(args(&["--minutes", "0.02"]));
    assert!(
        log.contains("time budget of 0.02 min reached at step"),
        "{log}"
    );
    let first = steps_written(&log);
    assert!((1..1_000_000).contains(&first), "{log}");
    let out = dir.join("a.bvh");
    generate(&model, &out, &["--seed", "1"]);
    assert!(read_motion(&out).frame_count() > 0);
    // The checkpoint it left continues the same run.
    let log = sinmdm_ok(args(&["--minutes", "0.02", "--resume"]));
    assert!(log.contains(&format!("at step {first}")), "{log}");
    assert!(steps_written(&log) > first, "{log}");
}
