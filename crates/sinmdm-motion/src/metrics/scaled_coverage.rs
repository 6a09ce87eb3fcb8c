//! Scaled coverage (`METRICS.md` §14): coverage (§3) with a threshold that does not saturate on
//! short clips, either the fixed `τ = 0.5` or `τ = q · median` of the GT's own
//! window-to-nearest-other-window cost.
//!
//! Conventions:
//! * The GT self scale: for every coverage window `i ∈ [0, M − 30)` of the GT, the per-frame
//!   cost of the nearest GT window `k ∈ [0, M − 30]` that does **not overlap** it
//!   (`|k − i| ≥ 30`); the median over the windows that have such a partner. It measures how
//!   much the GT's own repetitions (e.g. gait cycles) differ from each other. It needs M ≥ 60.
//! * `q = DEFAULT_SCALE_Q = 0.5`: a sample window must be at least twice as close to a GT window
//!   as the GT's own repetitions are to each other, so only near-verbatim reproduction counts;
//!   re-cut GT passes, a static pose, blur or noise do not.
//! * A window is covered when its cost is `< τ`, as in coverage.

use super::coverage::window_costs;
use super::{
    COVERAGE_WINDOW, CostMatrix, Features, MetricsError, Result, covered_fraction, median,
};

/// The fixed threshold of the "coverage (0.5)" column.
pub const FIXED_TAU: f64 = 0.5;

/// The default fraction `q` of the GT self scale used as threshold.
pub const DEFAULT_SCALE_Q: f64 = 0.5;

/// The GT's own window-to-nearest-non-overlapping-window costs.
#[derive(Debug, Clone, PartialEq)]
pub struct GtSelfScale {
    /// Per GT window `i ∈ [0, M − 30)`: the per-frame cost of its nearest non-overlapping GT
    /// window, `None` when no window is at least 30 frames away.
    pub window_costs: Vec<Option<f64>>,
    /// The median of the defined window costs.
    pub median: f64,
}

/// Scaled coverage of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaledCoverage {
    /// Coverage fraction at the fixed threshold [`FIXED_TAU`].
    pub fixed_fraction: f64,
    /// Coverage fraction at `tau = q · median`.
    pub fraction: f64,
    /// The scaled threshold.
    pub tau: f64,
    /// The fraction q.
    pub q: f64,
}

impl ScaledCoverage {
    /// Scaled coverage in percent.
    pub fn percent(&self) -> f64 {
        100.0 * self.fraction
    }

    /// Fixed-threshold coverage in percent.
    pub fn fixed_percent(&self) -> f64 {
        100.0 * self.fixed_fraction
    }
}

/// The GT self scale; errors when the GT is shorter than 60 frames or repeats itself exactly
/// (median 0, so no threshold can be derived).
pub fn gt_self_scale(gt: &Features) -> Result<GtSelfScale> {
    let m = gt.frames();
    let w = COVERAGE_WINDOW;
    if m < 2 * w {
        return Err(MetricsError::TooShort {
            what: "GT",
            frames: m,
            needed: 2 * w,
        });
    }
    let costs = CostMatrix::new(gt, gt)?;
    let starts = m - w; // candidate partner starts 0 ..= m − w
    let mut acc = vec![0.0f64; starts + 1];
    let window_costs: Vec<Option<f64>> = (0..m - w)
        .map(|i| {
            acc.iter_mut().for_each(|a| *a = 0.0);
            for t in 0..w {
                let row = costs.row(i + t);
                for (k, a) in acc.iter_mut().enumerate() {
                    *a += row[k + t];
                }
            }
            acc.iter()
                .enumerate()
                .filter(|&(k, _)| k + w <= i || k >= i + w)
                .map(|(_, &a)| a / w as f64)
                .reduce(f64::min)
        })
        .collect();
    let defined: Vec<f64> = window_costs.iter().flatten().copied().collect();
    let median = median(&defined).unwrap_or(0.0);
    if median <= 0.0 {
        return Err(MetricsError::Degenerate(
            "the GT repeats itself exactly; its self scale is 0".into(),
        ));
    }
    Ok(GtSelfScale {
        window_costs,
        median,
    })
}

/// Scaled coverage of `sample` with `τ = q · median(GT self scale)`.
pub fn scaled_coverage(gt: &Features, sample: &Features, q: f64) -> Result<ScaledCoverage> {
    let scale = gt_self_scale(gt)?;
    let costs = window_costs(&CostMatrix::new(gt, sample)?)?;
    scaled_coverage_from_window_costs(&costs, &scale, q)
}

/// Scaled coverage from the coverage window costs of a sample (see [`super::Coverage`]).
pub fn scaled_coverage_from_window_costs(
    window_costs: &[f64],
    scale: &GtSelfScale,
    q: f64,
) -> Result<ScaledCoverage> {
    if !(q > 0.0 && q.is_finite()) {
        return Err(MetricsError::InvalidOption(format!(
            "scaled coverage q must be > 0, got {q}"
        )));
    }
    let tau = q * scale.median;
    Ok(ScaledCoverage {
        fixed_fraction: covered_fraction(window_costs, FIXED_TAU),
        fraction: covered_fraction(window_costs, tau),
        tau,
        q,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests_support::gait_like;

    #[test]
    fn self_scale_excludes_overlapping_windows() {
        let gt = gait_like(90, 8, 3);
        let scale = gt_self_scale(&gt).unwrap();
        assert_eq!(scale.window_costs.len(), 60);
        // Window 30 has partners 0 and 60; window 1 has partners 31 ..= 60.
        assert!(scale.window_costs.iter().all(Option::is_some));
        let costs = CostMatrix::new(&gt, &gt).unwrap();
        let expect = (31..=60)
            .map(|k| costs.window_cost_direct(1, k, 30) / 30.0)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(scale.window_costs[1], Some(expect));
        assert!(scale.median > 0.0);
        // The GT covers itself completely at any positive threshold.
        let sc = scaled_coverage(&gt, &gt, DEFAULT_SCALE_Q).unwrap();
        assert_eq!((sc.percent(), sc.fixed_percent()), (100.0, 100.0));
        assert!(matches!(
            gt_self_scale(&gt.frame_range(0..59).unwrap()),
            Err(MetricsError::TooShort { needed: 60, .. })
        ));
        // An exactly 30-periodic GT has no scale.
        let cycle = gt.frame_range(0..30).unwrap();
        assert!(matches!(
            gt_self_scale(&Features::concat(&[&cycle, &cycle, &cycle]).unwrap()),
            Err(MetricsError::Degenerate(_))
        ));
    }
}
