//! `sinmdm crowd`: N different motions from one batch, placed on a grid (MODEL.md §5.6): one glTF
//! scene with one skeleton instance per member (driven by one animation), or with `--format bvh`
//! a folder `OUT/` of `OUT_00.bvh …` whose roots carry the grid offsets.

use crate::args::{CrowdArgs, Format};
use crate::commands::reference::{open, progress_bar, report};
use anyhow::{Context, Result, bail};
use sinmdm::apps::Sampling;
use sinmdm::apps::crowd::{crowd, default_spacing};
use sinmdm::motion::bvh;
use sinmdm::motion::gltf::{self, Arrangement, ExportClip, ExportOptions};
use std::time::Instant;

/// Runs `sinmdm crowd`.
pub fn run(args: CrowdArgs) -> Result<()> {
    if args.count == 0 {
        bail!("--count: expected at least 1");
    }
    if let Some(s) = args.spacing
        && !(s.is_finite() && s >= 0.0)
    {
        bail!("--spacing: expected a non-negative number of metres, found {s}");
    }
    // A folder has no extension: default to BVH there rather than failing.
    let mut sample = args.sample.clone();
    if sample.format.is_none() && args.output.extension().is_none() {
        sample.format = Some(Format::Bvh);
    }
    let session = open(&args.model, &args.output, &sample)?;
    let generator = &session.generator;
    let fps = generator.fps();
    let frames = match (args.seconds, args.frames) {
        (Some(s), _) => {
            if !(s.is_finite() && s > 0.0) {
                bail!("--seconds: expected a positive duration, found {s}");
            }
            (s * fps).floor() as usize
        }
        (None, Some(f)) => f,
        (None, None) => generator.meta().frames,
    };
    if frames == 0 {
        bail!("the requested length is 0 frames at {fps} fps");
    }
    let spacing = args.spacing.unwrap_or_else(|| default_spacing(generator));
    let sampling = Sampling {
        count: args.count,
        ..session.sampling
    };
    let bar = progress_bar();
    let started = Instant::now();
    let members = crowd(generator, frames, spacing, &sampling, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let names: Vec<String> = (0..members.len())
        .map(|i| format!("member_{i:02}"))
        .collect();
    let paths = match session.format {
        Format::Bvh => {
            std::fs::create_dir_all(&args.output)
                .with_context(|| format!("creating the folder {}", args.output.display()))?;
            let stem = args
                .output
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "crowd".into());
            let mut paths = Vec::with_capacity(members.len());
            for (i, m) in members.iter().enumerate() {
                let path = args.output.join(format!("{stem}_{i:02}.bvh"));
                bvh::write_file(&generator.to_motion(&m.placed())?, &path)?;
                paths.push(path);
            }
            paths
        }
        Format::Glb | Format::Gltf => {
            if let Some(dir) = args.output.parent()
                && !dir.as_os_str().is_empty()
            {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let export: Vec<ExportClip> = members
                .iter()
                .zip(&names)
                .map(|(m, n)| ExportClip {
                    clip: &m.clip,
                    name: n.clone(),
                    root_offset: m.offset,
                })
                .collect();
            let opts = ExportOptions {
                arrangement: Arrangement::Crowd,
                ..ExportOptions::default()
            };
            if session.format == Format::Glb {
                gltf::write_glb(&args.output, &export, &opts)?;
            } else {
                gltf::write_gltf(&args.output, &export, &opts)?;
            }
            vec![args.output.clone()]
        }
    };
    let clips: Vec<_> = members.iter().map(|m| m.clip.clone()).collect();
    let offsets: Vec<[f64; 3]> = members.iter().map(|m| m.offset.to_array()).collect();
    report(
        &session,
        "crowd",
        &args.model,
        &clips,
        &args.output,
        &paths,
        serde_json::json!({
            "spacing_m": spacing,
            "offsets_m": offsets,
            "members": names,
        }),
        seconds,
    )?;
    Ok(())
}
