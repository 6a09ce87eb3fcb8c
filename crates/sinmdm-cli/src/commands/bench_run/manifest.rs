//! The benchmark manifest (TOML): which clips, how each is read, which presets and sampler
//! settings, and the `[quick]` variant for CI.
//!
//! Paths are relative to the manifest's folder, or start with `${SHARED}`, which resolves to
//! `$SINMDM_SHARED` or else `<repo>/../shared` (`<repo>`: the nearest folder above the manifest
//! whose `Cargo.toml` declares a `[workspace]`).
//!
//! ```toml
//! name = "shared"            # results are written as <name>.md / .csv / .json / _radar.png
//! presets = ["tiny", "fast"]
//! samples = 10               # per clip and preset
//! length = "2x"              # sample length (2x = twice the GT, the protocol)
//! sampler = "ddim"           # or "ddpm", "dpm2m-sde"
//! sampler_steps = 50
//! seed = 10                  # sampling noise and intra-diversity offsets
//! train_seed = 10
//! train_minutes = 10         # optional time budget per training run (steps done are tabled)
//! [steps]                    # optional step overrides per preset (note them in the table)
//! fast = 1500
//! [quick]                    # what --quick runs
//! presets = ["tiny"]
//! clips = 2
//! samples = 3
//! sampler_steps = 10
//! steps = 40
//! [[clip]]
//! name = "cmu_walk"
//! path = "${SHARED}/data/bvh/pybvh/cmu_12_01_walk.bvh"
//! fps = 30                   # model frame rate
//! trim_start = "auto"        # auto | none | N
//! unit_scale = 0.0564        # optional, metres per file unit
//! up_axis = "auto"
//! genmm = "${SHARED}/anchors/genmm/cmu_12_01_walk"   # optional folder of GenMM .bvh samples
//! genmm_fps = 30             # their real frame rate (GenMM writes Frame Time 1.0)
//! ```

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A training recipe by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PresetName {
    /// `TrainConfig::tiny`.
    Tiny,
    /// `TrainConfig::fast_for_clip` (the clip's length picks the field).
    Fast,
    /// `TrainConfig::paper`.
    Paper,
}

impl PresetName {
    /// The lowercase name.
    pub fn as_str(self) -> &'static str {
        match self {
            PresetName::Tiny => "tiny",
            PresetName::Fast => "fast",
            PresetName::Paper => "paper",
        }
    }
}

/// A sampler by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SamplerName {
    /// DDIM (η = 0).
    #[default]
    Ddim,
    /// Ancestral DDPM.
    Ddpm,
    /// SDE-DPM-Solver++(2M), written `"dpm2m-sde"`.
    #[serde(rename = "dpm2m-sde")]
    Dpm2mSde,
}

/// The `[quick]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quick {
    /// Presets to run (default: tiny).
    #[serde(default = "tiny_only")]
    pub presets: Vec<PresetName>,
    /// Use only the first N clips (default 2).
    #[serde(default = "two")]
    pub clips: usize,
    /// Samples per clip (default 3).
    #[serde(default = "three")]
    pub samples: usize,
    /// Sampler steps (default 10).
    pub sampler_steps: Option<usize>,
    /// Training steps for every preset (default 40).
    #[serde(default = "forty")]
    pub steps: usize,
}

fn tiny_only() -> Vec<PresetName> {
    vec![PresetName::Tiny]
}
fn two() -> usize {
    2
}
fn three() -> usize {
    3
}
fn forty() -> usize {
    40
}
fn ten() -> usize {
    10
}
fn ten_u64() -> u64 {
    10
}
fn thirty() -> f64 {
    30.0
}
fn auto() -> String {
    "auto".into()
}
fn two_x() -> String {
    "2x".into()
}
fn default_speed() -> f64 {
    0.54
}

