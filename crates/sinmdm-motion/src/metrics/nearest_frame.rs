//! Nearest-frame distance (`METRICS.md` §14): `NF = mean_t min_k ‖s_t − g_k‖₂`, how far each
//! sample pose is from the closest GT pose. Lower is more faithful; invented poses raise it.
//!
//! Conventions: the same per-frame cost as every other metric ([`super::frame_cost`]); the
//! source is the sample, the target the GT.

use super::{CostMatrix, Features, Result};

/// Nearest-frame distance of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct NearestFrame {
    /// The mean over sample frames.
    pub mean: f64,
    /// Per sample frame: the distance to its nearest GT frame.
    pub per_frame: Vec<f64>,
}

/// Nearest-frame distance of `sample` to `gt`.
pub fn nearest_frame(sample: &Features, gt: &Features) -> Result<NearestFrame> {
    Ok(nearest_frame_from_costs(&CostMatrix::new(sample, gt)?))
}

/// Nearest-frame distance from a sample→GT cost matrix.
pub fn nearest_frame_from_costs(sample_to_gt: &CostMatrix) -> NearestFrame {
    let per_frame: Vec<f64> = (0..sample_to_gt.src_len())
        .map(|t| {
            sample_to_gt
                .row(t)
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let mean = per_frame.iter().sum::<f64>() / per_frame.len() as f64;
    NearestFrame { mean, per_frame }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_the_closest_pose() {
        let gt = Features::new(vec![0.0, 0.0, 3.0, 4.0], 2, 2).unwrap();
        let s = Features::new(vec![3.0, 4.0, 0.0, 1.0, 6.0, 8.0], 3, 2).unwrap();
        let nf = nearest_frame(&s, &gt).unwrap();
        assert_eq!(nf.per_frame, vec![0.0, 1.0, 5.0]);
        assert_eq!(nf.mean, 2.0);
        // Time order does not matter: a reversed sample has the same NF.
        assert_eq!(nearest_frame(&s.reversed(), &gt).unwrap().mean, 2.0);
    }
}
