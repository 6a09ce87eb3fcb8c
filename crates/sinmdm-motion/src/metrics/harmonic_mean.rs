//! Harmonic mean of a metrics table (`METRICS.md` §9, paper §6.2). Each column is normalized to
//! `s = score / max` (higher is better) or `s = (max − score) / max` (lower is better), where
//! `max` is the metric's known maximum (coverage: 100) or else the 90th percentile of the column
//! (numpy's default linear interpolation); then `HM = E / Σ 1/s_i` per row.
//!
//! Conventions: negative normalized scores are valid; a row with some `s_i = 0` has no HM
//! (`None`). The normalizers are returned so they can be printed next to the HM. HM is relative
//! to the table: never compare it across tables.

use super::{MetricsError, Result};

/// Whether a larger value of a metric is better.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Larger is better (coverage, diversity).
    HigherIsBetter,
    /// Smaller is better (intra-diversity difference, #params, time).
    LowerIsBetter,
}

/// One column of the table: a metric over all rows.
#[derive(Debug, Clone, PartialEq)]
pub struct HarmonicMeanColumn {
    /// Column name (for printing the normalizers).
    pub name: String,
    /// Whether larger is better.
    pub direction: Direction,
    /// The metric's known maximum; `None` uses the 90th percentile of `scores`.
    pub known_max: Option<f64>,
    /// One score per row.
    pub scores: Vec<f64>,
}

/// The harmonic means of a table.
#[derive(Debug, Clone, PartialEq)]
pub struct HarmonicMeanTable {
    /// `(column name, normalizer max)` in column order.
    pub normalizers: Vec<(String, f64)>,
    /// Per row: the HM, or `None` where some normalized score is 0.
    pub rows: Vec<Option<f64>>,
}

/// The `q`-th percentile (0–100) with linear interpolation between order statistics, as
/// numpy's default; `None` for an empty slice.
pub fn percentile_linear(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = (v.len() - 1) as f64 * (q / 100.0).clamp(0.0, 1.0);
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

/// The harmonic mean of every row of the table given as columns.
pub fn harmonic_means(columns: &[HarmonicMeanColumn]) -> Result<HarmonicMeanTable> {
    let first = columns.first().ok_or(MetricsError::Empty {
        what: "harmonic-mean columns",
    })?;
    let rows = first.scores.len();
    let mut normalizers = Vec::with_capacity(columns.len());
    for c in columns {
        if c.scores.len() != rows {
            return Err(MetricsError::LengthMismatch {
                what: "harmonic-mean column rows",
                expected: rows,
                found: c.scores.len(),
            });
        }
        let max = match c.known_max {
            Some(m) => m,
            None => percentile_linear(&c.scores, 90.0).ok_or(MetricsError::Empty {
                what: "harmonic-mean column",
            })?,
        };
        if max == 0.0 || !max.is_finite() {
            return Err(MetricsError::Degenerate(format!(
                "column {} has normalizer {max}",
                c.name
            )));
        }
        normalizers.push((c.name.clone(), max));
    }
    let hm = (0..rows)
        .map(|r| {
            let mut inv = 0.0;
            for (c, (_, max)) in columns.iter().zip(&normalizers) {
                let s = match c.direction {
                    Direction::HigherIsBetter => c.scores[r] / max,
                    Direction::LowerIsBetter => (max - c.scores[r]) / max,
                };
                if s == 0.0 {
                    return None;
                }
                inv += 1.0 / s;
            }
            Some(columns.len() as f64 / inv)
        })
        .collect();
    Ok(HarmonicMeanTable {
        normalizers,
        rows: hm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn col(
        name: &str,
        direction: Direction,
        known_max: Option<f64>,
        s: [f64; 3],
    ) -> HarmonicMeanColumn {
        HarmonicMeanColumn {
            name: name.into(),
            direction,
            known_max,
            scores: s.to_vec(),
        }
    }

    /// §13.6: Table 1 with the §9 choices (7 columns, #Iter left out) gives
    /// −0.507 / 0.560 / 0.839.
    #[test]
    fn paper_table_1_reproduces() {
        use Direction::*;
        let table = [
            col("coverage", HigherIsBetter, Some(100.0), [94.3, 98.7, 94.3]),
            col("global_div", HigherIsBetter, None, [1.24, 0.4, 1.42]),
            col("local_div", HigherIsBetter, None, [1.17, 0.35, 1.00]),
            col("inter_div", HigherIsBetter, None, [0.09, 0.13, 0.13]),
            col("intra_div_diff", LowerIsBetter, None, [0.13, 0.05, 0.03]),
            col("params_m", LowerIsBetter, None, [21.7, 0.0, 5.26]),
            col("iter_time_s", LowerIsBetter, None, [0.36, 0.0, 0.09]),
        ];
        let hm = harmonic_means(&table).unwrap();
        let got: Vec<f64> = hm.rows.iter().map(|r| r.unwrap()).collect();
        println!("Table 1 HM: {got:?}, normalizers {:?}", hm.normalizers);
        for (g, e) in got.iter().zip([-0.507, 0.560, 0.839]) {
            assert!((g - e).abs() <= 1e-3, "{g} vs {e}");
        }
        assert_eq!(hm.normalizers[0].1, 100.0);
        // Including #Iter (60, 0, 60) makes two normalized scores 0: HM undefined there.
        let mut with_iter = table.to_vec();
        with_iter.push(col("iters_k", LowerIsBetter, None, [60.0, 0.0, 60.0]));
        let hm = harmonic_means(&with_iter).unwrap();
        assert_eq!((hm.rows[0], hm.rows[2]), (None, None));
        assert!(hm.rows[1].is_some());
    }

    #[test]
    fn numpy_linear_percentile() {
        assert!((percentile_linear(&[4.0, 1.0, 3.0, 2.0], 90.0).unwrap() - 3.7).abs() < 1e-12);
        assert_eq!(percentile_linear(&[5.0], 90.0), Some(5.0));
        assert!((percentile_linear(&[0.4, 1.24, 1.42], 90.0).unwrap() - 1.384).abs() < 1e-12);
        assert_eq!(percentile_linear(&[], 50.0), None);
    }
}
