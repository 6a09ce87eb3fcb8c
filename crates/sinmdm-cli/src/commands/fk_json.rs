//! `sinmdm inspect FILE --fk-json OUT.json`: our forward kinematics of every frame of a file,
//! for checking other programs' importers against (scripts/clients/).
//!
//! Space: a BVH file is evaluated as written — file units, file axes, every frame (no trim),
//! non-root position channels read as the file's translation mode — because that is what
//! Blender (imported with identity axes, scale 1) and three.js's BVHLoader show. A glTF file is
//! metres, Y-up. `height` is the body height in the same units (the tolerance scale).
//! Positions are `[frame][joint][xyz]`; End Sites follow in joint order in `end_site_positions`.

use crate::args::ClipArgs;
use crate::clip;
use anyhow::{Context, Result};
use serde::Serialize;
use sinmdm_motion::{Clip, Pose, fk, gltf_import, units};
use std::path::Path;

#[derive(Serialize)]
struct FkDump {
    file: String,
    format: &'static str,
    space: &'static str,
    frames: usize,
    frame_time: f64,
    fps: f64,
    height: f64,
    joints: Vec<String>,
    parents: Vec<Option<usize>>,
    /// Joint index of each End Site.
    end_site_joints: Vec<usize>,
    positions: Vec<Vec<[f64; 3]>>,
    end_site_positions: Vec<Vec<[f64; 3]>>,
}

fn dump(
    file: &Path,
    format: &'static str,
    space: &'static str,
    clip: &Clip,
    height: f64,
) -> FkDump {
    let skel = &clip.skeleton;
    let (mut positions, mut ends) = (vec![], vec![]);
    for pose in &clip.poses {
        let w = fk::world_pose(skel, pose);
        positions.push(w.positions.iter().map(|p| p.to_array()).collect());
        ends.push(
            fk::end_site_positions(skel, &w)
                .iter()
                .map(|p| p.to_array())
                .collect(),
        );
    }
    FkDump {
        file: file.display().to_string(),
        format,
        space,
        frames: clip.frame_count(),
        frame_time: clip.frame_time,
        fps: 1.0 / clip.frame_time,
        height,
        joints: skel.joints().iter().map(|j| j.name.clone()).collect(),
        parents: skel.joints().iter().map(|j| j.parent).collect(),
        end_site_joints: skel
            .joints()
            .iter()
            .enumerate()
            .flat_map(|(i, j)| std::iter::repeat_n(i, j.end_sites.len()))
            .collect(),
        positions,
        end_site_positions: ends,
    }
}

/// Writes the FK JSON of `file` (BVH or glTF) to `out`.
pub fn write(file: &Path, clip_args: &ClipArgs, out: &Path) -> Result<()> {
    let is_gltf = matches!(
        file.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("glb" | "gltf")
    );
    let d = if is_gltf {
        let imported = gltf_import::read_file(file, None)?;
        let h = units::skeleton_height(&imported.clip.skeleton);
        dump(file, "gltf", "metres_y_up", &imported.clip, h)
    } else {
        // The conversion tells the file's translation mode and height; FK runs on the raw rows.
        let loaded = clip::load(file, clip_args)?;
        let m = &loaded.motion;
        let mode = loaded.conversion.translation_mode;
        let poses: Vec<Pose> = (0..m.frame_count())
            .map(|f| units::local_pose(&m.skeleton, m.frames.row(f), mode))
            .collect();
        let raw = Clip {
            skeleton: m.skeleton.clone(),
            poses,
            frame_time: m.frame_time,
        };
        dump(
            file,
            "bvh",
            "file",
            &raw,
            loaded.conversion.height_file_units,
        )
    };
    let text = serde_json::to_string(&d)?;
    std::fs::write(out, text + "\n").with_context(|| format!("writing {}", out.display()))?;
    note!(
        "wrote {}: FK of {} frames × {} joints ({} space)",
        out.display(),
        d.frames,
        d.joints.len(),
        d.space
    );
    Ok(())
}
