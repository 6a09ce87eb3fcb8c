//! Periodicity (`METRICS.md` §14): does the sample keep the GT's rhythm? Per channel, the
//! normalized autocorrelation curves of the sample and of the GT over lags `1 ..= max_lag` are
//! compared by their Pearson correlation; the score is the average over channels weighted by
//! the GT channel variance (so still channels do not count).
//!
//! Conventions:
//! * `r(τ) = [Σ_{t<T−τ} y_t y_{t+τ} / (T − τ)] / [Σ_t y_t² / T]` with `y = x − mean(x)` (the
//!   unbiased lag average, so a 2M-frame sample and an M-frame GT have comparable curves).
//! * Default `max_lag = min(M, L) / 2`.
//! * A channel whose curve is constant (e.g. a still sample channel) scores 0.
//! * Score range [−1, 1]: the GT against itself gives exactly 1, a static pose 0 and white
//!   noise ≈ 0.
//!
//! The second reading METRICS.md allows, [`Periodicity::at_period`], is the sample's own
//! autocorrelation at the GT's dominant period (the figures quoted there — GT 0.93, GenMM 0.41,
//! 10-minute SinMDM 0.1–0.2 — are of this kind). The period `P` is the lag of the highest value of
//! the GT's variance-weighted mean autocorrelation curve after that curve's first local minimum
//! (so the trivial peak at lag 0 and its shoulder do not count); the score is the
//! variance-weighted mean over channels of the sample's `r_c(P)`. The GT scores its own curve's
//! height at `P` (not 1), a static pose 0.

use rayon::prelude::*;

use super::{Features, MetricsError, Result};

/// The GT side of the periodicity metric, computed once for all samples.
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodicityReference {
    curves: Vec<Vec<f64>>,
    weights: Vec<f64>,
    max_lag: usize,
    period: Option<usize>,
}

/// Periodicity of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Periodicity {
    /// The GT-variance-weighted mean of the per-channel correlations.
    pub score: f64,
    /// Per channel: the correlation of the sample's and the GT's autocorrelation curves.
    pub per_channel: Vec<f64>,
    /// The largest lag compared.
    pub max_lag: usize,
    /// The variance-weighted mean of the sample's autocorrelation at the GT's dominant period
    /// (None when the GT curve has no peak after its first minimum within `max_lag`).
    pub at_period: Option<f64>,
}

/// The normalized autocorrelation `r(1) … r(max_lag)` of one series (all 0 for a constant
/// series). `max_lag` must be `< x.len()`.
pub fn autocorrelation(x: &[f64], max_lag: usize) -> Vec<f64> {
    let t_len = x.len();
    if t_len == 0 {
        return vec![0.0; max_lag];
    }
    let mean = x.iter().sum::<f64>() / t_len as f64;
    let y: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let var = y.iter().map(|v| v * v).sum::<f64>() / t_len as f64;
    // Relative tolerance: a constant f32 channel can leave rounding-level variance.
    let scale = y.iter().fold(mean.abs(), |m, v| m.max(v.abs()));
    if var <= (1e-9 * scale).powi(2) {
        return vec![0.0; max_lag];
    }
    (1..=max_lag)
        .map(|lag| {
            if lag >= t_len {
                return 0.0;
            }
            let s: f64 = y[..t_len - lag]
                .iter()
                .zip(&y[lag..])
                .map(|(a, b)| a * b)
                .sum();
            s / (t_len - lag) as f64 / var
        })
        .collect()
}

/// Pearson correlation of two equally long curves; 0 when either is constant.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (x - ma, y - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    if saa <= 1e-24 || sbb <= 1e-24 {
        return 0.0;
    }
    (sab / (saa * sbb).sqrt()).clamp(-1.0, 1.0)
}

impl PeriodicityReference {
    /// The GT's curves and channel weights; needs `2 ≤ max_lag < M` and a GT that moves.
    pub fn new(gt: &Features, max_lag: usize) -> Result<Self> {
        if max_lag < 2 {
            return Err(MetricsError::InvalidOption(format!(
                "periodicity needs max_lag ≥ 2, got {max_lag}"
            )));
        }
        if gt.frames() <= max_lag {
            return Err(MetricsError::TooShort {
                what: "GT",
                frames: gt.frames(),
                needed: max_lag + 1,
            });
        }
        let (curves, weights): (Vec<Vec<f64>>, Vec<f64>) = (0..gt.dim())
            .into_par_iter()
            .map(|c| {
                let x = gt.channel(c);
                let n = x.len() as f64;
                let mean = x.iter().sum::<f64>() / n;
                let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
                (autocorrelation(&x, max_lag), var)
            })
            .unzip();
        if weights.iter().all(|&w| w <= 0.0) {
            return Err(MetricsError::Degenerate(
                "the GT does not move (all channels constant)".into(),
            ));
        }
        let period = dominant_period(&weighted_curve(&curves, &weights));
        Ok(Self {
            curves,
            weights,
            max_lag,
            period,
        })
    }

    /// The GT's dominant period in frames (see the module doc), if it has one within `max_lag`.
    pub fn period(&self) -> Option<usize> {
        self.period
    }

    /// The GT's own variance-weighted mean autocorrelation at its dominant period.
    pub fn gt_at_period(&self) -> Option<f64> {
        let p = self.period?;
        Some(weighted_curve(&self.curves, &self.weights)[p - 1])
    }

    /// The largest lag compared.
    pub fn max_lag(&self) -> usize {
        self.max_lag
    }

