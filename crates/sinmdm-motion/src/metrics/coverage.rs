//! Coverage (`METRICS.md` §3; GANimator `perwindow_nn.coverage`): the fraction of GT windows of
//! 30 frames that some window of the sample reproduces with a per-frame cost below a threshold.
//!
//! Conventions: the source is the **GT** (M frames), the target the sample. GT window starts
//! are `i ∈ [0, M − 30)`, half-open as in the reference (the last complete window is not
//! evaluated). Window costs are per frame (`window_min / 30`) and summed directly from the
//! window start. [`Coverage::fraction`] is in [0, 1]; reports use [`Coverage::percent`].

use super::{CostMatrix, Features, MetricsError, Result};

/// Window length of coverage (tmin = 30 in the reference).
pub const COVERAGE_WINDOW: usize = 30;

/// The paper's coverage threshold on the per-frame window cost.
pub const COVERAGE_THRESHOLD: f64 = 2.0;

/// Coverage of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    /// Fraction of GT windows covered, in [0, 1].
    pub fraction: f64,
    /// Per GT window `i = 0 … M−31`: the per-frame cost of its nearest sample window.
    pub window_costs: Vec<f64>,
    /// The threshold used (a window is covered if its cost is `< threshold`).
    pub threshold: f64,
}

impl Coverage {
    /// Coverage in percent, as reported.
    pub fn percent(&self) -> f64 {
        100.0 * self.fraction
    }
}

/// Coverage with the paper's threshold 2.0.
pub fn coverage(gt: &Features, sample: &Features) -> Result<Coverage> {
    coverage_with_threshold(gt, sample, COVERAGE_THRESHOLD)
}

/// Coverage with a custom threshold.
pub fn coverage_with_threshold(
    gt: &Features,
    sample: &Features,
    threshold: f64,
) -> Result<Coverage> {
    let costs = CostMatrix::new(gt, sample)?;
    coverage_from_costs(&costs, threshold)
}

/// Coverage from a GT→sample cost matrix (rows = GT frames, columns = sample frames).
pub fn coverage_from_costs(gt_to_sample: &CostMatrix, threshold: f64) -> Result<Coverage> {
    let window_costs = window_costs(gt_to_sample)?;
    Ok(Coverage {
        fraction: covered_fraction(&window_costs, threshold),
        window_costs,
        threshold,
    })
}

/// The fraction of per-frame window costs strictly below `threshold` (0 for no windows).
pub fn covered_fraction(window_costs: &[f64], threshold: f64) -> f64 {
    if window_costs.is_empty() {
        return 0.0;
    }
    let covered = window_costs.iter().filter(|&&c| c < threshold).count();
    covered as f64 / window_costs.len() as f64
}

