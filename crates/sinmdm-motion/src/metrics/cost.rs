//! The per-frame cost matrix `c(t, m) = ‖a_t − b_m‖₂` between a source and a target motion,
//! the window costs built on it, and the diagonal prefix sums that make every window cost O(1)
//! (`METRICS.md` §1–2).
//!
//! Conventions:
//! * `c` is computed like the reference: the frame difference in f32, squares accumulated in
//!   f64, the norm rounded to f32 and then widened to f64; all sums over frames are f64.
//! * `W(i, j, k) = Σ_{t=i}^{j−1} c(t, k + t − i)` aligns source frames `[i, j)` with target
//!   frames `[k, k + j − i)`; it is +∞ when the target window does not fit.
//! * Prefix sums: `A[t][m] = A[t−1][m−1] + c(t−1, m−1)`, `A[0][·] = A[·][0] = 0`, so
//!   `W(i, j, k) = A[j][k + j − i] − A[i][k]`. Memory O(Ls·Lt); W is never materialized.
//! * The "direct" window functions sum each window from its first frame upwards, as the
//!   reference does, for bit-faithful fixed-window metrics (coverage, local diversity).

use rayon::prelude::*;

use super::{Features, MetricsError, Result};

/// `‖a − b‖₂` computed as the reference does: f32 differences, f64 accumulation, the result
/// rounded to f32 (the reference's cost tensor is float32) and returned as f64.
pub fn frame_cost(a: &[f32], b: &[f32]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    // Four independent accumulators let the compiler vectorize; f64 keeps them exact enough.
    let mut acc = [0.0f64; 4];
    let ca = a.chunks_exact(4);
    let cb = b.chunks_exact(4);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for j in 0..4 {
            let d = f64::from(x[j] - y[j]);
            acc[j] += d * d;
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        let d = f64::from(x - y);
        sum += d * d;
    }
    f64::from(sum.sqrt() as f32)
}

/// The dense `[src_len, tgt_len]` per-frame cost matrix (O(Ls·Lt) memory, f64).
#[derive(Debug, Clone, PartialEq)]
pub struct CostMatrix {
    values: Vec<f64>,
    src_len: usize,
    tgt_len: usize,
}

impl CostMatrix {
    /// `c(t, m)` for every source frame t and target frame m; rows are computed in parallel.
    pub fn new(src: &Features, tgt: &Features) -> Result<Self> {
        if src.dim() != tgt.dim() {
            return Err(MetricsError::DimMismatch {
                what: "cost matrix target",
                expected: src.dim(),
                found: tgt.dim(),
            });
        }
        let (src_len, tgt_len) = (src.frames(), tgt.frames());
        let mut values = vec![0.0f64; src_len * tgt_len];
        values
            .par_chunks_mut(tgt_len)
            .enumerate()
            .for_each(|(t, row)| {
                let a = src.row(t);
                for (m, v) in row.iter_mut().enumerate() {
                    *v = frame_cost(a, tgt.row(m));
                }
            });
        Ok(Self {
            values,
            src_len,
            tgt_len,
        })
    }

    /// Number of source frames (rows).
    pub fn src_len(&self) -> usize {
        self.src_len
    }

    /// Number of target frames (columns).
    pub fn tgt_len(&self) -> usize {
        self.tgt_len
    }

    /// `c(t, m)`.
    pub fn get(&self, t: usize, m: usize) -> f64 {
        self.values[t * self.tgt_len + m]
    }

    /// Row `t`: the costs of source frame t against every target frame.
    pub fn row(&self, t: usize) -> &[f64] {
        &self.values[t * self.tgt_len..(t + 1) * self.tgt_len]
    }

    /// The same costs with source and target swapped (`c` is symmetric in its frames).
    pub fn transposed(&self) -> Self {
        let mut values = vec![0.0f64; self.values.len()];
        for t in 0..self.src_len {
            for m in 0..self.tgt_len {
                values[m * self.src_len + t] = self.values[t * self.tgt_len + m];
            }
        }
        Self {
            values,
            src_len: self.tgt_len,
            tgt_len: self.src_len,
        }
    }

