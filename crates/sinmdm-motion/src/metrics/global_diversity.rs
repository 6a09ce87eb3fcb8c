//! Global diversity (`METRICS.md` §4; GANimator `patched_nn_main`, kernel `nn_dp`): the
//! per-frame cost of the cheapest tessellation of the sample into segments of ≥ 30 frames, each
//! matched one-to-one to a GT segment of the same length.
//!
//! ```text
//! G[0] = 0,  G[i] = ∞ (0 < i < 30),  G[i] = min_{l ≤ i−30} min_k G[l] + W(l, i, k),  GD = G[L]/L
//! ```
//!
//! Conventions: the source is the **sample** (L frames), the target the GT (M frames).
//! W comes from diagonal prefix sums, so time is O(L·M²) (segments longer than M never match)
//! and memory O(L·M). The DP is sequential in i; the min over segment starts runs in parallel.
//! Back-pointers follow the reference's tie rule: among equal totals the smallest GT offset k
//! wins, then the smallest segment start l.

use rayon::prelude::*;

use super::{CostMatrix, DiagonalPrefixSums, Features, MetricsError, Result};

/// The shortest segment of the tessellation (tmin = 30).
pub const GLOBAL_MIN_SEGMENT: usize = 30;

/// Global diversity of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalDiversity {
    /// GD = `G[L] / L` (per-frame cost of the best tessellation).
    pub value: f64,
    /// `G[L]`, the total cost (the reference's `patched_nn_total_cost`).
    pub total_cost: f64,
    /// For every sample frame, the GT frame it is matched to in the optimal tessellation.
    pub labels: Vec<usize>,
    /// The segments of the optimal tessellation, in time order.
    pub segments: Vec<MatchedSegment>,
}

/// One segment of the optimal tessellation: sample frames `[start, end)` ↔ GT frames
/// `[gt_start, gt_start + end − start)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatchedSegment {
    /// First sample frame.
    pub start: usize,
    /// One past the last sample frame.
    pub end: usize,
    /// First GT frame.
    pub gt_start: usize,
}

/// Global diversity of `sample` against `gt`.
pub fn global_diversity(sample: &Features, gt: &Features) -> Result<GlobalDiversity> {
    check_lengths(sample.frames(), gt.frames())?;
    let costs = CostMatrix::new(sample, gt)?;
    global_diversity_from_prefix(&costs.prefix_sums())
}

fn check_lengths(l: usize, m: usize) -> Result<()> {
    if l < GLOBAL_MIN_SEGMENT {
        return Err(MetricsError::TooShort {
            what: "sample",
            frames: l,
            needed: GLOBAL_MIN_SEGMENT,
        });
    }
    if m < GLOBAL_MIN_SEGMENT {
        return Err(MetricsError::TooShort {
            what: "GT",
            frames: m,
            needed: GLOBAL_MIN_SEGMENT,
        });
    }
    Ok(())
}

/// Global diversity from the prefix sums of a sample→GT cost matrix.
pub fn global_diversity_from_prefix(a: &DiagonalPrefixSums) -> Result<GlobalDiversity> {
    let (l_len, m_len) = (a.src_len(), a.tgt_len());
    check_lengths(l_len, m_len)?;
    let tmin = GLOBAL_MIN_SEGMENT;
    let mut g = vec![f64::INFINITY; l_len + 1];
    g[0] = 0.0;
    // Back-pointers: (segment start l, GT offset k) of the best segment ending at i.
    let mut back = vec![(0usize, 0usize); l_len + 1];
    let mut totals: Vec<f64> = Vec::new();
    for i in tmin..=l_len {
        let n_max = i.min(m_len);
        // Candidate segment lengths n = i − l ∈ [tmin, n_max]; totals[n − tmin] = best over k.
        let g_ref = &g;
        (tmin..n_max + 1)
            .into_par_iter()
            .with_min_len(16)
            .map(|n| {
                let l = i - n;
                let gl = g_ref[l];
                if gl.is_infinite() {
                    return f64::INFINITY;
                }
                gl + diagonal_min(a, l, i)
            })
            .collect_into_vec(&mut totals);
        let best = totals.iter().copied().fold(f64::INFINITY, f64::min);
        if best.is_infinite() {
            continue;
        }
        g[i] = best;
        // Ties: the smallest k wins, then the smallest l (the reference scans k outside l).
        let mut choice: Option<(usize, usize)> = None;
        for (idx, &total) in totals.iter().enumerate() {
            if total != best {
                continue;
            }
            let n = tmin + idx;
            let l = i - n;
            let k = first_k_of_min(a, l, i).unwrap_or(0);
            let better = match choice {
                None => true,
                Some((cl, ck)) => (k, l) < (ck, cl),
            };
            if better {
                choice = Some((l, k));
            }
        }
        // `best` is finite, so at least one total equals it.
        back[i] = choice.unwrap_or((i - tmin, 0));
    }
    let total_cost = g[l_len];
    if total_cost.is_infinite() {
        return Err(MetricsError::NoTessellation {
            frames: l_len,
            gt_frames: m_len,
            min_segment: tmin,
        });
    }
    let mut segments = Vec::new();
    let mut i = l_len;
    while i > 0 {
        let (l, k) = back[i];
        segments.push(MatchedSegment {
            start: l,
            end: i,
            gt_start: k,
        });
        i = l;
    }
    segments.reverse();
    let mut labels = vec![0usize; l_len];
    for s in &segments {
        for (t, label) in labels.iter_mut().enumerate().take(s.end).skip(s.start) {
            *label = s.gt_start + t - s.start;
        }
    }
    Ok(GlobalDiversity {
        value: total_cost / l_len as f64,
        total_cost,
        labels,
        segments,
    })
}

