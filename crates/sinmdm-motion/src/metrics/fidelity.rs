//! [`FidelityVerdict`]: pass/fail of a sample set on the fidelity metrics (`METRICS.md` §14),
//! the checks that a static pose, a time-blurred GT or white noise fail and the GT itself or a
//! GT re-cut at random seams pass.
//!
//! Conventions: every check reads the **mean** over samples of an [`EvalReport`] metric. The
//! nearest-frame check is relative: `nearest_frame / gt_self_scale_median` (the GT's own
//! window-to-nearest-other-window cost, see [`super::GtSelfScale`]), so it does not depend on
//! the feature scale. A metric missing from the report is skipped, not failed.

use std::fmt;

use super::EvalReport;
use super::report::metric_names as k;

/// The pass/fail thresholds; `Default` holds the project's values.
#[derive(Debug, Clone, PartialEq)]
pub struct FidelityThresholds {
    /// Pass if `nearest_frame ≤ this × gt_self_scale_median`.
    pub nearest_frame_max_rel: f64,
    /// Pass if scaled coverage (percent) is at least this.
    pub scaled_coverage_min: f64,
    /// Pass if periodicity is at least this.
    pub periodicity_min: f64,
    /// Pass if the range ratio lies in `[lo, hi]`.
    pub range_ratio: (f64, f64),
    /// Pass if the jitter ratio lies in `[lo, hi]`.
    pub jitter_ratio: (f64, f64),
    /// Pass if the contact-invalid fraction is at most this.
    pub contact_invalid_max: f64,
}

impl Default for FidelityThresholds {
    fn default() -> Self {
        Self {
            nearest_frame_max_rel: 1.0,
            scaled_coverage_min: 50.0,
            periodicity_min: 0.5,
            range_ratio: (0.6, 1.67),
            jitter_ratio: (0.5, 2.0),
            contact_invalid_max: 0.05,
        }
    }
}

/// One check of the verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct FidelityCheck {
    /// The report metric checked.
    pub metric: &'static str,
    /// The value compared (relative for nearest frame).
    pub value: f64,
    /// The rule, e.g. `"≥ 0.5"`.
    pub rule: String,
    /// Whether the value satisfies the rule.
    pub pass: bool,
}

/// The fidelity checks of a report.
#[derive(Debug, Clone, PartialEq)]
pub struct FidelityVerdict {
    /// The checks that could be made, in a fixed order.
    pub checks: Vec<FidelityCheck>,
}

impl FidelityVerdict {
    /// Checks the means of `report` against `t`.
    pub fn from_report(report: &EvalReport, t: &FidelityThresholds) -> Self {
        let mean = |name: &str| report.get(name).map(|s| s.mean);
        let mut checks = Vec::new();
        let scale = report
            .info("gt_self_scale_median")
            .and_then(serde_json::Value::as_f64);
        if let (Some(nf), Some(scale)) = (mean(k::NEAREST_FRAME), scale) {
            let rel = nf / scale;
            checks.push(FidelityCheck {
                metric: k::NEAREST_FRAME,
                value: rel,
                rule: format!("≤ {} × GT self scale", t.nearest_frame_max_rel),
                pass: rel <= t.nearest_frame_max_rel,
            });
        }
        if let Some(v) = mean(k::SCALED_COVERAGE) {
            checks.push(at_least(k::SCALED_COVERAGE, v, t.scaled_coverage_min));
        }
        if let Some(v) = mean(k::PERIODICITY) {
            checks.push(at_least(k::PERIODICITY, v, t.periodicity_min));
        }
        if let Some(v) = mean(k::RANGE_RATIO) {
            checks.push(within(k::RANGE_RATIO, v, t.range_ratio));
        }
        if let Some(v) = mean(k::JITTER_RATIO) {
            checks.push(within(k::JITTER_RATIO, v, t.jitter_ratio));
        }
        if let Some(v) = mean(k::CONTACT_INVALID) {
            checks.push(FidelityCheck {
                metric: k::CONTACT_INVALID,
                value: v,
                rule: format!("≤ {}", t.contact_invalid_max),
                pass: v <= t.contact_invalid_max,
            });
        }
        Self { checks }
    }

