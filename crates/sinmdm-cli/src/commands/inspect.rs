//! `sinmdm inspect`: what a clip holds and how sinmdm reads it.

use crate::args::InspectArgs;
use crate::clip;
use anyhow::Result;
use serde::Serialize;
use sinmdm_motion::{bvh, contacts, units};
use std::io::Write;

#[derive(Serialize)]
struct JointInfo {
    name: String,
    parent: Option<String>,
    offset: [f64; 3],
    channels: Vec<&'static str>,
    end_sites: usize,
}

#[derive(Serialize)]
struct Report {
    file: String,
    joints: usize,
    end_sites: usize,
    channels: usize,
    frames: usize,
    frame_time: f64,
    fps: f64,
    nominal_fps: Option<u32>,
    duration_s: f64,
    unit_scale_m_per_unit: f64,
    unit_scale_assumed: bool,
    up_axis: String,
    translation_mode: String,
    trimmed_start_frames: usize,
    height_m: f64,
    contact_joints: Vec<String>,
    warnings: Vec<String>,
    skeleton: Vec<JointInfo>,
}

/// Runs `sinmdm inspect`.
pub fn run(args: InspectArgs) -> Result<()> {
    if let Some(out) = &args.fk_json {
        return super::fk_json::write(&args.clip, &args.clip_args, out);
    }
    let loaded = clip::load(&args.clip, &args.clip_args)?;
    let skel = &loaded.motion.skeleton;
    let contact_idx = if args.contact_joints.is_empty() {
        contacts::default_contact_joints(&loaded.clip)
    } else {
        contacts::contact_joints_by_name(skel, &args.contact_joints)?
    };
    let ft = loaded.motion.frame_time;
    let report = Report {
        file: args.clip.display().to_string(),
        joints: skel.len(),
        end_sites: skel.joints().iter().map(|j| j.end_sites.len()).sum(),
        channels: skel.channel_count(),
        frames: loaded.motion.frame_count(),
        frame_time: ft,
        fps: 1.0 / ft,
        nominal_fps: bvh::nominal_fps(ft),
        duration_s: loaded.motion.frame_count() as f64 * ft,
        unit_scale_m_per_unit: loaded.conversion.unit_scale,
        unit_scale_assumed: loaded.conversion.unit_scale_assumed,
        up_axis: format!("{:?}", loaded.conversion.up_axis),
        translation_mode: format!("{:?}", loaded.conversion.translation_mode),
        trimmed_start_frames: loaded.conversion.trimmed_frames,
        height_m: units::skeleton_height(&loaded.clip.skeleton),
        contact_joints: contact_idx
            .iter()
            .map(|&j| skel.joint(j).name.clone())
            .collect(),
        warnings: loaded.warnings.clone(),
        skeleton: skel
            .joints()
            .iter()
            .map(|j| JointInfo {
                name: j.name.clone(),
                parent: j.parent.map(|p| skel.joint(p).name.clone()),
                offset: j.offset.to_array(),
                channels: j.channels.iter().map(|c| c.bvh_name()).collect(),
                end_sites: j.end_sites.len(),
            })
            .collect(),
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(out, "file:         {}", report.file)?;
    writeln!(
        out,
        "skeleton:     {} joints, {} End Sites, {} channels",
        report.joints, report.end_sites, report.channels
    )?;
    writeln!(
        out,
        "frames:       {} at {:.8} s ({:.3} fps{}), {:.2} s",
        report.frames,
        report.frame_time,
        report.fps,
        report
            .nominal_fps
            .map(|n| format!(", nominal {n}"))
            .unwrap_or_default(),
        report.duration_s
    )?;
    writeln!(
        out,
        "units:        {} m per file unit{}",
        report.unit_scale_m_per_unit,
        if report.unit_scale_assumed {
            " (assumed; pass --unit-scale to set it)"
        } else {
            ""
        }
    )?;
    writeln!(out, "up axis:      {}", report.up_axis)?;
    writeln!(out, "translations: {}", report.translation_mode)?;
    writeln!(
        out,
        "trim start:   {} frame(s)",
        report.trimmed_start_frames
    )?;
    writeln!(out, "height:       {:.3} m", report.height_m)?;
    writeln!(
        out,
        "contacts:     {}",
        if report.contact_joints.is_empty() {
            "(none detected)".to_string()
        } else {
            report.contact_joints.join(", ")
        }
    )?;
    for w in &report.warnings {
        writeln!(out, "warning:      {w}")?;
    }
    writeln!(out, "joints:")?;
    for (i, j) in report.skeleton.iter().enumerate() {
        let depth = {
            let mut d = 0;
            let mut p = skel.joint(i).parent;
            while let Some(q) = p {
                d += 1;
                p = skel.joint(q).parent;
            }
            d
        };
        writeln!(
            out,
            "  {:indent$}{} [{}]{}",
            "",
            j.name,
            j.channels.join(" "),
            if j.end_sites > 0 { " + End Site" } else { "" },
            indent = depth * 2
        )?;
    }
    Ok(())
}