/// `min_k W(l, i, k) = min_k A[i][k + n] − A[l][k]` with `n = i − l`, `k = 0 … M − n`.
fn diagonal_min(a: &DiagonalPrefixSums, l: usize, i: usize) -> f64 {
    let n = i - l;
    let cnt = a.tgt_len() + 1 - n;
    let end = &a.row(i)[n..n + cnt];
    let start = &a.row(l)[..cnt];
    // Four running minima break the dependency chain so the loop vectorizes.
    let mut mins = [f64::INFINITY; 4];
    let ce = end.chunks_exact(4);
    let cs = start.chunks_exact(4);
    let (re, rs) = (ce.remainder(), cs.remainder());
    for (e, s) in ce.zip(cs) {
        for j in 0..4 {
            let v = e[j] - s[j];
            if v < mins[j] {
                mins[j] = v;
            }
        }
    }
    let mut m = mins[0].min(mins[1]).min(mins[2].min(mins[3]));
    for (e, s) in re.iter().zip(rs) {
        m = m.min(e - s);
    }
    m
}

/// The first k where `W(l, i, k)` equals [`diagonal_min`] (only called on ties, so cheap).
fn first_k_of_min(a: &DiagonalPrefixSums, l: usize, i: usize) -> Option<usize> {
    let n = i - l;
    let cnt = a.tgt_len() + 1 - n;
    let end = &a.row(i)[n..n + cnt];
    let start = &a.row(l)[..cnt];
    let min = diagonal_min(a, l, i);
    end.iter().zip(start).position(|(e, s)| e - s == min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests_support::{shifted, wavy_motion};

    /// A direct O(L²·M) DP over directly summed windows, the reference's formulation.
    fn brute_force_gd(sample: &Features, gt: &Features) -> f64 {
        let costs = CostMatrix::new(sample, gt).unwrap();
        let (l_len, m_len) = (sample.frames(), gt.frames());
        let mut g = vec![f64::INFINITY; l_len + 1];
        g[0] = 0.0;
        for i in 30..=l_len {
            for l in 0..=(i - 30) {
                if g[l].is_infinite() || i - l > m_len {
                    continue;
                }
                for k in 0..=(m_len - (i - l)) {
                    let v = g[l] + costs.window_cost_direct(l, k, i - l);
                    if v < g[i] {
                        g[i] = v;
                    }
                }
            }
        }
        g[l_len] / l_len as f64
    }

    #[test]
    fn matches_brute_force_dp() {
        let gt = wavy_motion(45, 5, 0.0);
        let sample = wavy_motion(97, 5, 0.7);
        let gd = global_diversity(&sample, &gt).unwrap();
        let brute = brute_force_gd(&sample, &gt);
        println!("GD prefix {:.15} brute {:.15}", gd.value, brute);
        assert!(gd.value > 0.1);
        assert!((gd.value - brute).abs() <= 1e-12 * brute);
        // The back-pointers reproduce the total cost.
        let costs = CostMatrix::new(&sample, &gt).unwrap();
        let from_labels: f64 = (0..97).map(|t| costs.get(t, gd.labels[t])).sum();
        assert!((from_labels - gd.total_cost).abs() < 1e-9);
        assert!(
            gd.segments
                .iter()
                .all(|s| s.end - s.start >= 30 && s.end - s.start <= 45)
        );
        assert_eq!(gd.segments.first().unwrap().start, 0);
        assert_eq!(gd.segments.last().unwrap().end, 97);
    }

    /// §13.2/§13.3: GT‖GT has GD = 0; a δ-shifted copy has GD ≤ δ√D.
    #[test]
    fn identity_and_shifted_copy() {
        let gt = wavy_motion(50, 6, 0.0);
        let twice = Features::concat(&[&gt, &gt]).unwrap();
        let gd = global_diversity(&twice, &gt).unwrap();
        assert_eq!(gd.value, 0.0);
        assert_eq!(gd.labels[..50], (0..50).collect::<Vec<_>>()[..]);
        let delta = 0.05f32;
        let gd = global_diversity(&shifted(&twice, delta), &gt).unwrap();
        let bound = f64::from(delta) * 6.0f64.sqrt();
        println!("shifted GD {:.8} bound {bound:.8}", gd.value);
        assert!(gd.value <= bound + 1e-6 && gd.value > 0.5 * bound);
    }

    /// §13.5: too-short inputs and impossible tessellations are errors, not NaN/∞.
    #[test]
    fn errors_not_nan() {
        let gt = wavy_motion(40, 3, 0.0);
        assert_eq!(
            global_diversity(&wavy_motion(29, 3, 0.0), &gt),
            Err(MetricsError::TooShort {
                what: "sample",
                frames: 29,
                needed: 30
            })
        );
        assert!(matches!(
            global_diversity(&gt, &wavy_motion(29, 3, 0.0)),
            Err(MetricsError::TooShort { what: "GT", .. })
        ));
        // With M = 30 only 30-frame segments exist: L = 45 cannot be tessellated.
        assert!(matches!(
            global_diversity(&wavy_motion(45, 3, 0.0), &wavy_motion(30, 3, 0.0)),
            Err(MetricsError::NoTessellation {
                frames: 45,
                gt_frames: 30,
                ..
            })
        ));
        assert!(global_diversity(&wavy_motion(60, 3, 0.0), &wavy_motion(30, 3, 0.0)).is_ok());
    }
}
