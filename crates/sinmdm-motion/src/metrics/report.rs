//! [`EvalReport`] and [`evaluate`]: every feature-based metric of a sample set against its GT,
//! summarized per metric as mean, population std and the per-sample values (`METRICS.md` §10).
//!
//! Conventions:
//! * JSON shape: `{"coverage": {"mean", "std", "per_sample": [...]}, "global_diversity": …, …,
//!   "info": {…}, "notes": [...]}`, metrics in insertion order (see [`metric_names`]), then
//!   `info` (scalars: lengths, thresholds, normalizers) and `notes` (metrics left out and why).
//! * Coverage and scaled coverage are in percent; std is ddof 0 as in the reference.
//! * The FK-based metrics (smoothness, foot skate) need joint positions; the caller computes
//!   them and adds them with [`EvalReport::insert`].
//! * The fidelity metrics that a GT cannot support (e.g. scaled coverage needs M ≥ 60) are
//!   left out with a note instead of failing the whole evaluation; the paper metrics are
//!   errors when the inputs are too short.

use std::fmt::Write as _;

use rayon::prelude::*;
use serde::ser::{Serialize, SerializeMap, Serializer};

use super::coverage::window_costs;
use super::jitter::{gt_energy_stats, jitter_ratio_with};
use super::scaled_coverage::scaled_coverage_from_window_costs;
use super::{
    COVERAGE_THRESHOLD, COVERAGE_WINDOW, CostMatrix, DEFAULT_SCALE_Q, FIXED_TAU, Features,
    GtSelfScale, IntraOffsets, MetricsError, PeriodicityReference, Result,
    contact_invalid_fraction, covered_fraction, global_diversity::global_diversity_from_prefix,
    gt_self_scale, inter_diversity, intra_diversity, local_diversity_from_costs, mean_std,
    nearest_frame_from_costs, range_ratio,
};

/// The report keys of the metrics.
pub mod metric_names {
    /// Coverage at threshold 2.0, percent (higher: more of the GT reproduced).
    pub const COVERAGE: &str = "coverage";
    /// Global diversity, per-frame tessellation cost (higher: less copying).
    pub const GLOBAL_DIVERSITY: &str = "global_diversity";
    /// Local diversity, per-frame 15-frame window cost (higher: less copying).
    pub const LOCAL_DIVERSITY: &str = "local_diversity";
    /// Inter diversity between consecutive samples.
    pub const INTER_DIVERSITY: &str = "inter_diversity";
    /// Intra diversity of the samples.
    pub const INTRA_DIVERSITY: &str = "intra_diversity";
    /// Intra diversity of the GT (with each sample's GT offsets).
    pub const GT_INTRA_DIVERSITY: &str = "gt_intra_diversity";
    /// |intra − gt_intra|, the paper's "Intra Div. Diff." (lower is better).
    pub const INTRA_DIVERSITY_DIFF: &str = "intra_diversity_diff";
    /// Mean distance of each sample frame to its nearest GT frame (lower is better).
    pub const NEAREST_FRAME: &str = "nearest_frame";
    /// Coverage at the fixed threshold 0.5, percent.
    pub const COVERAGE_FIXED: &str = "coverage_0.5";
    /// Coverage at q · (GT self scale), percent.
    pub const SCALED_COVERAGE: &str = "scaled_coverage";
    /// Autocorrelation similarity to the GT (1 = same rhythm).
    pub const PERIODICITY: &str = "periodicity";
    /// The sample's autocorrelation at the GT's dominant period (the GT scores its own height).
    pub const PERIODICITY_AT_PERIOD: &str = "periodicity_at_period";
    /// Median per-channel range ratio (1 = same amplitude).
    pub const RANGE_RATIO: &str = "range_ratio";
    /// Median second-difference energy ratio (1 = same smoothness).
    pub const JITTER_RATIO: &str = "jitter_ratio";
    /// Fraction of contact values outside [0, 1] (lower is better).
    pub const CONTACT_INVALID: &str = "contact_invalid";
    /// Smoothness error (Eq. 8), inserted by the caller from FK positions.
    pub const SMOOTHNESS_DIFF: &str = "smoothness_diff";
    /// Foot skate in m/s, inserted by the caller from FK positions.
    pub const FOOT_SKATE: &str = "foot_skate";
}

