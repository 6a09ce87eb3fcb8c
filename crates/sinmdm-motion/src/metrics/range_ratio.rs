//! Range ratio (`METRICS.md` §14): per channel, the range (max − min) of the sample over that
//! of the GT; the metric is the median over channels. ≈ 1 is right, a frozen pose gives 0,
//! blur shrinks it and noise inflates it.
//!
//! Conventions: channels whose GT range is below `1e-6 ×` the largest GT range are skipped
//! (a still GT channel has no scale to compare with).

use super::{Features, MetricsError, Result, median};

/// Range ratio of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeRatio {
    /// The median over the compared channels.
    pub median: f64,
    /// Per channel: sample range / GT range, `None` for skipped (still) GT channels.
    pub per_channel: Vec<Option<f64>>,
}

/// Per-channel `(max − min)` over frames.
fn ranges(x: &Features) -> Vec<f64> {
    let mut lo = vec![f64::INFINITY; x.dim()];
    let mut hi = vec![f64::NEG_INFINITY; x.dim()];
    for row in x.rows() {
        for (c, &v) in row.iter().enumerate() {
            let v = f64::from(v);
            lo[c] = lo[c].min(v);
            hi[c] = hi[c].max(v);
        }
    }
    hi.iter().zip(&lo).map(|(h, l)| h - l).collect()
}

/// Range ratio of `sample` against `gt`.
pub fn range_ratio(gt: &Features, sample: &Features) -> Result<RangeRatio> {
    if sample.dim() != gt.dim() {
        return Err(MetricsError::DimMismatch {
            what: "range ratio sample",
            expected: gt.dim(),
            found: sample.dim(),
        });
    }
    let (g, s) = (ranges(gt), ranges(sample));
    let floor = 1e-6 * g.iter().copied().fold(0.0, f64::max);
    let per_channel: Vec<Option<f64>> = g
        .iter()
        .zip(&s)
        .map(|(&gr, &sr)| (gr > floor).then(|| sr / gr))
        .collect();
    let defined: Vec<f64> = per_channel.iter().flatten().copied().collect();
    let median = median(&defined).ok_or_else(|| {
        MetricsError::Degenerate("the GT does not move (all channels constant)".into())
    })?;
    Ok(RangeRatio {
        median,
        per_channel,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratio_of_ranges() {
        let gt = Features::from_fn(10, 3, |t, c| if c == 2 { 1.0 } else { t as f32 }).unwrap();
        let s =
            Features::from_fn(20, 3, |t, c| (c + 1) as f32 * 0.5 * t as f32 / 19.0 * 9.0).unwrap();
        let r = range_ratio(&gt, &s).unwrap();
        assert_eq!(r.per_channel[2], None);
        assert!((r.per_channel[0].unwrap() - 0.5).abs() < 1e-6);
        assert!((r.per_channel[1].unwrap() - 1.0).abs() < 1e-6);
        assert!((r.median - 0.75).abs() < 1e-6);
        let still = Features::from_fn(20, 3, |_, _| 0.3).unwrap();
        assert_eq!(range_ratio(&gt, &still).unwrap().median, 0.0);
        assert!(matches!(
            range_ratio(&still, &gt),
            Err(MetricsError::Degenerate(_))
        ));
    }
}
