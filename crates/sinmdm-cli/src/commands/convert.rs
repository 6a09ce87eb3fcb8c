//! `sinmdm convert`: BVH → BVH (resampled, re-oriented, rescaled) or BVH → glTF.

use crate::args::{ConvertArgs, Format};
use crate::clip;
use anyhow::{Context, Result, bail};
use sinmdm_motion::gltf::{self, ExportClip, ExportOptions};
use sinmdm_motion::{bvh, resample, units};
use std::path::Path;

/// The output format: the flag, else the extension.
pub fn output_format(path: &Path, flag: Option<Format>) -> Result<Format> {
    if let Some(f) = flag {
        return Ok(f);
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("bvh") => Ok(Format::Bvh),
        Some("glb") => Ok(Format::Glb),
        Some("gltf") => Ok(Format::Gltf),
        _ => bail!(
            "{}: cannot tell the output format from the extension; use .bvh, .glb or .gltf, or pass --format",
            path.display()
        ),
    }
}

/// Parses `--fps`: `native` or a positive number.
pub fn parse_fps(s: &str) -> Result<Option<f64>> {
    if s == "native" {
        return Ok(None);
    }
    let v: f64 = s
        .parse()
        .with_context(|| format!("--fps: expected a number or 'native', found '{s}'"))?;
    if !(v.is_finite() && v > 0.0) {
        bail!("--fps: expected a positive frame rate, found {v}");
    }
    Ok(Some(v))
}

/// Runs `sinmdm convert`.
pub fn run(args: ConvertArgs) -> Result<()> {
    let format = output_format(&args.output, args.format)?;
    let loaded = clip::load(&args.input, &args.clip_args)?;
    for w in &loaded.warnings {
        note!("warning: {w}");
    }
    let mut clip = loaded.clip;
    if let Some(fps) = parse_fps(&args.fps)? {
        let (resampled, report) = resample::resample(&clip, fps)?;
        note!(
            "resampled {} frames at {} fps to {} frames at {} fps ({:?})",
            report.source_frames,
            report.source_fps,
            report.target_frames,
            report.target_fps,
            report.method
        );
        clip = resampled;
    }
    match format {
        Format::Bvh => {
            let mut conversion = loaded.conversion.clone();
            if args.output_metres {
                conversion.unit_scale = 1.0;
                conversion.up_axis = units::UpAxis::Y;
            }
            let motion = units::to_motion(&clip, &loaded.motion, &conversion)?;
            bvh::write_file(&motion, &args.output)?;
        }
        Format::Glb | Format::Gltf => {
            let clips = [ExportClip {
                clip: &clip,
                name: "clip".into(),
                root_offset: Default::default(),
            }];
            let opts = ExportOptions {
                mesh: !args.no_mesh,
                ..ExportOptions::default()
            };
            if format == Format::Glb {
                gltf::write_glb(&args.output, &clips, &opts)
            } else {
                gltf::write_gltf(&args.output, &clips, &opts)
            }
            .with_context(|| format!("converting {}", args.input.display()))?;
        }
    }
    note!(
        "wrote {} ({} frames at {:.3} fps)",
        args.output.display(),
        clip.frame_count(),
        clip.fps()
    );
    Ok(())
}
