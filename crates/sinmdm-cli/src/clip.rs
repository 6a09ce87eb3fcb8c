//! Reading a clip the way every command does: parse, report warnings, convert to metres/Y-up.

use crate::args::ClipArgs;
use anyhow::{Context, Result, bail};
use sinmdm_motion::bvh::{self, ReadOptions};
use sinmdm_motion::units::{self, Conversion, ConvertOptions, TrimStart, UpAxis};
use sinmdm_motion::{Clip, Motion, TranslationMode};
use std::path::Path;

/// A parsed clip in both forms.
pub struct LoadedClip {
    /// The file form (kept as the template for writing BVH back).
    pub motion: Motion,
    /// Metres, Y-up.
    pub clip: Clip,
    /// How the file form maps to the working form.
    pub conversion: Conversion,
    /// Everything the reader and the conversion warned about.
    pub warnings: Vec<String>,
}

impl ClipArgs {
    /// The conversion options these arguments ask for.
    pub fn convert_options(&self) -> Result<ConvertOptions> {
        let up_axis = match self.up_axis.as_str() {
            "auto" => None,
            s => Some(UpAxis::parse(s).with_context(|| {
                format!("--up-axis: expected x, y, z, -x, -y, -z or auto, found '{s}'")
            })?),
        };
        let trim_start = match self.trim_start.as_str() {
            "auto" => TrimStart::Auto,
            "none" | "0" => TrimStart::None,
            s => TrimStart::Frames(s.parse().with_context(|| {
                format!("--trim-start: expected auto, none or a number of frames, found '{s}'")
            })?),
        };
        let translation_mode = match self.joint_translation.as_str() {
            "auto" => None,
            "absolute" => Some(TranslationMode::Absolute),
            "delta" => Some(TranslationMode::Delta),
            s => bail!("--joint-translation: expected auto, absolute or delta, found '{s}'"),
        };
        if let Some(u) = self.unit_scale
            && !(u.is_finite() && u > 0.0)
        {
            bail!("--unit-scale: expected a positive number of metres per file unit, found {u}");
        }
        Ok(ConvertOptions {
            unit_scale: self.unit_scale,
            up_axis,
            translation_mode,
            trim_start,
        })
    }
}

/// Reads and converts a BVH file.
pub fn load(path: &Path, args: &ClipArgs) -> Result<LoadedClip> {
    let (motion, read_warnings) = bvh::read_file(
        path,
        &ReadOptions {
            strict: args.strict,
        },
    )?;
    let (clip, conversion, conv_warnings) = units::to_clip(&motion, &args.convert_options()?)
        .with_context(|| format!("converting {}", path.display()))?;
    let warnings = read_warnings
        .iter()
        .map(|w| w.to_string())
        .chain(conv_warnings.iter().map(|w| w.to_string()))
        .collect();
    Ok(LoadedClip {
        motion,
        clip,
        conversion,
        warnings,
    })
}
