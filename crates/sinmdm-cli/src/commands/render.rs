//! `sinmdm render`: a clip (.bvh, .glb, .gltf) → a stick-figure GIF or PNG contact sheet, with
//! optional clips to compare side by side; and [`write_preview`], the `--preview` GIF that
//! generating commands write next to their output.

use crate::args::{ClipArgs, RenderArgs};
use crate::clip;
use anyhow::{Context, Result, bail};
use sinmdm_motion::Clip;
use sinmdm_motion::gltf_import;
use sinmdm_motion::render::{self, CameraMode, Figure, RenderOptions, View};
use std::path::{Path, PathBuf};

/// Contact-sheet frames when a PNG is asked for without `--frames`.
const DEFAULT_SHEET_FRAMES: usize = 8;

/// Whether a path names a glTF file.
fn is_gltf(path: &Path) -> bool {
    matches!(
        path.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("glb" | "gltf")
    )
}

/// Reads a clip in metres, Y-up: BVH through the usual conversion, glTF as it is.
pub fn load_any(path: &Path, clip_args: &ClipArgs, animation: Option<usize>) -> Result<Clip> {
    if is_gltf(path) {
        let imported = gltf_import::read_file(path, animation)
            .with_context(|| format!("reading {}", path.display()))?;
        for w in &imported.warnings {
            note!("warning: {}: {w}", path.display());
        }
        Ok(imported.clip)
    } else {
        let loaded = clip::load(path, clip_args)?;
        for w in &loaded.warnings {
            note!("warning: {}: {w}", path.display());
        }
        Ok(loaded.clip)
    }
}

/// The view the flags ask for; `None` lets the renderer choose.
fn view_of(args: &RenderArgs, first: &Clip) -> Result<Option<View>> {
    let named =
        match args.view.as_str() {
            "auto" => None,
            s => Some(View::named(s).with_context(|| {
                format!("--view: expected auto, front, side or top, found '{s}'")
            })?),
        };
    for (flag, v) in [("--azimuth", args.azimuth), ("--elevation", args.elevation)] {
        if v.is_some_and(|v| !v.is_finite()) {
            bail!("{flag}: expected a number of degrees");
        }
    }
    if let Some(e) = args.elevation
        && !(-90.0..=90.0).contains(&e)
    {
        bail!("--elevation: expected −90 to 90 degrees, found {e}");
    }
    if args.azimuth.is_none() && args.elevation.is_none() {
        return Ok(named);
    }
    let base = named.unwrap_or_else(|| {
        Figure::new(
            first,
            None,
            sinmdm_motion::contacts::DEFAULT_CONTACT_SPEED_MPS,
        )
        .auto_view()
    });
    Ok(Some(View {
        azimuth_deg: args.azimuth.unwrap_or(base.azimuth_deg),
        elevation_deg: args.elevation.unwrap_or(base.elevation_deg),
    }))
}

/// Runs `sinmdm render`.
pub fn run(args: RenderArgs) -> Result<()> {
    let ext = args
        .output
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let mut clips = vec![load_any(&args.input, &args.clip_args, args.animation)?];
    for c in &args.compare {
        clips.push(load_any(c, &args.clip_args, args.animation)?);
    }
    let camera = match args.camera.as_str() {
        "auto" => CameraMode::Auto,
        "fixed" => CameraMode::Fixed,
        "follow" => CameraMode::Follow,
        s => bail!("--camera: expected auto, fixed or follow, found '{s}'"),
    };
    let opts = RenderOptions {
        view: view_of(&args, &clips[0])?,
        camera,
        width: args.width,
        height: args.height,
        fps: args.fps,
        ..RenderOptions::default()
    };
    let refs: Vec<&Clip> = clips.iter().collect();
    if let Some(dir) = args.output.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let rendering = || format!("rendering {}", args.input.display());
    match ext.as_str() {
        "gif" => {
            if args.frames.is_some() {
                bail!("--frames makes a contact sheet; write it to a .png");
            }
            render::write_gif(&args.output, &refs, &opts).with_context(rendering)?;
        }
        "png" => {
            if args.fps.is_some() {
                bail!("--fps applies to GIF animations, not to a .png contact sheet");
            }
            render::write_sheet(
                &args.output,
                &refs,
                args.frames.unwrap_or(DEFAULT_SHEET_FRAMES),
                &opts,
            )
            .with_context(rendering)?;
        }
        _ => bail!(
            "{}: expected a .gif (animation) or .png (contact sheet) output",
            args.output.display()
        ),
    }
    let size = std::fs::metadata(&args.output)
        .map(|m| m.len())
        .unwrap_or(0);
    note!(
        "wrote {} ({} clip(s), {:.0} KiB)",
        args.output.display(),
        clips.len(),
        size as f64 / 1024.0
    );
    Ok(())
}

/// The preview GIF path next to an output: `out.bvh` → `out.gif`.
pub fn preview_path(output: &Path) -> PathBuf {
    output.with_extension("gif")
}

/// Writes the `--preview` GIF of `clips` (side by side) next to `output`; returns its path.
pub fn write_preview(output: &Path, clips: &[Clip]) -> Result<PathBuf> {
    let path = preview_path(output);
    let refs: Vec<&Clip> = clips.iter().collect();
    render::write_gif(&path, &refs, &RenderOptions::default())
        .with_context(|| format!("writing the preview {}", path.display()))?;
    Ok(path)
}