    /// `W(i, i + w, k)` summed from its first frame upwards (the reference's order);
    /// +∞ if the source or target window does not fit.
    pub fn window_cost_direct(&self, i: usize, k: usize, w: usize) -> f64 {
        if i + w > self.src_len || k + w > self.tgt_len {
            return f64::INFINITY;
        }
        let mut sum = 0.0f64;
        for t in 0..w {
            sum += self.get(i + t, k + t);
        }
        sum
    }

    /// `min_k W(i, i + w, k)` over `k = 0 … Lt − w`, each window summed directly;
    /// +∞ when `Lt < w`.
    pub fn window_min_direct(&self, i: usize, w: usize) -> f64 {
        let mut acc = Vec::new();
        self.window_min_direct_into(i, w, &mut acc)
    }

    /// `window_min_direct(i, w)` for `i = 0 … count − 1`, in parallel over i.
    pub fn window_mins_direct(&self, w: usize, count: usize) -> Result<Vec<f64>> {
        if w == 0 || count + w - 1 > self.src_len {
            return Err(MetricsError::OffsetOutOfRange {
                offset: count.saturating_sub(1),
                window: w,
                frames: self.src_len,
            });
        }
        let mut out = vec![0.0f64; count];
        out.par_iter_mut()
            .enumerate()
            .for_each_init(Vec::new, |acc, (i, v)| {
                *v = self.window_min_direct_into(i, w, acc);
            });
        Ok(out)
    }

    /// Shared body: accumulates all target offsets at once, frame by frame, which keeps the
    /// reference's per-window summation order (t ascending) while vectorizing over k.
    fn window_min_direct_into(&self, i: usize, w: usize, acc: &mut Vec<f64>) -> f64 {
        if w == 0 || self.tgt_len < w || i + w > self.src_len {
            return f64::INFINITY;
        }
        let n = self.tgt_len - w + 1;
        acc.clear();
        acc.resize(n, 0.0);
        for t in 0..w {
            let row = &self.row(i + t)[t..t + n];
            for (a, &c) in acc.iter_mut().zip(row) {
                *a += c;
            }
        }
        acc.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// The diagonal prefix sums of this matrix.
    pub fn prefix_sums(&self) -> DiagonalPrefixSums {
        DiagonalPrefixSums::new(self)
    }
}

/// Diagonal prefix sums `A[(Ls+1)×(Lt+1)]` of a [`CostMatrix`]: any window cost in O(1).
#[derive(Debug, Clone, PartialEq)]
pub struct DiagonalPrefixSums {
    a: Vec<f64>,
    src_len: usize,
    tgt_len: usize,
}

impl DiagonalPrefixSums {
    /// Builds `A` from the cost matrix.
    pub fn new(costs: &CostMatrix) -> Self {
        let (src_len, tgt_len) = (costs.src_len(), costs.tgt_len());
        let cols = tgt_len + 1;
        let mut a = vec![0.0f64; (src_len + 1) * cols];
        for t in 1..=src_len {
            let c = costs.row(t - 1);
            let (prev, cur) = a.split_at_mut(t * cols);
            let prev = &prev[(t - 1) * cols..];
            let cur = &mut cur[..cols];
            for m in 1..cols {
                cur[m] = prev[m - 1] + c[m - 1];
            }
        }
        Self {
            a,
            src_len,
            tgt_len,
        }
    }

    /// Number of source frames Ls.
    pub fn src_len(&self) -> usize {
        self.src_len
    }

    /// Number of target frames Lt.
    pub fn tgt_len(&self) -> usize {
        self.tgt_len
    }