/// Per-frame nearest-window costs of the GT windows `0 … M−31` against the sample.
pub(crate) fn window_costs(gt_to_sample: &CostMatrix) -> Result<Vec<f64>> {
    let (m, l) = (gt_to_sample.src_len(), gt_to_sample.tgt_len());
    if m <= COVERAGE_WINDOW {
        return Err(MetricsError::TooShort {
            what: "GT",
            frames: m,
            needed: COVERAGE_WINDOW + 1,
        });
    }
    if l < COVERAGE_WINDOW {
        return Err(MetricsError::TooShort {
            what: "sample",
            frames: l,
            needed: COVERAGE_WINDOW,
        });
    }
    let mut costs = gt_to_sample.window_mins_direct(COVERAGE_WINDOW, m - COVERAGE_WINDOW)?;
    costs.iter_mut().for_each(|c| *c /= COVERAGE_WINDOW as f64);
    Ok(costs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests_support::{shifted, wavy_motion};

    /// §13.2/§13.3: a sample that contains the GT (optionally shifted by δ) covers all of it.
    #[test]
    fn identity_and_shifted_copy_cover_everything() {
        let gt = wavy_motion(60, 7, 0.0);
        let twice = Features::concat(&[&gt, &gt]).unwrap();
        let cov = coverage(&gt, &twice).unwrap();
        assert_eq!(cov.window_costs.len(), 30);
        assert_eq!(cov.percent(), 100.0);
        assert!(cov.window_costs.iter().all(|&c| c == 0.0));
        let delta = 0.3f32;
        let moved = shifted(&twice, delta);
        let cov = coverage(&gt, &moved).unwrap();
        let bound = f64::from(delta) * (7.0f64).sqrt();
        assert_eq!(cov.percent(), 100.0);
        let worst = cov.window_costs.iter().copied().fold(0.0, f64::max);
        println!("shifted copy: worst window cost {worst:.6}, bound δ√D = {bound:.6}");
        assert!(worst <= bound + 1e-6);
        // Values lie in [−1.5, 1.5]: a shift of 5 puts every channel ≥ 2 away, cost ≥ 2√7.
        let far = shifted(&twice, 5.0);
        assert_eq!(coverage(&gt, &far).unwrap().percent(), 0.0);
    }

    /// Time reversal: for a time-symmetric signal (cosine harmonics) the reversed motion is a
    /// time shift of it, so coverage stays 100 and LD ≈ 0; for a directed one (a circle) the
    /// reversed motion has the same poses (NF = 0) but no matching windows.
    #[test]
    fn time_reversed_samples() {
        use crate::metrics::{local_diversity, nearest_frame};
        let tau = std::f32::consts::TAU;
        let symmetric = Features::from_fn(60, 4, |t, c| {
            (tau * (1 + c % 3) as f32 * t as f32 / 20.0).cos() * (1.0 + 0.2 * c as f32)
        })
        .unwrap();
        let twice = Features::concat(&[&symmetric, &symmetric]).unwrap();
        let rev = twice.reversed();
        let cov = coverage(&symmetric, &rev).unwrap();
        let ld = local_diversity(&rev, &symmetric).unwrap().value;
        println!("symmetric reversed: coverage {} LD {ld:.2e}", cov.percent());
        assert_eq!(cov.percent(), 100.0);
        assert!(ld < 1e-5);

        let circle = Features::from_fn(80, 2, |t, c| {
            let a = tau * t as f32 / 40.0;
            if c == 0 { a.cos() } else { a.sin() }
        })
        .unwrap();
        let twice = Features::concat(&[&circle, &circle]).unwrap();
        let rev = twice.reversed();
        let nf = nearest_frame(&rev, &circle).unwrap().mean;
        let fwd = coverage(&circle, &twice).unwrap();
        let back = coverage_with_threshold(&circle, &rev, 0.5).unwrap();
        let mean_cost = back.window_costs.iter().sum::<f64>() / back.window_costs.len() as f64;
        let ld = local_diversity(&rev, &circle).unwrap().value;
        println!("circle reversed: NF {nf:.2e}, mean window cost {mean_cost:.3}, LD {ld:.3}");
        assert_eq!(nf, 0.0);
        assert!(fwd.window_costs.iter().all(|&c| c < 1e-6));
        assert!(mean_cost > 0.5 && ld > 0.3);
        assert_eq!(back.fraction, 0.0);
    }

    /// §13.4/§13.5: M = 31 evaluates exactly one window; M ≤ 30 and L < 30 are errors.
    #[test]
    fn half_open_range_and_errors() {
        let gt = wavy_motion(31, 4, 0.0);
        let sample = wavy_motion(62, 4, 0.1);
        let cov = coverage(&gt, &sample).unwrap();
        assert_eq!(cov.window_costs.len(), 1);
        assert!(cov.fraction == 0.0 || cov.fraction == 1.0);
        let short_gt = wavy_motion(30, 4, 0.0);
        assert_eq!(
            coverage(&short_gt, &sample),
            Err(MetricsError::TooShort {
                what: "GT",
                frames: 30,
                needed: 31
            })
        );
        let short_sample = wavy_motion(29, 4, 0.0);
        assert_eq!(
            coverage(&gt, &short_sample),
            Err(MetricsError::TooShort {
                what: "sample",
                frames: 29,
                needed: 30
            })
        );
        assert_eq!(covered_fraction(&[1.0, 3.0, 1.999, 2.0], 2.0), 0.5);
    }
}