/// One `[[clip]]` entry.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipEntry {
    /// Short name for tables.
    pub name: String,
    /// The BVH file.
    pub path: String,
    /// Model frame rate.
    #[serde(default = "thirty")]
    pub fps: f64,
    /// `auto`, `none` or a number of frames.
    #[serde(default = "auto")]
    pub trim_start: String,
    /// Metres per file unit (default: detected).
    pub unit_scale: Option<f64>,
    /// Up axis (default: detected).
    #[serde(default = "auto")]
    pub up_axis: String,
    /// Non-root joint translations: auto, absolute, delta.
    #[serde(default = "auto")]
    pub joint_translation: String,
    /// Contact joints by name (default: detected).
    #[serde(default)]
    pub contact_joints: Vec<String>,
    /// Contact speed threshold, m/s.
    #[serde(default = "default_speed")]
    pub contact_speed: f64,
    /// Folder of GenMM samples (`*.bvh`) for this clip.
    pub genmm: Option<String>,
    /// The GenMM samples' real frame rate.
    pub genmm_fps: Option<f64>,
}

/// A manifest file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Results file stem.
    pub name: String,
    /// Free text printed in the report.
    #[serde(default)]
    pub description: String,
    /// Presets to train.
    pub presets: Vec<PresetName>,
    /// Samples per clip and preset.
    #[serde(default = "ten")]
    pub samples: usize,
    /// Sample length (`2x`, frames or `Ns`).
    #[serde(default = "two_x")]
    pub length: String,
    /// Sampler.
    #[serde(default)]
    pub sampler: SamplerName,
    /// Sampler steps (default 50 for DDIM, 1000 for DDPM).
    pub sampler_steps: Option<usize>,
    /// Sampling seed (and intra-diversity seed).
    #[serde(default = "ten_u64")]
    pub seed: u64,
    /// Training seed.
    #[serde(default = "ten_u64")]
    pub train_seed: u64,
    /// A time budget per training run, in minutes: training stops before a step that would end
    /// past it, and the tables show the steps it reached (default: none, every step).
    pub train_minutes: Option<f64>,
    /// Step overrides per preset name.
    #[serde(default)]
    pub steps: BTreeMap<PresetName, usize>,
    /// The `--quick` variant.
    pub quick: Option<Quick>,
    /// The clips.
    #[serde(rename = "clip")]
    pub clips: Vec<ClipEntry>,
}

impl Manifest {
    /// Parses a manifest file.
    pub fn read(path: &Path) -> Result<Manifest> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let m: Manifest = toml::from_str(&text)
            .with_context(|| format!("{}: invalid manifest", path.display()))?;
        if m.clips.is_empty() {
            bail!("{}: lists no [[clip]]", path.display());
        }
        if m.presets.is_empty() {
            bail!("{}: lists no presets", path.display());
        }
        if m.samples == 0 {
            bail!("{}: samples must be at least 1", path.display());
        }
        if let Some(t) = m.train_minutes
            && !(t.is_finite() && t > 0.0)
        {
            bail!(
                "{}: train_minutes must be a positive number of minutes, got {t}",
                path.display()
            );
        }
        Ok(m)
    }

    /// The manifest as `--quick` runs it: the `[quick]` presets, clips, samples and steps.
    pub fn quick(mut self) -> Result<Manifest> {
        let q = self.quick.clone().with_context(|| {
            format!(
                "manifest '{}' has no [quick] section for --quick",
                self.name
            )
        })?;
        self.presets = q.presets.clone();
        self.clips.truncate(q.clips.max(1));
        self.samples = q.samples.max(1);
        if q.sampler_steps.is_some() {
            self.sampler_steps = q.sampler_steps;
        } else {
            self.sampler_steps = Some(10);
        }
        self.steps = q.presets.iter().map(|&p| (p, q.steps)).collect();
        Ok(self)
    }
}

/// Resolves manifest paths (`${SHARED}/…` or relative to the manifest).
#[derive(Debug, Clone)]
pub struct PathResolver {
    base: PathBuf,
    shared: Option<PathBuf>,
}

impl PathResolver {
    /// A resolver for the manifest at `manifest`.
    pub fn new(manifest: &Path) -> PathResolver {
        let base = manifest
            .parent()
            .map(Path::to_path_buf)
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or_else(|| PathBuf::from("."));
        let shared = std::env::var_os("SINMDM_SHARED")
            .map(PathBuf::from)
            .or_else(|| repo_root(&base).map(|r| r.join("../shared")));
        PathResolver { base, shared }
    }

