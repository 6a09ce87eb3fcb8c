//! Single-motion evaluation metrics (`METRICS.md`): the GANimator/SinMDM benchmark metrics
//! (coverage, global and local diversity, inter and intra diversity, smoothness, harmonic mean)
//! and the project's fidelity metrics that stillness, blur and noise cannot pass (nearest-frame
//! distance, scaled coverage, periodicity, range ratio, jitter ratio, contact validity, foot
//! skate).
//!
//! Conventions:
//! * A motion is a [`Features`] matrix `[frames, dim]`, row-major `f32`, one row per frame. For
//!   the benchmark it is the training representation minus its last 6 (root/pad) channels.
//! * The per-frame cost is `c(t, m) = ‖a_t − b_m‖₂` (not squared, not divided by D), computed
//!   like the reference: f32 frame differences, rounded to f32, accumulated in f64.
//! * Everything else is f64 CPU code; samples are processed in parallel with rayon.
//! * Too-short inputs are errors ([`MetricsError`]), never NaN.
//! * Window ranges are half-open exactly as in the reference: coverage evaluates GT windows
//!   `0 … M−31`, local diversity sample windows `0 … L−16`.

mod contact_validity;
mod cost;
mod coverage;
mod features;
mod fidelity;
mod foot_skate;
mod global_diversity;
mod harmonic_mean;
mod inter_diversity;
mod intra_diversity;
mod jitter;
mod local_diversity;
mod nearest_frame;
mod periodicity;
mod positions;
mod range_ratio;
mod report;
mod scaled_coverage;
mod smoothness;
#[cfg(test)]
mod tests_support;

pub use contact_validity::contact_invalid_fraction;
pub use cost::{CostMatrix, DiagonalPrefixSums, frame_cost};
pub use coverage::{
    COVERAGE_THRESHOLD, COVERAGE_WINDOW, Coverage, coverage, coverage_from_costs,
    coverage_with_threshold, covered_fraction,
};
pub use features::Features;
pub use fidelity::{FidelityCheck, FidelityThresholds, FidelityVerdict};
pub use foot_skate::{CONTACT_LABEL_THRESHOLD, FootSkate, foot_skate};
pub use global_diversity::{
    GLOBAL_MIN_SEGMENT, GlobalDiversity, MatchedSegment, global_diversity,
    global_diversity_from_prefix,
};
pub use harmonic_mean::{
    Direction, HarmonicMeanColumn, HarmonicMeanTable, harmonic_means, percentile_linear,
};
pub use inter_diversity::inter_diversity;
pub use intra_diversity::{
    INTRA_WINDOW, IntraDiversity, IntraOffsets, intra_diversity, intra_diversity_seeded,
};
pub use jitter::{JitterRatio, jitter_ratio};
pub use local_diversity::{
    LOCAL_WINDOW, LocalDiversity, local_diversity, local_diversity_from_costs,
};
pub use nearest_frame::{NearestFrame, nearest_frame, nearest_frame_from_costs};
pub use periodicity::{Periodicity, PeriodicityReference, autocorrelation, periodicity};
pub use positions::JointPositions;
pub use range_ratio::{RangeRatio, range_ratio};
pub use report::{EvalOptions, EvalReport, MetricSummary, evaluate, metric_names};
pub use scaled_coverage::{
    DEFAULT_SCALE_Q, FIXED_TAU, GtSelfScale, ScaledCoverage, gt_self_scale, scaled_coverage,
    scaled_coverage_from_window_costs,
};
pub use smoothness::{SmoothnessError, joint_acceleration, smoothness_error};

/// Why a metric could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// A motion has too few frames for the metric (the reference would return NaN or ∞).
    #[error("{what} has {frames} frames, the metric needs at least {needed}")]
    TooShort {
        /// Which input: "GT", "sample", "positions", ….
        what: &'static str,
        /// Its number of frames.
        frames: usize,
        /// The minimum number of frames.
        needed: usize,
    },
    /// Two motions have a different number of channels (or joints).
    #[error("{what}: expected {expected} channels, found {found}")]
    DimMismatch {
        /// What was compared.
        what: &'static str,
        /// The reference's channel count.
        expected: usize,
        /// The offending channel count.
        found: usize,
    },
    /// A flat buffer does not have the length its shape implies, or lengths must agree.
    #[error("{what}: expected {expected} values, found {found}")]
    LengthMismatch {
        /// What was checked.
        what: &'static str,
        /// The expected length.
        expected: usize,
        /// The actual length.
        found: usize,
    },
    /// An input that must not be empty is empty (no samples, zero channels, …).
    #[error("{what} is empty")]
    Empty {
        /// What is empty.
        what: &'static str,
    },
    /// An input contains NaN or ±∞.
    #[error("{what} contains a non-finite value")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// The sample cannot be tessellated into segments of `min_segment ..= gt_frames` frames, so
    /// the global-diversity DP has no finite solution.
    #[error(
        "a {frames}-frame sample cannot be split into segments of {min_segment}..={gt_frames} frames"
    )]
    NoTessellation {
        /// The sample length L.
        frames: usize,
        /// The GT length M (the longest matchable segment).
        gt_frames: usize,
        /// The shortest segment (tmin).
        min_segment: usize,
    },
    /// A window offset does not fit in the motion.
    #[error("window [{offset}, {offset}+{window}) does not fit in {frames} frames")]
    OffsetOutOfRange {
        /// The window start.
        offset: usize,
        /// The window length.
        window: usize,
        /// The motion length.
        frames: usize,
    },
    /// A channel or joint index is out of range.
    #[error("{what} index {index} out of range (< {len} required)")]
    IndexOutOfRange {
        /// "channel" or "joint".
        what: &'static str,
        /// The offending index.
        index: usize,
        /// The number of channels or joints.
        len: usize,
    },
    /// The data make a metric undefined (e.g. a GT with no motion at all).
    #[error("metric undefined: {0}")]
    Degenerate(String),
    /// An option has an invalid value.
    #[error("invalid option: {0}")]
    InvalidOption(String),
}

/// Result alias for the metrics.
pub type Result<T> = std::result::Result<T, MetricsError>;

/// Population mean and standard deviation (ddof 0), as the reference aggregates; `(0, 0)` for an
/// empty slice.
pub(crate) fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Median with the two middle values averaged for an even count; `None` for an empty slice.
pub(crate) fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}
