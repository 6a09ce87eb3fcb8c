//! Crowds (MODEL.md §5.6): N independent motions from one batch of N noises, placed on a grid.
//!
//! Conventions: the grid has `⌈√N⌉` columns along +x and as many rows as needed along +z,
//! `spacing` metres apart and centred on the origin; member i sits at column `i mod cols`, row
//! `i div cols`. Each member keeps its own motion (decoded from the model's start position); its
//! grid offset is carried separately ([`CrowdMember::offset`]) so writers can place it (glTF: the
//! instance's parent node; BVH: [`CrowdMember::placed`] adds it to the root).

use super::{Progress, Sampling, sample};
use crate::pipeline::{Error, Generator, Result};
use glam::DVec3;
use sinmdm_model::sampler::SampleHooks;
use sinmdm_motion::{Clip, fk};

/// One member of a crowd.
#[derive(Clone, Debug)]
pub struct CrowdMember {
    /// The motion (metres, Y-up, model frame rate).
    pub clip: Clip,
    /// Its place on the grid (metres; y = 0).
    pub offset: DVec3,
}

impl CrowdMember {
    /// The motion with the grid offset added to the root translation.
    pub fn placed(&self) -> Clip {
        let mut clip = self.clip.clone();
        for pose in &mut clip.poses {
            if let Some(root) = pose.translations.first_mut() {
                *root += self.offset;
            }
        }
        clip
    }
}

/// Grid offsets for `count` members, `spacing` metres apart (see the module header).
pub fn grid_offsets(count: usize, spacing: f64) -> Vec<DVec3> {
    let cols = (count as f64).sqrt().ceil().max(1.0) as usize;
    let rows = count.div_ceil(cols);
    let cx = (cols as f64 - 1.0) / 2.0;
    let cz = (rows as f64 - 1.0) / 2.0;
    (0..count)
        .map(|i| {
            let (c, r) = ((i % cols) as f64, (i / cols) as f64);
            DVec3::new((c - cx) * spacing, 0.0, (r - cz) * spacing)
        })
        .collect()
}

/// A spacing that keeps members apart: 1.2 × the rest-pose height of the model's skeleton
/// (its extent along y), at least 0.5 m.
pub fn default_spacing(generator: &Generator) -> f64 {
    let skeleton = &generator.meta().representation.skeleton;
    let world = fk::world_pose(skeleton, &fk::rest_pose(skeleton));
    let lo = world
        .positions
        .iter()
        .map(|p| p.y)
        .fold(f64::INFINITY, f64::min);
    let hi = world
        .positions
        .iter()
        .map(|p| p.y)
        .fold(f64::NEG_INFINITY, f64::max);
    let h = if hi > lo { hi - lo } else { 0.0 };
    (1.2 * h).max(0.5)
}

/// Samples `sampling.count` independent motions of `frames` frames and places them on a grid.
pub fn crowd(
    generator: &Generator,
    frames: usize,
    spacing: f64,
    sampling: &Sampling,
    progress: Progress,
) -> Result<Vec<CrowdMember>> {
    if !(spacing.is_finite() && spacing >= 0.0) {
        return Err(Error::Invalid(format!(
            "crowd: the spacing must be a non-negative number of metres, found {spacing}"
        )));
    }
    if sampling.count == 0 {
        return Err(Error::Invalid(
            "crowd: the crowd needs at least one member".into(),
        ));
    }
    let features = sample(
        generator,
        frames,
        sampling,
        SampleHooks::default(),
        progress,
    )?;
    let offsets = grid_offsets(features.len(), spacing);
    features
        .iter()
        .zip(offsets)
        .map(|(f, offset)| {
            Ok(CrowdMember {
                clip: generator.decode(f)?,
                offset,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_is_centred_and_spaced() {
        let g = grid_offsets(5, 2.0);
        // 3 columns, 2 rows, centred: x ∈ {−2, 0, 2}, z ∈ {−1, 1}.
        assert_eq!(g[0], DVec3::new(-2.0, 0.0, -1.0));
        assert_eq!(g[2], DVec3::new(2.0, 0.0, -1.0));
        assert_eq!(g[4], DVec3::new(0.0, 0.0, 1.0));
        assert_eq!(grid_offsets(1, 3.0), vec![DVec3::ZERO]);
        for i in 0..g.len() {
            for j in 0..i {
                assert!((g[i] - g[j]).length() >= 2.0 - 1e-12);
            }
        }
    }
}