/// One metric over a sample set.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MetricSummary {
    /// The aggregate (the mean of `per_sample` unless built with [`MetricSummary::with_mean`]).
    pub mean: f64,
    /// Population standard deviation (ddof 0) of `per_sample`.
    pub std: f64,
    /// One value per sample, in sample order.
    pub per_sample: Vec<f64>,
}

impl MetricSummary {
    /// Mean and population std of the per-sample values.
    pub fn from_values(per_sample: Vec<f64>) -> Self {
        let (mean, std) = mean_std(&per_sample);
        Self {
            mean,
            std,
            per_sample,
        }
    }

    /// A summary whose aggregate is not the per-sample mean (e.g. smoothness, Eq. 8 over the
    /// whole set); std is still that of the per-sample values.
    pub fn with_mean(mean: f64, per_sample: Vec<f64>) -> Self {
        Self {
            mean,
            std: mean_std(&per_sample).1,
            per_sample,
        }
    }
}

/// All metrics of one evaluation, in insertion order, plus run information and notes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvalReport {
    metrics: Vec<(String, MetricSummary)>,
    info: Vec<(String, serde_json::Value)>,
    notes: Vec<String>,
}

impl EvalReport {
    /// An empty report.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a metric, or replaces the one with the same name (keeping its position).
    pub fn insert(&mut self, name: impl Into<String>, summary: MetricSummary) {
        let name = name.into();
        match self.metrics.iter_mut().find(|(n, _)| *n == name) {
            Some(slot) => slot.1 = summary,
            None => self.metrics.push((name, summary)),
        }
    }

    /// The metric called `name`.
    pub fn get(&self, name: &str) -> Option<&MetricSummary> {
        self.metrics.iter().find(|(n, _)| n == name).map(|(_, s)| s)
    }

    /// The metrics in order.
    pub fn metrics(&self) -> impl Iterator<Item = (&str, &MetricSummary)> {
        self.metrics.iter().map(|(n, s)| (n.as_str(), s))
    }

    /// Records a run fact (lengths, thresholds, normalizers); replaces an existing key.
    pub fn set_info(&mut self, key: impl Into<String>, value: impl Into<serde_json::Value>) {
        let (key, value) = (key.into(), value.into());
        match self.info.iter_mut().find(|(k, _)| *k == key) {
            Some(slot) => slot.1 = value,
            None => self.info.push((key, value)),
        }
    }

    /// The run fact called `key`.
    pub fn info(&self, key: &str) -> Option<&serde_json::Value> {
        self.info.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// Adds a note (e.g. why a metric is missing).
    pub fn add_note(&mut self, note: impl Into<String>) {
        self.notes.push(note.into());
    }

    /// The notes.
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// A plain-text table: one line per metric with `mean ± std`, then info and notes.
    pub fn render_table(&self) -> String {
        let mut out = String::new();
        let width = self
            .metrics
            .iter()
            .map(|(n, _)| n.len())
            .max()
            .unwrap_or(6)
            .max(6);
        let _ = writeln!(
            out,
            "{:<width$}  {:>12}   {:<12} {:>3}",
            "metric", "mean", "± std", "n"
        );
        for (name, s) in &self.metrics {
            let _ = writeln!(
                out,
                "{name:<width$}  {:>12.4} ± {:<12.4} {:>3}",
                s.mean,
                s.std,
                s.per_sample.len()
            );
        }
        if !self.info.is_empty() {
            let facts: Vec<String> = self.info.iter().map(|(k, v)| format!("{k}={v}")).collect();
            let _ = writeln!(out, "info: {}", facts.join(", "));
        }
        for note in &self.notes {
            let _ = writeln!(out, "note: {note}");
        }
        out
    }
}

/// Serializes `(key, value)` pairs as a JSON object in order.
struct OrderedMap<'a, V>(&'a [(String, V)]);