    /// The folder of the manifest.
    pub fn base(&self) -> &Path {
        &self.base
    }

    /// The path a manifest entry names.
    pub fn resolve(&self, entry: &str) -> Result<PathBuf> {
        if let Some(rest) = entry.strip_prefix("${SHARED}") {
            let shared = self.shared.as_ref().with_context(|| {
                format!("'{entry}': set SINMDM_SHARED (no <repo>/../shared found)")
            })?;
            Ok(shared.join(rest.trim_start_matches(['/', '\\'])))
        } else {
            Ok(self.base.join(entry))
        }
    }
}

/// The nearest folder at or above `start` whose Cargo.toml declares a workspace.
fn repo_root(start: &Path) -> Option<PathBuf> {
    let start = std::fs::canonicalize(start).ok()?;
    start
        .ancestors()
        .find(|d| {
            std::fs::read_to_string(d.join("Cargo.toml")).is_ok_and(|t| t.contains("[workspace]"))
        })
        .map(Path::to_path_buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = r#"
name = "t"
presets = ["tiny", "fast"]
[steps]
fast = 100
[quick]
clips = 1
[[clip]]
name = "a"
path = "${SHARED}/data/a.bvh"
genmm = "anchors/a"
genmm_fps = 30
[[clip]]
name = "b"
path = "b.bvh"
fps = 24
"#;

    #[test]
    fn parses_defaults_quick_and_paths() {
        let m: Manifest = toml::from_str(TEXT).unwrap();
        assert_eq!(m.presets, vec![PresetName::Tiny, PresetName::Fast]);
        assert_eq!((m.samples, m.length.as_str(), m.seed), (10, "2x", 10));
        assert_eq!(m.steps.get(&PresetName::Fast), Some(&100));
        assert_eq!(m.clips[0].fps, 30.0);
        assert_eq!(m.clips[1].fps, 24.0);
        assert_eq!(m.clips[0].trim_start, "auto");
        let q = m.quick().unwrap();
        assert_eq!(q.presets, vec![PresetName::Tiny]);
        assert_eq!(
            (q.clips.len(), q.samples, q.sampler_steps),
            (1, 3, Some(10))
        );
        assert_eq!(q.steps.get(&PresetName::Tiny), Some(&40));
        let r = PathResolver {
            base: PathBuf::from("/m"),
            shared: Some(PathBuf::from("/s")),
        };
        assert_eq!(
            r.resolve("${SHARED}/data/a.bvh").unwrap(),
            PathBuf::from("/s/data/a.bvh")
        );
        assert_eq!(r.resolve("b.bvh").unwrap(), PathBuf::from("/m/b.bvh"));
        let bad = TEXT.replace("fps = 24", "fps = 24\nfrobnicate = 1");
        let err = toml::from_str::<Manifest>(&bad).unwrap_err().to_string();
        assert!(err.contains("frobnicate"), "{err}");
    }

    #[test]
    fn a_time_budget_must_be_positive() {
        let dir = std::env::temp_dir().join(format!("sinmdm-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.toml");
        let with = |line: &str| TEXT.replace("[steps]", &format!("{line}\n[steps]"));
        std::fs::write(&path, with("train_minutes = 9.5")).unwrap();
        assert_eq!(Manifest::read(&path).unwrap().train_minutes, Some(9.5));
        for bad in [
            "train_minutes = 0",
            "train_minutes = -1",
            "train_minutes = nan",
        ] {
            std::fs::write(&path, with(bad)).unwrap();
            let err = format!("{:#}", Manifest::read(&path).unwrap_err());
            assert!(
                err.contains("m.toml: train_minutes must be a positive"),
                "{err}"
            );
        }
        std::fs::write(&path, TEXT).unwrap();
        assert_eq!(Manifest::read(&path).unwrap().train_minutes, None);
        std::fs::remove_dir_all(&dir).ok();
    }
}