    /// Row `t` of A (`Lt + 1` entries, `t = 0 … Ls`).
    pub fn row(&self, t: usize) -> &[f64] {
        let cols = self.tgt_len + 1;
        &self.a[t * cols..(t + 1) * cols]
    }

    /// `W(i, j, k)`: 0 for `i == j`, +∞ when the windows do not fit or `j < i`.
    pub fn window_cost(&self, i: usize, j: usize, k: usize) -> f64 {
        if j < i || j > self.src_len || k + (j - i) > self.tgt_len {
            return f64::INFINITY;
        }
        if i == j {
            return 0.0;
        }
        self.row(j)[k + j - i] - self.row(i)[k]
    }

    /// `min_k W(i, i + w, k)` over `k = 0 … Lt − w`; +∞ when `Lt < w` or the source window
    /// does not fit.
    pub fn window_min(&self, i: usize, w: usize) -> f64 {
        if self.tgt_len < w || i + w > self.src_len {
            return f64::INFINITY;
        }
        let n = self.tgt_len - w + 1;
        let end = &self.row(i + w)[w..w + n];
        let start = &self.row(i)[..n];
        end.iter()
            .zip(start)
            .fold(f64::INFINITY, |m, (e, s)| m.min(e - s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_features(rng: &mut ChaCha8Rng, frames: usize, dim: usize) -> Features {
        let data = (0..frames * dim)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        Features::new(data, frames, dim).unwrap()
    }

    /// §13.1: prefix-sum W equals a brute-force dense W (Ls = 40, Lt = 35, D = 7) to 1e-12.
    #[test]
    fn prefix_sums_match_brute_force_dense_w() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let src = random_features(&mut rng, 40, 7);
        let tgt = random_features(&mut rng, 35, 7);
        let costs = CostMatrix::new(&src, &tgt).unwrap();
        let a = costs.prefix_sums();
        let mut max_err = 0.0f64;
        let mut checked = 0usize;
        for i in 0..=40 {
            for j in i..=40 {
                for k in 0..35 {
                    // Brute force, summed from the window start as the reference does.
                    let mut w = 0.0f64;
                    let fits = k + (j - i) <= 35;
                    if fits {
                        for t in i..j {
                            w += frame_cost(src.row(t), tgt.row(k + t - i));
                        }
                    }
                    let p = a.window_cost(i, j, k);
                    if fits {
                        max_err = max_err.max((p - w).abs());
                        checked += 1;
                    } else {
                        assert_eq!(p, f64::INFINITY);
                    }
                }
            }
        }
        println!("prefix vs brute force: {checked} windows, max abs err {max_err:.3e}");
        assert!(checked > 10_000);
        assert!(max_err < 1e-12, "max err {max_err}");
        for w in [1, 15, 30, 35, 36] {
            for i in 0..=(40 - w.min(40)) {
                let direct = costs.window_min_direct(i, w);
                let prefix = a.window_min(i, w);
                if w > 35 {
                    assert_eq!(direct, f64::INFINITY);
                    assert_eq!(prefix, f64::INFINITY);
                } else {
                    assert!((direct - prefix).abs() < 1e-12, "w {w} i {i}");
                }
            }
        }
    }

    #[test]
    fn frame_cost_is_euclidean_and_transpose_swaps() {
        let a = [3.0f32, 0.0, 0.0, 0.0, 4.0];
        let b = [0.0f32; 5];
        assert_eq!(frame_cost(&a, &b), 5.0);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let src = random_features(&mut rng, 6, 9);
        let tgt = random_features(&mut rng, 4, 9);
        let c = CostMatrix::new(&src, &tgt).unwrap();
        let ct = CostMatrix::new(&tgt, &src).unwrap();
        assert_eq!(c.transposed(), ct);
        let wrong = random_features(&mut rng, 4, 8);
        assert!(matches!(
            CostMatrix::new(&src, &wrong),
            Err(MetricsError::DimMismatch {
                expected: 9,
                found: 8,
                ..
            })
        ));
    }
}