    /// True when every check passes (and at least one was made).
    pub fn passed(&self) -> bool {
        !self.checks.is_empty() && self.checks.iter().all(|c| c.pass)
    }

    /// The failed checks.
    pub fn failures(&self) -> Vec<&FidelityCheck> {
        self.checks.iter().filter(|c| !c.pass).collect()
    }
}

fn at_least(metric: &'static str, value: f64, min: f64) -> FidelityCheck {
    FidelityCheck {
        metric,
        value,
        rule: format!("≥ {min}"),
        pass: value >= min,
    }
}

fn within(metric: &'static str, value: f64, (lo, hi): (f64, f64)) -> FidelityCheck {
    FidelityCheck {
        metric,
        value,
        rule: format!("in [{lo}, {hi}]"),
        pass: (lo..=hi).contains(&value),
    }
}

impl fmt::Display for FidelityVerdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for c in &self.checks {
            let mark = if c.pass { "pass" } else { "FAIL" };
            writeln!(
                f,
                "{mark}  {:<16} {:>10.4}  ({})",
                c.metric, c.value, c.rule
            )?;
        }
        write!(
            f,
            "fidelity: {}",
            if self.passed() { "PASS" } else { "FAIL" }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests_support::{blurred, gait_like, recut, static_mean, white_noise};
    use crate::metrics::{EvalOptions, Features, evaluate};

    fn verdict(gt: &Features, samples: &[Features]) -> (FidelityVerdict, EvalReport) {
        let report = evaluate(gt, samples, &EvalOptions::default()).unwrap();
        (
            FidelityVerdict::from_report(&report, &FidelityThresholds::default()),
            report,
        )
    }

    /// §14 acceptance: GT and re-cut GT pass; static pose, blur and white noise fail.
    #[test]
    fn fidelity_separates_copies_from_degenerate_samples() {
        let gt = gait_like(150, 12, 5);
        let l = 2 * gt.frames();
        let twice = Features::concat(&[&gt, &gt]).unwrap();
        // (name, samples, expected pass, checks that must fail)
        let sets: [(&str, Vec<Features>, bool, &[&str]); 5] = [
            ("GT itself", vec![twice.clone(), twice.clone()], true, &[]),
            (
                "re-cut GT",
                (0..4).map(|s| recut(&gt, l, 100 + s)).collect(),
                true,
                &[],
            ),
            (
                "static mean pose",
                vec![static_mean(&gt, l); 2],
                false,
                &[
                    k::NEAREST_FRAME,
                    k::SCALED_COVERAGE,
                    k::PERIODICITY,
                    k::RANGE_RATIO,
                ],
            ),
            (
                "blurred GT",
                vec![blurred(&twice, 8.0); 2],
                false,
                &[k::RANGE_RATIO, k::JITTER_RATIO],
            ),
            (
                "white noise",
                (0..3).map(|s| white_noise(&gt, l, 200 + s)).collect(),
                false,
                &[k::NEAREST_FRAME, k::PERIODICITY, k::JITTER_RATIO],
            ),
        ];
        for (name, samples, should_pass, must_fail) in sets {
            let (v, report) = verdict(&gt, &samples);
            println!("--- {name}\n{v}");
            assert_eq!(v.passed(), should_pass, "{name}:\n{v}");
            assert_eq!(v.checks.len(), 5, "{name}: {v}");
            let failed: Vec<&str> = v.failures().iter().map(|c| c.metric).collect();
            for m in must_fail {
                assert!(failed.contains(m), "{name}: {m} should fail\n{v}");
            }
            let cov = report.get(k::COVERAGE).unwrap().mean;
            println!("paper coverage {cov:.1}");
            if name == "static mean pose" {
                // The paper's coverage saturates on a frozen pose; the verdict does not.
                assert_eq!(cov, 100.0);
            }
        }
    }
}