impl<V: Serialize> Serialize for OrderedMap<'_, V> {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (k, v) in self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

impl Serialize for EvalReport {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.metrics.len() + 2))?;
        for (k, v) in &self.metrics {
            map.serialize_entry(k, v)?;
        }
        map.serialize_entry("info", &OrderedMap(&self.info))?;
        map.serialize_entry("notes", &self.notes)?;
        map.end()
    }
}

/// Options of [`evaluate`]; `Default` is the SinMDM protocol.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Coverage threshold on the per-frame window cost (2.0).
    pub coverage_threshold: f64,
    /// Seed of the intra-diversity offsets (10, the reference's `fixseed`).
    pub intra_seed: u64,
    /// Explicit intra-diversity offsets (overrides the seed), e.g. the reference's.
    pub intra_offsets: Option<IntraOffsets>,
    /// Compute the fidelity metrics (nearest frame, scaled coverage, periodicity, range and
    /// jitter ratios, contact validity).
    pub fidelity: bool,
    /// q of the scaled coverage (`τ = q · GT self scale`).
    pub scaled_coverage_q: f64,
    /// Largest autocorrelation lag; `None` = `min(M, L) / 2`.
    pub periodicity_max_lag: Option<usize>,
    /// Feature channels holding contact labels, for contact validity (none: not reported).
    pub contact_channels: Vec<usize>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            coverage_threshold: COVERAGE_THRESHOLD,
            intra_seed: 10,
            intra_offsets: None,
            fidelity: true,
            scaled_coverage_q: DEFAULT_SCALE_Q,
            periodicity_max_lag: None,
            contact_channels: Vec::new(),
        }
    }
}

