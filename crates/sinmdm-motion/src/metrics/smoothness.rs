//! Smoothness error (`METRICS.md` §8; paper App. F, Eq. 7–8), on global joint positions:
//!
//! ```text
//! Acc_j(x) = mean_{n=1}^{N−2} ‖P[n−1, j] − 2 P[n, j] + P[n+1, j]‖²            (Eq. 7)
//! L_smooth = mean_j ( mean_i Acc_j(S_i) − Acc_j(GT) )²                        (Eq. 8)
//! ```
//!
//! Conventions: positions in metres per 30-fps frame (no division by the frame time), root
//! trajectory included; the paper prints `L_smooth / 1e-5` ("Smoothness Diff. ×1e-5").

use super::{JointPositions, MetricSummary, MetricsError, Result};

/// The smoothness error of a sample set.
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothnessError {
    /// Eq. 8 over all samples (m²/frame⁴ squared units; divide by 1e-5 for the paper's column).
    pub value: f64,
    /// Eq. 8 evaluated with each sample alone, in sample order (for the spread).
    pub per_sample: Vec<f64>,
    /// `Acc_j(GT)` per joint.
    pub gt_acceleration: Vec<f64>,
}

impl SmoothnessError {
    /// The report entry ([`super::metric_names::SMOOTHNESS_DIFF`]): mean = Eq. 8 over the whole
    /// set (not the mean of `per_sample`), std = population std of `per_sample`.
    pub fn to_summary(&self) -> MetricSummary {
        MetricSummary::with_mean(self.value, self.per_sample.clone())
    }
}

/// `Acc_j` (Eq. 7) for every joint; needs N ≥ 3.
pub fn joint_acceleration(p: &JointPositions) -> Result<Vec<f64>> {
    let n = p.frames();
    if n < 3 {
        return Err(MetricsError::TooShort {
            what: "positions",
            frames: n,
            needed: 3,
        });
    }
    let mut acc = vec![0.0f64; p.joints()];
    for t in 1..n - 1 {
        let (a, b, c) = (p.frame(t - 1), p.frame(t), p.frame(t + 1));
        for (j, s) in acc.iter_mut().enumerate() {
            let mut sq = 0.0;
            for x in 0..3 {
                let d = a[j][x] - 2.0 * b[j][x] + c[j][x];
                sq += d * d;
            }
            *s += sq;
        }
    }
    let count = (n - 2) as f64;
    acc.iter_mut().for_each(|s| *s /= count);
    Ok(acc)
}

/// Eq. 8 for the samples against the GT; all must have the GT's joint count.
pub fn smoothness_error(
    gt: &JointPositions,
    samples: &[JointPositions],
) -> Result<SmoothnessError> {
    if samples.is_empty() {
        return Err(MetricsError::Empty { what: "samples" });
    }
    let gt_acc = joint_acceleration(gt)?;
    let mut sample_acc = Vec::with_capacity(samples.len());
    for s in samples {
        if s.joints() != gt.joints() {
            return Err(MetricsError::DimMismatch {
                what: "smoothness sample joints",
                expected: gt.joints(),
                found: s.joints(),
            });
        }
        sample_acc.push(joint_acceleration(s)?);
    }
    let eq8 = |mean_acc: &dyn Fn(usize) -> f64| {
        gt_acc
            .iter()
            .enumerate()
            .map(|(j, g)| (mean_acc(j) - g).powi(2))
            .sum::<f64>()
            / gt_acc.len() as f64
    };
    let s_count = samples.len() as f64;
    let value = eq8(&|j| sample_acc.iter().map(|a| a[j]).sum::<f64>() / s_count);
    let per_sample = sample_acc.iter().map(|a| eq8(&|j| a[j])).collect();
    Ok(SmoothnessError {
        value,
        per_sample,
        gt_acceleration: gt_acc,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(n: usize, f: impl Fn(f64) -> [f64; 3]) -> JointPositions {
        JointPositions::new((0..n).map(|t| f(t as f64)).collect(), n, 1).unwrap()
    }

    #[test]
    fn constant_acceleration_is_measured_exactly() {
        // P = a t²/2 along x: second difference = a on every frame, so Acc = a².
        let a = 0.01;
        let p = trajectory(10, |t| [0.5 * a * t * t, 1.0, 0.0]);
        let acc = joint_acceleration(&p).unwrap();
        assert!((acc[0] - a * a).abs() < 1e-15);
        let still = trajectory(10, |_| [0.0, 1.0, 0.0]);
        let linear = trajectory(12, |t| [0.02 * t, 1.0, 0.0]);
        let e = smoothness_error(&still, &[p.clone(), linear]).unwrap();
        // mean over samples of Acc: (a² + 0)/2, GT Acc 0.
        assert!((e.value - (a * a / 2.0).powi(2)).abs() < 1e-18);
        assert!((e.per_sample[0] - (a * a).powi(2)).abs() < 1e-18);
        assert!(e.per_sample[1].abs() < 1e-24);
        let summary = e.to_summary();
        assert_eq!((summary.mean, summary.per_sample.len()), (e.value, 2));
        assert!((summary.std - (a * a).powi(2) / 2.0).abs() < 1e-18);
        assert_eq!(
            smoothness_error(&p, std::slice::from_ref(&p))
                .unwrap()
                .value,
            0.0
        );
        assert!(matches!(
            joint_acceleration(&trajectory(2, |_| [0.0; 3])),
            Err(MetricsError::TooShort { needed: 3, .. })
        ));
    }
}
