//! Jitter ratio (`METRICS.md` §14): the second-difference energy of the sample over that of the
//! GT. ≈ 1 is right, ≪ 1 means over-smoothed (blur, stillness), ≫ 1 jittery (noise).
//!
//! Conventions: the per-frame energy is `E(t) = Σ_c (x_{t−1,c} − 2x_{t,c} + x_{t+1,c})²` for
//! `t = 1 … T−2`. The reported ratio is of the **medians** over frames: a sample made of GT
//! pieces has a few large jumps at its seams, which would dominate a mean (a single seam
//! between different phases can carry as much energy as dozens of smooth frames), while the
//! median reflects the texture of the motion itself. The mean-based ratio is kept alongside.

use super::{Features, MetricsError, Result, median};

/// Jitter ratio of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct JitterRatio {
    /// `median_t E_sample(t) / median_t E_gt(t)` (the reported value).
    pub ratio: f64,
    /// `mean_t E_sample(t) / mean_t E_gt(t)`, sensitive to seams.
    pub mean_ratio: f64,
}

/// Per-frame second-difference energies `E(1) … E(T−2)`; needs T ≥ 3.
pub(crate) fn second_difference_energy(x: &Features, what: &'static str) -> Result<Vec<f64>> {
    if x.frames() < 3 {
        return Err(MetricsError::TooShort {
            what,
            frames: x.frames(),
            needed: 3,
        });
    }
    Ok((1..x.frames() - 1)
        .map(|t| {
            let (a, b, c) = (x.row(t - 1), x.row(t), x.row(t + 1));
            a.iter()
                .zip(b)
                .zip(c)
                .map(|((&a, &b), &c)| {
                    let d = f64::from(a) - 2.0 * f64::from(b) + f64::from(c);
                    d * d
                })
                .sum()
        })
        .collect())
}

/// GT-side statistics `(median, mean)` of the second-difference energy.
pub(crate) fn gt_energy_stats(gt: &Features) -> Result<(f64, f64)> {
    let e = second_difference_energy(gt, "GT")?;
    let med = median(&e).unwrap_or(0.0);
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    if med <= 0.0 || mean <= 0.0 {
        return Err(MetricsError::Degenerate(
            "the GT has no second-difference energy (it does not move smoothly)".into(),
        ));
    }
    Ok((med, mean))
}

/// The jitter ratio given the GT statistics from `gt_energy_stats`.
pub(crate) fn jitter_ratio_with(gt_stats: (f64, f64), sample: &Features) -> Result<JitterRatio> {
    let e = second_difference_energy(sample, "sample")?;
    let med = median(&e).unwrap_or(0.0);
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    Ok(JitterRatio {
        ratio: med / gt_stats.0,
        mean_ratio: mean / gt_stats.1,
    })
}

/// Jitter ratio of `sample` against `gt`.
pub fn jitter_ratio(gt: &Features, sample: &Features) -> Result<JitterRatio> {
    if sample.dim() != gt.dim() {
        return Err(MetricsError::DimMismatch {
            what: "jitter sample",
            expected: gt.dim(),
            found: sample.dim(),
        });
    }
    jitter_ratio_with(gt_energy_stats(gt)?, sample)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn energy_ratio_of_parabolas() {
        // x = a t²/2 has second difference a on every frame: E = a² per channel.
        let gt = Features::from_fn(10, 2, |t, _| 0.5 * (t * t) as f32).unwrap();
        let s = Features::from_fn(12, 2, |t, _| 1.5 * (t * t) as f32).unwrap();
        let j = jitter_ratio(&gt, &s).unwrap();
        assert!((j.ratio - 9.0).abs() < 1e-9);
        assert!((j.mean_ratio - 9.0).abs() < 1e-9);
        let line = Features::from_fn(10, 2, |t, _| t as f32).unwrap();
        assert!(matches!(
            jitter_ratio(&line, &s),
            Err(MetricsError::Degenerate(_))
        ));
        assert_eq!(jitter_ratio(&gt, &line).unwrap().ratio, 0.0);
        // One seam barely moves the median but dominates the mean.
        let mut seam = s.clone().into_vec();
        seam[12] += 1000.0;
        let seam = Features::new(seam, 12, 2).unwrap();
        let j = jitter_ratio(&s, &seam).unwrap();
        assert!(
            (j.ratio - 1.0).abs() < 1e-9 && j.mean_ratio > 100.0,
            "{j:?}"
        );
    }
}