/// A metric that a GT may not support: its report key and its per-sample value.
type OptionalColumn = (&'static str, fn(&SampleValues) -> Option<f64>);

/// The per-sample values of one sample.
struct SampleValues {
    coverage: f64,
    global_diversity: f64,
    local_diversity: f64,
    nearest_frame: f64,
    coverage_fixed: f64,
    scaled_coverage: Option<f64>,
    periodicity: Option<f64>,
    periodicity_at_period: Option<f64>,
    range_ratio: Option<f64>,
    jitter_ratio: Option<f64>,
    contact_invalid: Option<f64>,
}

/// The GT-side state shared by all samples.
struct GtSide {
    self_scale: Option<GtSelfScale>,
    periodicity: Option<PeriodicityReference>,
    range_ok: bool,
    jitter: Option<(f64, f64)>,
}

/// Computes every feature-based metric of `samples` against `gt` (samples in parallel).
///
/// Errors: no samples, non-finite values, channel-count or length mismatches, a GT of ≤ 30
/// frames, a sample of < 30 frames or one that cannot be tessellated.
pub fn evaluate(gt: &Features, samples: &[Features], opts: &EvalOptions) -> Result<EvalReport> {
    validate(gt, samples, opts)?;
    let m = gt.frames();
    let l_min = samples.iter().map(Features::frames).min().unwrap_or(0);
    let mut report = EvalReport::new();
    let gt_side = if opts.fidelity {
        gt_side(gt, l_min, opts, &mut report)
    } else {
        empty_gt()
    };

    let values: Vec<SampleValues> = samples
        .par_iter()
        .map(|s| sample_values(gt, s, &gt_side, opts))
        .collect::<Result<_>>()?;
    let inter = inter_diversity(samples)?;
    let offsets = match &opts.intra_offsets {
        Some(o) => o.clone(),
        None => IntraOffsets::seeded(
            opts.intra_seed,
            &samples.iter().map(Features::frames).collect::<Vec<_>>(),
            m,
        )?,
    };
    let intra = intra_diversity(gt, samples, &offsets)?;

    use metric_names as k;
    let col = |f: &dyn Fn(&SampleValues) -> f64| {
        MetricSummary::from_values(values.iter().map(f).collect())
    };
    report.insert(k::COVERAGE, col(&|v| 100.0 * v.coverage));
    report.insert(k::GLOBAL_DIVERSITY, col(&|v| v.global_diversity));
    report.insert(k::LOCAL_DIVERSITY, col(&|v| v.local_diversity));
    report.insert(k::INTER_DIVERSITY, MetricSummary::from_values(inter));
    report.insert(k::INTRA_DIVERSITY, MetricSummary::from_values(intra.intra));
    report.insert(
        k::GT_INTRA_DIVERSITY,
        MetricSummary::from_values(intra.gt_intra),
    );
    report.insert(
        k::INTRA_DIVERSITY_DIFF,
        MetricSummary::from_values(intra.diff),
    );
    if opts.fidelity {
        report.insert(k::NEAREST_FRAME, col(&|v| v.nearest_frame));
        report.insert(k::COVERAGE_FIXED, col(&|v| 100.0 * v.coverage_fixed));
        let optional: [OptionalColumn; 6] = [
            (k::SCALED_COVERAGE, |v| v.scaled_coverage.map(|c| 100.0 * c)),
            (k::PERIODICITY, |v| v.periodicity),
            (k::PERIODICITY_AT_PERIOD, |v| v.periodicity_at_period),
            (k::RANGE_RATIO, |v| v.range_ratio),
            (k::JITTER_RATIO, |v| v.jitter_ratio),
            (k::CONTACT_INVALID, |v| v.contact_invalid),
        ];
        for (name, get) in optional {
            let per: Option<Vec<f64>> = values.iter().map(get).collect();
            if let Some(per) = per {
                report.insert(name, MetricSummary::from_values(per));
            }
        }
    }
    report.set_info("samples", samples.len());
    report.set_info("gt_frames", m);
    report.set_info("sample_frames", samples[0].frames());
    report.set_info("dim", gt.dim());
    report.set_info("coverage_window", COVERAGE_WINDOW);
    report.set_info("coverage_threshold", opts.coverage_threshold);
    report.set_info(
        "intra_offsets",
        if opts.intra_offsets.is_some() {
            "explicit".to_string()
        } else {
            format!("chacha8 seed {}", opts.intra_seed)
        },
    );
    Ok(report)
}

fn validate(gt: &Features, samples: &[Features], opts: &EvalOptions) -> Result<()> {
    if samples.is_empty() {
        return Err(MetricsError::Empty { what: "samples" });
    }
    if !gt.is_finite() {
        return Err(MetricsError::NonFinite { what: "GT" });
    }
    if gt.frames() <= COVERAGE_WINDOW {
        return Err(MetricsError::TooShort {
            what: "GT",
            frames: gt.frames(),
            needed: COVERAGE_WINDOW + 1,
        });
    }
    for s in samples {
        if s.dim() != gt.dim() {
            return Err(MetricsError::DimMismatch {
                what: "sample",
                expected: gt.dim(),
                found: s.dim(),
            });
        }
        if s.frames() < COVERAGE_WINDOW {
            return Err(MetricsError::TooShort {
                what: "sample",
                frames: s.frames(),
                needed: COVERAGE_WINDOW,
            });
        }
        if !s.is_finite() {
            return Err(MetricsError::NonFinite { what: "sample" });
        }
    }
    if let Some(&c) = opts.contact_channels.iter().find(|&&c| c >= gt.dim()) {
        return Err(MetricsError::IndexOutOfRange {
            what: "channel",
            index: c,
            len: gt.dim(),
        });
    }
    if !(opts.scaled_coverage_q > 0.0 && opts.scaled_coverage_q.is_finite()) {
        return Err(MetricsError::InvalidOption(format!(
            "scaled coverage q must be > 0, got {}",
            opts.scaled_coverage_q
        )));
    }
    Ok(())
}

fn empty_gt() -> GtSide {
    GtSide {
        self_scale: None,
        periodicity: None,
        range_ok: false,
        jitter: None,
    }
}

/// The GT-side fidelity state; metrics the GT cannot support get a note.
fn gt_side(gt: &Features, l_min: usize, opts: &EvalOptions, report: &mut EvalReport) -> GtSide {
    let mut note = |what: &str, e: MetricsError| report.add_note(format!("{what} left out: {e}"));
    let self_scale = match gt_self_scale(gt) {
        Ok(s) => Some(s),
        Err(e) => {
            note(metric_names::SCALED_COVERAGE, e);
            None
        }
    };
    let max_lag = opts
        .periodicity_max_lag
        .unwrap_or(gt.frames().min(l_min) / 2);
    let periodicity = match PeriodicityReference::new(gt, max_lag) {
        Ok(p) if l_min > max_lag => Some(p),
        Ok(_) => {
            note(
                metric_names::PERIODICITY,
                MetricsError::TooShort {
                    what: "sample",
                    frames: l_min,
                    needed: max_lag + 1,
                },
            );
            None
        }
        Err(e) => {
            note(metric_names::PERIODICITY, e);
            None
        }
    };
    let range_ok = match range_ratio(gt, gt) {
        Ok(_) => true,
        Err(e) => {
            note(metric_names::RANGE_RATIO, e);
            false
        }
    };
    let jitter = match gt_energy_stats(gt) {
        Ok(s) => Some(s),
        Err(e) => {
            note(metric_names::JITTER_RATIO, e);
            None
        }
    };
    if let Some(s) = &self_scale {
        report.set_info("gt_self_scale_median", s.median);
        report.set_info("scaled_coverage_q", opts.scaled_coverage_q);
        report.set_info("scaled_coverage_tau", opts.scaled_coverage_q * s.median);
    }
    report.set_info("coverage_fixed_tau", FIXED_TAU);
    if let Some(p) = &periodicity {
        report.set_info("periodicity_max_lag", max_lag);
        match (p.period(), p.gt_at_period()) {
            (Some(period), Some(own)) => {
                report.set_info("periodicity_period", period);
                report.set_info("gt_periodicity_at_period", own);
            }
            _ => report.add_note(format!(
                "{} left out: the GT's autocorrelation has no peak within {max_lag} frames",
                metric_names::PERIODICITY_AT_PERIOD
            )),
        }
    }
    GtSide {
        self_scale,
        periodicity,
        range_ok,
        jitter,
    }
}

fn sample_values(
    gt: &Features,
    sample: &Features,
    side: &GtSide,
    opts: &EvalOptions,
) -> Result<SampleValues> {
    let to_gt = CostMatrix::new(sample, gt)?;
    let global_diversity = global_diversity_from_prefix(&to_gt.prefix_sums())?.value;
    let local_diversity = local_diversity_from_costs(&to_gt)?.value;
    let nearest_frame = nearest_frame_from_costs(&to_gt).mean;
    let cov_costs = window_costs(&to_gt.transposed())?;
    let coverage = covered_fraction(&cov_costs, opts.coverage_threshold);
    let coverage_fixed = covered_fraction(&cov_costs, FIXED_TAU);
    let scaled_coverage = match &side.self_scale {
        Some(scale) => Some(
            scaled_coverage_from_window_costs(&cov_costs, scale, opts.scaled_coverage_q)?.fraction,
        ),
        None => None,
    };
    let (periodicity, periodicity_at_period) = match &side.periodicity {
        Some(p) => {
            let score = p.score(sample)?;
            (Some(score.score), score.at_period)
        }
        None => (None, None),
    };
    let range_ratio = if side.range_ok {
        Some(range_ratio(gt, sample)?.median)
    } else {
        None
    };
    let jitter_ratio = match side.jitter {
        Some(stats) => Some(jitter_ratio_with(stats, sample)?.ratio),
        None => None,
    };
    let contact_invalid = if opts.contact_channels.is_empty() {
        None
    } else {
        Some(contact_invalid_fraction(sample, &opts.contact_channels)?)
    };
    Ok(SampleValues {
        coverage,
        global_diversity,
        local_diversity,
        nearest_frame,
        coverage_fixed,
        scaled_coverage,
        periodicity,
        periodicity_at_period,
        range_ratio,
        jitter_ratio,
        contact_invalid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests_support::{gait_like, recut};

    #[test]
    fn report_shape_and_identity_values() {
        let gt = gait_like(64, 6, 11);
        let twice = Features::concat(&[&gt, &gt]).unwrap();
        let samples = vec![twice.clone(), recut(&gt, 128, 1), twice];
        let opts = EvalOptions {
            contact_channels: vec![5],
            ..EvalOptions::default()
        };
        let report = evaluate(&gt, &samples, &opts).unwrap();
        let cov = report.get(metric_names::COVERAGE).unwrap();
        assert_eq!(cov.per_sample[0], 100.0);
        assert_eq!(
            report
                .get(metric_names::GLOBAL_DIVERSITY)
                .unwrap()
                .per_sample[0],
            0.0
        );
        let ld = report.get(metric_names::LOCAL_DIVERSITY).unwrap();
        assert_eq!(ld.per_sample[0], ld.per_sample[2]);
        assert!(
            ld.per_sample[0] > 0.0 && ld.per_sample[0] < 0.2,
            "seam windows only: {ld:?}"
        );
        assert_eq!(
            report.get(metric_names::NEAREST_FRAME).unwrap().per_sample[1],
            0.0
        );
        let p = report.get(metric_names::PERIODICITY).unwrap();
        assert_eq!(p.per_sample.len(), 3);
        let json = serde_json::to_value(&report).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        for key in [
            "coverage",
            "global_diversity",
            "local_diversity",
            "inter_diversity",
            "intra_diversity_diff",
            "nearest_frame",
            "coverage_0.5",
            "scaled_coverage",
            "periodicity",
            "range_ratio",
            "jitter_ratio",
            "contact_invalid",
            "info",
        ] {
            assert!(keys.contains(&key), "missing {key} in {keys:?}");
        }
        assert_eq!(json["coverage"]["per_sample"].as_array().unwrap().len(), 3);
        assert_eq!(json["info"]["gt_frames"], 64);
        let table = report.render_table();
        println!("{table}");
        assert!(table.contains("global_diversity") && table.contains(" ± "));
    }

    #[test]
    fn insert_replaces_and_appends() {
        let mut r = EvalReport::new();
        r.insert("a", MetricSummary::from_values(vec![1.0, 3.0]));
        r.insert("b", MetricSummary::with_mean(7.0, vec![1.0, 3.0]));
        r.insert("a", MetricSummary::from_values(vec![2.0]));
        let names: Vec<&str> = r.metrics().map(|(n, _)| n).collect();
        assert_eq!(names, vec!["a", "b"]);
        assert_eq!(r.get("a").unwrap().mean, 2.0);
        let b = r.get("b").unwrap();
        assert_eq!((b.mean, b.std), (7.0, 1.0));
    }

    #[test]
    fn errors_instead_of_nan() {
        let gt = gait_like(30, 4, 1);
        let s = gait_like(60, 4, 2);
        let opts = EvalOptions::default();
        assert_eq!(
            evaluate(&gt, std::slice::from_ref(&s), &opts).unwrap_err(),
            MetricsError::TooShort {
                what: "GT",
                frames: 30,
                needed: 31
            }
        );
        let gt = gait_like(40, 4, 1);
        assert!(matches!(
            evaluate(&gt, &[gait_like(29, 4, 2)], &opts),
            Err(MetricsError::TooShort {
                what: "sample",
                frames: 29,
                ..
            })
        ));
        assert!(matches!(
            evaluate(&gt, &[], &opts),
            Err(MetricsError::Empty { .. })
        ));
        let mut nan = s.clone().into_vec();
        nan[5] = f32::NAN;
        let nan = Features::new(nan, 60, 4).unwrap();
        assert!(matches!(
            evaluate(&gt, &[nan], &opts),
            Err(MetricsError::NonFinite { .. })
        ));
        // M = 40 < 60: the paper metrics work, scaled coverage is left out with a note.
        let r = evaluate(&gt, &[s], &opts).unwrap();
        assert!(r.get(metric_names::SCALED_COVERAGE).is_none());
        assert!(r.notes().iter().any(|n| n.contains("scaled_coverage")));
        assert!(
            r.metrics()
                .all(|(_, m)| m.mean.is_finite() && m.std.is_finite())
        );
    }
}
