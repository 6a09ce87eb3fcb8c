//! Inter diversity (`METRICS.md` §6; SinMDM `avg_per_frame_dist`): how different consecutive
//! samples are, `inter_i = ‖S_i − S_{i−1}‖_F / L` with `S_{−1} = S_{S−1}` (cyclic).
//!
//! Conventions: all samples must have the same shape `[L, D]`; the Frobenius norm is
//! accumulated in f64 over the f32 differences. One sample is compared with itself (0).

use super::{Features, MetricsError, Result};

/// Per-sample inter diversity, in sample order.
pub fn inter_diversity(samples: &[Features]) -> Result<Vec<f64>> {
    let first = samples
        .first()
        .ok_or(MetricsError::Empty { what: "samples" })?;
    for s in samples {
        if s.dim() != first.dim() {
            return Err(MetricsError::DimMismatch {
                what: "inter diversity sample",
                expected: first.dim(),
                found: s.dim(),
            });
        }
        if s.frames() != first.frames() {
            return Err(MetricsError::LengthMismatch {
                what: "inter diversity sample frames",
                expected: first.frames(),
                found: s.frames(),
            });
        }
    }
    let n = samples.len();
    Ok((0..n)
        .map(|i| {
            let prev = &samples[(i + n - 1) % n];
            frobenius_distance(samples[i].as_slice(), prev.as_slice()) / first.frames() as f64
        })
        .collect())
}

/// `‖a − b‖_F` of two equally long buffers, f32 differences accumulated in f64.
pub(crate) fn frobenius_distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = f64::from(x - y);
            d * d
        })
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclic_pairs() {
        let a = Features::new(vec![0.0; 6], 2, 3).unwrap();
        let b = Features::new(vec![1.0; 6], 2, 3).unwrap();
        let c = Features::new(vec![3.0; 6], 2, 3).unwrap();
        let v = inter_diversity(&[a.clone(), b, c]).unwrap();
        // i=0 pairs with the last sample: ‖0 − 3‖ = 3·√6, over L = 2.
        let expect = [
            3.0 * 6f64.sqrt() / 2.0,
            6f64.sqrt() / 2.0,
            2.0 * 6f64.sqrt() / 2.0,
        ];
        for (x, e) in v.iter().zip(expect) {
            assert!((x - e).abs() < 1e-12, "{x} vs {e}");
        }
        assert_eq!(
            inter_diversity(std::slice::from_ref(&a)).unwrap(),
            vec![0.0]
        );
        assert!(matches!(
            inter_diversity(&[]),
            Err(MetricsError::Empty { .. })
        ));
        let longer = Features::new(vec![0.0; 9], 3, 3).unwrap();
        assert!(matches!(
            inter_diversity(&[a, longer]),
            Err(MetricsError::LengthMismatch {
                expected: 2,
                found: 3,
                ..
            })
        ));
    }
}
