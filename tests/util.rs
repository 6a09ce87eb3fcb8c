//! Helpers shared by the integration tests: the `sinmdm` binary, scratch folders, clip loading
//! and the glTF validator.
//!
//! **The binary.** Cargo gives `CARGO_BIN_EXE_<name>` only to tests of the package that owns
//! the binary, and `sinmdm` belongs to `sinmdm-cli`, not to this root package. So the tests
//! locate it next to their own executable (`target/<profile>/deps/tests-…` →
//! `target/<profile>/sinmdm`). When it is missing, or older than any source file of the
//! workspace, it is (re)built once per test binary with `cargo build -p sinmdm-cli` (guarded by
//! a `OnceLock`), in the same profile and target folder; when that build cannot run, the tests
//! fail with the command to run by hand.

#![allow(dead_code)]

use sinmdm::motion::units::{self, ConvertOptions, TrimStart};
use sinmdm::motion::{Clip, Motion, bvh};
use sinmdm::{MotionMeta, apps::Reference};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use std::time::SystemTime;

/// The workspace root (the root package's manifest folder).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A shipped clip in `data/`.
pub fn data(name: &str) -> PathBuf {
    root().join("data").join(name)
}

/// The newest modification time of any `.rs` or `Cargo.toml` file under `dir`.
fn newest_source(dir: &Path) -> Option<SystemTime> {
    let mut newest = None;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                if p.file_name()
                    .is_some_and(|n| n != "target" && n != "node_modules")
                {
                    stack.push(p);
                }
            } else if p.extension().is_some_and(|x| x == "rs")
                || p.file_name().is_some_and(|n| n == "Cargo.toml")
            {
                let t = e.metadata().and_then(|m| m.modified()).ok();
                newest = newest.max(t);
            }
        }
    }
    newest
}

/// The `sinmdm` binary of this build profile, built first if missing or stale.
pub fn sinmdm_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let exe = std::env::current_exe().expect("the test executable has a path");
        // target/<profile>/deps/tests-HASH → target/<profile>/sinmdm
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("the test executable lies in target/<profile>/deps");
        let bin = profile_dir.join(format!("sinmdm{}", std::env::consts::EXE_SUFFIX));
        let built = std::fs::metadata(&bin).and_then(|m| m.modified()).ok();
        let sources = [root().join("src"), root().join("crates")]
            .iter()
            .filter_map(|d| newest_source(d))
            .max();
        let fresh = matches!((built, sources), (Some(b), Some(s)) if b >= s);
        if !fresh {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let profile = profile_dir
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("debug");
            let target_dir = profile_dir.parent().expect("target/<profile> has a parent");
            let mut cmd = Command::new(cargo);
            cmd.current_dir(root())
                .args(["build", "-q", "-p", "sinmdm-cli", "--target-dir"])
                .arg(target_dir);
            if profile != "debug" {
                cmd.args(["--profile", profile]);
            }
            let status = cmd.status();
            assert!(
                matches!(status, Ok(s) if s.success()) && bin.exists(),
                "could not build {}: {status:?}; run `cargo build -p sinmdm-cli` first",
                bin.display()
            );
        }
        bin
    })
}

/// Runs `sinmdm ARGS…` and returns its output.
pub fn sinmdm<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    Command::new(sinmdm_bin())
        .args(args)
        .output()
        .expect("the sinmdm binary runs")
}

/// Stderr of a run, lossily decoded.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `sinmdm ARGS…` and asserts success; returns stderr.
#[track_caller]
pub fn sinmdm_ok<I, S>(args: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let out = sinmdm(args);
    let err = stderr(&out);
    assert!(
        out.status.success(),
        "sinmdm failed ({:?}):\n{err}",
        out.status
    );
    err
}

/// Runs `sinmdm ARGS…`, asserts a clean failure (non-zero exit, no panic) and returns stderr.
#[track_caller]
pub fn sinmdm_fails<I, S>(args: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let out = sinmdm(args);
    let err = stderr(&out);
    assert!(
        !out.status.success(),
        "expected a failure, got success:\n{err}"
    );
    assert!(!err.contains("panicked"), "the binary panicked:\n{err}");
    assert!(err.contains("error"), "no error message:\n{err}");
    err
}

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir()
        .join(format!("sinmdm-tests-{}", std::process::id()))
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create a scratch folder");
    dir
}

/// Reads a BVH file as the file-form motion.
#[track_caller]
pub fn read_motion(path: &Path) -> Motion {
    bvh::read_file(path, &Default::default())
        .unwrap_or_else(|e| panic!("{} does not parse: {e}", path.display()))
        .0
}

/// Reads a BVH file the way the application commands read a reference for `meta`: the model's
/// units, up axis and translation mode; `trim` as given.
#[track_caller]
pub fn read_clip(path: &Path, meta: &MotionMeta, trim: TrimStart) -> Clip {
    let motion = read_motion(path);
    let opts = ConvertOptions {
        unit_scale: Some(meta.conversion.unit_scale),
        up_axis: Some(meta.conversion.up_axis),
        translation_mode: Some(meta.conversion.translation_mode),
        trim_start: trim,
    };
    units::to_clip(&motion, &opts).expect("the clip converts").0
}

/// A BVH file as a [`Reference`] for `meta`, read like the CLI reads it.
#[track_caller]
pub fn reference(path: &Path, meta: &MotionMeta) -> Reference {
    Reference::new(meta, &read_clip(path, meta, TrimStart::Auto)).expect("a valid reference")
}

/// Validates a glTF file with the Khronos validator when it is installed (`npm install`);
/// without it the check is skipped with a message, unless `SINMDM_REQUIRE_VALIDATOR=1`.
#[track_caller]
pub fn validate_gltf(path: &Path) {
    let installed = root().join("node_modules/gltf-validator").exists();
    if !installed {
        assert!(
            std::env::var("SINMDM_REQUIRE_VALIDATOR").as_deref() != Ok("1"),
            "SINMDM_REQUIRE_VALIDATOR=1 but node_modules/gltf-validator is missing (npm install)"
        );
        println!(
            "skipping glTF validation of {}: gltf-validator not installed",
            path.display()
        );
        return;
    }
    let out = Command::new("node")
        .current_dir(root())
        .arg("scripts/validate-gltf.mjs")
        .arg(path)
        .output();
    match out {
        Ok(o) => {
            let text = String::from_utf8_lossy(&o.stdout).into_owned() + &stderr(&o);
            println!("{}", text.trim());
            assert!(
                o.status.success(),
                "{} fails validation:\n{text}",
                path.display()
            );
        }
        Err(e) => {
            assert!(
                std::env::var("SINMDM_REQUIRE_VALIDATOR").as_deref() != Ok("1"),
                "cannot run node: {e}"
            );
            println!(
                "skipping glTF validation of {}: cannot run node ({e})",
                path.display()
            );
        }
    }
}