    /// Periodicity of a sample against this reference.
    pub fn score(&self, sample: &Features) -> Result<Periodicity> {
        if sample.dim() != self.curves.len() {
            return Err(MetricsError::DimMismatch {
                what: "periodicity sample",
                expected: self.curves.len(),
                found: sample.dim(),
            });
        }
        if sample.frames() <= self.max_lag {
            return Err(MetricsError::TooShort {
                what: "sample",
                frames: sample.frames(),
                needed: self.max_lag + 1,
            });
        }
        let per_channel: Vec<f64> = (0..sample.dim())
            .into_par_iter()
            .map(|c| {
                if self.weights[c] <= 0.0 {
                    return 0.0;
                }
                correlation(
                    &autocorrelation(&sample.channel(c), self.max_lag),
                    &self.curves[c],
                )
            })
            .collect();
        let total: f64 = self.weights.iter().sum();
        let at_period = self.period.map(|p| {
            (0..sample.dim())
                .into_par_iter()
                .filter(|&c| self.weights[c] > 0.0)
                .map(|c| self.weights[c] * autocorrelation(&sample.channel(c), p)[p - 1])
                .sum::<f64>()
                / total
        });
        let score = per_channel
            .iter()
            .zip(&self.weights)
            .map(|(p, w)| p * w)
            .sum::<f64>()
            / total;
        Ok(Periodicity {
            score,
            per_channel,
            max_lag: self.max_lag,
            at_period,
        })
    }
}

/// `Σ_c w_c r_c(τ) / Σ_c w_c` for τ = 1 ..= max_lag.
fn weighted_curve(curves: &[Vec<f64>], weights: &[f64]) -> Vec<f64> {
    let total: f64 = weights.iter().sum();
    let len = curves.first().map_or(0, Vec::len);
    (0..len)
        .map(|i| {
            curves
                .iter()
                .zip(weights)
                .map(|(c, w)| w * c[i])
                .sum::<f64>()
                / total
        })
        .collect()
}

/// The lag (1-based) of the curve's highest value after its first local minimum; None if the
/// curve falls all the way to `max_lag` or never rises again.
fn dominant_period(curve: &[f64]) -> Option<usize> {
    let first_min = (1..curve.len().saturating_sub(1))
        .find(|&i| curve[i] <= curve[i - 1] && curve[i] < curve[i + 1])?;
    let (best, _) = curve[first_min + 1..]
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    Some(first_min + 1 + best + 1)
}

/// Periodicity of `sample` against `gt`, with `max_lag` defaulting to `min(M, L) / 2`.
pub fn periodicity(
    gt: &Features,
    sample: &Features,
    max_lag: Option<usize>,
) -> Result<Periodicity> {
    let max_lag = max_lag.unwrap_or(gt.frames().min(sample.frames()) / 2);
    PeriodicityReference::new(gt, max_lag)?.score(sample)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn autocorrelation_of_a_sinusoid() {
        let x: Vec<f64> = (0..200)
            .map(|t| (t as f64 * std::f64::consts::TAU / 20.0).sin())
            .collect();
        let r = autocorrelation(&x, 40);
        // Peaks at the period, troughs at half of it.
        assert!((r[19] - 1.0).abs() < 0.02, "r(20) = {}", r[19]);
        assert!((r[9] + 1.0).abs() < 0.02, "r(10) = {}", r[9]);
        assert_eq!(autocorrelation(&[2.0; 50], 5), vec![0.0; 5]);
    }

    #[test]
    fn at_period_finds_the_gait_period() {
        // A 30-frame "gait" (fundamental + harmonic) on 4 channels, 150 frames.
        let gt = Features::from_fn(150, 4, |t, c| {
            let ph = t as f32 * std::f32::consts::TAU / 30.0 + c as f32;
            ph.sin() + 0.4 * (2.0 * ph).cos()
        })
        .unwrap();
        let r = PeriodicityReference::new(&gt, 75).unwrap();
        assert_eq!(r.period(), Some(30));
        let own = r.gt_at_period().unwrap();
        // An exact 30-frame cycle: r(30) is 1 up to the unbiased lag average.
        assert!((own - 1.0).abs() < 0.02, "GT at its period {own}");
        // The same gait at another tempo scores low at the GT's period; a re-cut at a cycle
        // boundary keeps it; a still pose scores 0.
        let fast = Features::from_fn(300, 4, |t, c| {
            let ph = t as f32 * std::f32::consts::TAU / 20.0 + c as f32;
            ph.sin() + 0.4 * (2.0 * ph).cos()
        })
        .unwrap();
        let same = Features::concat(&[&gt, &gt]).unwrap();
        let still = Features::from_fn(300, 4, |_, c| c as f32).unwrap();
        let at = |s: &Features| r.score(s).unwrap().at_period.unwrap();
        assert!(at(&same) > 0.85, "{}", at(&same));
        assert!(at(&fast) < 0.0, "{}", at(&fast));
        assert_eq!(at(&still), 0.0);
        // No period: a monotone drift never comes back.
        let drift = Features::from_fn(150, 2, |t, c| (t * (c + 1)) as f32).unwrap();
        assert_eq!(
            PeriodicityReference::new(&drift, 75).unwrap().period(),
            None
        );
    }

    #[test]
    fn self_is_one_and_still_is_zero() {
        let gt = Features::from_fn(120, 3, |t, c| {
            ((t as f32) * 0.3 + c as f32).sin() + 0.3 * ((t as f32) * 0.9).cos()
        })
        .unwrap();
        let p = periodicity(&gt, &gt, None).unwrap();
        assert!((p.score - 1.0).abs() < 1e-12);
        let still = Features::from_fn(240, 3, |_, c| c as f32).unwrap();
        assert_eq!(periodicity(&gt, &still, None).unwrap().score, 0.0);
        assert!(matches!(
            periodicity(&still, &gt, None),
            Err(MetricsError::Degenerate(_))
        ));
        assert!(periodicity(&gt, &gt, Some(1)).is_err());
    }
}
