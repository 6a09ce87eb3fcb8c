//! Representation round trip on every shared BVH file: BVH → clip (metres, Y-up) → generic
//! features (f32) → clip, comparing FK joint positions on every frame. Needs
//! `$SINMDM_SHARED` or `<workspace>/../shared`; skips with a message otherwise.

use sinmdm_motion::bvh::{self, ReadOptions};
use sinmdm_motion::representation::{self, EncodeOptions, SlotKind};
use sinmdm_motion::units::{self, ConvertOptions};
use sinmdm_motion::{fk, resample};
use std::path::{Path, PathBuf};

/// `$SINMDM_SHARED`, else `<dir holding the workspace Cargo.toml>/../shared`, if it exists.
fn shared_dir() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("SINMDM_SHARED") {
        return Some(PathBuf::from(p)).filter(|p| p.is_dir());
    }
    let mut dir = Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf();
    loop {
        let manifest = dir.join("Cargo.toml");
        if std::fs::read_to_string(&manifest).is_ok_and(|t| t.contains("[workspace]")) {
            let shared = dir.join("..").join("shared");
            return shared.is_dir().then_some(shared);
        }
        if !dir.pop() {
            return None;
        }
    }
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
fn generic_roundtrip_on_every_shared_bvh() {
    let Some(shared) = shared_dir() else {
        println!("skipping: ../shared not found");
        return;
    };
    let root = shared.join("data").join("bvh");
    let files = bvh_files(&root);
    assert!(
        files.len() >= 20,
        "expected the shared BVH set, found {}",
        files.len()
    );
    let mut worst = 0.0f64;
    for path in &files {
        let name = path.strip_prefix(&root).unwrap().display().to_string();
        let (motion, _) = bvh::read_file(path, &ReadOptions::default()).unwrap();
        let (clip, _, _) = units::to_clip(&motion, &ConvertOptions::default()).unwrap();
        // The training pipeline's rate: 30 fps (also keeps the test fast).
        let (clip, _) = resample::resample(&clip, 30.0).unwrap();
        let (features, meta) = representation::encode(&clip, &EncodeOptions::default()).unwrap();
        let (back, report) = representation::decode(&features, &meta).unwrap();
        assert_eq!(report.degenerate_rotations, 0, "{name}");
        let height = units::skeleton_height(&clip.skeleton);
        let a = fk::world_positions(&clip);
        let b = fk::world_positions(&back);
        let err = a
            .iter()
            .zip(&b)
            .flat_map(|(fa, fb)| fa.iter().zip(fb).map(|(p, q)| (*p - *q).length()))
            .fold(0.0f64, f64::max);
        let count =
            |f: fn(&SlotKind) -> bool| meta.layout.slots.iter().filter(|s| f(&s.kind)).count();
        let contacts: Vec<&str> = meta
            .contacts
            .joints
            .iter()
            .map(|&j| clip.skeleton.joint(j).name.as_str())
            .collect();
        println!(
            "{name}: {} frames, C = {} (R {} T {} K {}), H = {height:.3} m, max FK error {err:.2e} m = {:.2e}·H; contacts {contacts:?}",
            clip.frame_count(),
            meta.channels(),
            count(|k| matches!(k, SlotKind::Rotation { .. })),
            count(|k| matches!(k, SlotKind::Translation { .. })),
            count(|k| matches!(k, SlotKind::Contact { .. })),
            err / height
        );
        assert!(
            err <= 1e-4 * height,
            "{name}: FK error {err} > 1e-4·H ({height})"
        );
        worst = worst.max(err / height);
    }
    println!("worst over {} files: {worst:.2e}·H", files.len());
}
