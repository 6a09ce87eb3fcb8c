//! The QnA local attention core (MODEL.md §2.5) over a window of 3 frames, channels last:
//! `vs [B, F, C + H]` holds the values `v` in its first C columns and the per-head key scores `s`
//! in its last H (both come out of one GEMM), `rpe [H, 3]` the relative-position logits. For
//! output frame t and head h, window position k ∈ {0, 1, 2} reads frame `t + k − 1`:
//!
//! ```text
//! w_k   = softmax_k( s[t+k−1, h] + rpe[h, k] )      over the in-range positions only
//! o[t, h·d + j] = Σ_k w_k · v[t+k−1, h·d + j]      d = C / H
//! ```
//!
//! Out-of-range positions (before the first or after the last frame) get weight exactly 0.
//! Flex path: one pass for the weights and the weighted sum; the backward pass computes ∂v, ∂s
//! and ∂rpe together from the stored weights.

use burn::prelude::*;
use burn::tensor::ops::PadMode;

/// Window size.
pub const WINDOW: usize = 3;

/// Logit of out-of-range positions in the reference formulation: its exp is exactly 0 in f32
/// and, unlike −∞, it cannot create NaNs in a backward pass.
const OUTSIDE: f32 = -1.0e30;

/// `o [B, F, C]` from `vs [B, F, C + H]` and `rpe [H, 3]` with `heads` = H heads.
///
/// # Panics
/// If the shapes do not fit (a caller bug).
pub fn window_attention(vs: Tensor<3>, rpe: Tensor<2>, heads: usize) -> Tensor<3> {
    let [_, _, width] = vs.dims();
    assert!(
        heads > 0 && width > heads && (width - heads).is_multiple_of(heads),
        "window_attention: width {width}, {heads} heads"
    );
    assert_eq!(rpe.dims(), [heads, WINDOW], "window_attention: rpe shape");
    #[cfg(feature = "flex")]
    if let Some(o) = fast::window_attention(&vs, &rpe, heads) {
        return o;
    }
    window_attention_reference(vs, rpe, heads)
}

/// The same operation in generic Burn ops (fallback and test oracle).
pub fn window_attention_reference(vs: Tensor<3>, rpe: Tensor<2>, heads: usize) -> Tensor<3> {
    let [b, f, width] = vs.dims();
    let (h, c) = (heads, width - heads);
    let d = c / h;
    let v = vs.clone().narrow(2, 0, c);
    let sp = vs
        .narrow(2, c, h)
        .pad([(1, 1), (0, 0)], PadMode::Constant(OUTSIDE));
    let shifted: [Tensor<3>; WINDOW] = std::array::from_fn(|k| sp.clone().narrow(1, k, f));
    // The centre frame is always in range, so the max is finite.
    let max = shifted[0]
        .clone()
        .max_pair(shifted[1].clone())
        .max_pair(shifted[2].clone())
        .detach();
    let a: [Tensor<3>; WINDOW] = std::array::from_fn(|k| {
        let bias = rpe.clone().narrow(1, k, 1).reshape([1, 1, h]);
        (shifted[k].clone() - max.clone() + bias).exp()
    });
    let den = a[0].clone() + a[1].clone() + a[2].clone();
    let vp = v.pad([(1, 1), (0, 0)], PadMode::Constant(0.0));
    let mut o: Option<Tensor<4>> = None;
    for (k, ak) in a.into_iter().enumerate() {
        let wk = (ak / den.clone()).reshape([b, f, h, 1]);
        let term = vp.clone().narrow(1, k, f).reshape([b, f, h, d]) * wk;
        o = Some(match o {
            Some(acc) => acc + term,
            None => term,
        });
    }
    // WINDOW > 0, so the sum has a term.
    o.expect("window has positions").reshape([b, f, c])
}

/// The Flex fast path: forward kernel, backward kernel and the autodiff op tying them.
#[cfg(feature = "flex")]
mod fast {
    use super::*;
    use burn_autodiff::checkpoint::base::Checkpointer;
    use burn_autodiff::checkpoint::strategy::NoCheckpointing;
    use burn_autodiff::grads::Gradients;
    use burn_autodiff::ops::{Backward, Ops, OpsKind};
    use burn_flex::{Flex, FlexTensor};
    use multiversion::multiversion;
    use rayon::prelude::*;

    use crate::kernels::bridge::{self, Placement};
    use crate::kernels::fast_math::exp;
    use crate::kernels::flex_buf::{contiguous, tensor, values, zeros};

    /// The fast path, or None if the tensors are not all on Flex.
    pub(super) fn window_attention(
        vs: &Tensor<3>,
        rpe: &Tensor<2>,
        heads: usize,
    ) -> Option<Tensor<3>> {
        let inputs = [bridge::peek(vs), bridge::peek(rpe)];
        match bridge::placement(&inputs) {
            Placement::Flex => {
                let [vs, rpe] = inputs.map(bridge::into_flex);
                Some(bridge::from_flex(forward(vs, rpe, heads).0))
            }
            Placement::FlexAutodiff => {
                let [vs, rpe] = inputs.map(bridge::into_ad);
                Some(bridge::from_ad(autodiff(vs, rpe, heads)))
            }
            Placement::Other => None,
        }
    }

    /// Sizes of one call.
    #[derive(Clone, Copy, Debug)]
    struct Dims {
        b: usize,
        f: usize,
        c: usize,
        h: usize,
    }

    impl Dims {
        fn width(&self) -> usize {
            self.c + self.h
        }
    }

    /// What the backward pass needs.
    #[derive(Clone, Debug)]
    struct Saved {
        dims: Dims,
        vs: FlexTensor,
        /// Window weights `[B, F, H, 3]` (0 where out of range).
        w: Vec<f32>,
    }

    /// The source frame of window position k for output frame t, if in range.
    #[inline]
    fn source(t: usize, k: usize, f: usize) -> Option<usize> {
        (t + k).checked_sub(1).filter(|&s| s < f)
    }

    /// Output frames per task of the forward pass: one sequence (a sampling batch of
    /// one) is still spread over several threads (a 128-frame sequence makes 4 tasks).
    const ROWS_PER_TASK: usize = 32;

    /// Output rows `t0..` of one sequence: the window weights into `wrows` (`[rows, H, 3]`) and
    /// the weighted values into `orows` (`[rows, C]`, zeroed), from the sequence's `vsb`.
    #[multiversion(targets("x86_64+avx2+fma"))]
    fn attend_rows(
        orows: &mut [f32],
        wrows: &mut [f32],
        vsb: &[f32],
        rpev: &[f32],
        t0: usize,
        dims: Dims,
    ) {
        let Dims { f, c, h, .. } = dims;
        let width = dims.width();
        let d = c / h;
        for (i, orow) in orows.chunks_exact_mut(c).enumerate() {
            let t = t0 + i;
            let wt_row = &mut wrows[i * h * WINDOW..(i + 1) * h * WINDOW];
            for hi in 0..h {
                let mut logits = [f32::NEG_INFINITY; WINDOW];
                for (k, l) in logits.iter_mut().enumerate() {
                    if let Some(src) = source(t, k, f) {
                        *l = vsb[src * width + c + hi] + rpev[hi * WINDOW + k];
                    }
                }
                let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let mut e = [0f32; WINDOW];
                for k in 0..WINDOW {
                    if source(t, k, f).is_some() {
                        e[k] = exp(logits[k] - max);
                    }
                }
                let den = e[0] + e[1] + e[2];
                let wt = &mut wt_row[hi * WINDOW..(hi + 1) * WINDOW];
                for k in 0..WINDOW {
                    wt[k] = e[k] / den;
                }
            }
            for k in 0..WINDOW {
                let Some(src) = source(t, k, f) else { continue };
                let vrow = &vsb[src * width..src * width + c];
                for hi in 0..h {
                    let wk = wt_row[hi * WINDOW + k];
                    let range = hi * d..(hi + 1) * d;
                    for (acc, &v) in orow[range.clone()].iter_mut().zip(&vrow[range]) {
                        *acc += wk * v;
                    }
                }
            }
        }
    }

    fn forward(vs: FlexTensor, rpe: FlexTensor, heads: usize) -> (FlexTensor, Saved) {
        let vs = contiguous(vs);
        let rpe = contiguous(rpe);
        let shape = vs.layout().shape();
        let dims = Dims {
            b: shape[0],
            f: shape[1],
            c: shape[2] - heads,
            h: heads,
        };
        let Dims { b, f, c, h } = dims;
        let width = dims.width();
        let (vsv, rpev) = (values(&vs), values(&rpe));
        let mut w = zeros(b * f * h * WINDOW);
        let mut o = zeros(b * f * c);
        o.par_chunks_mut(f * c)
            .zip(w.par_chunks_mut(f * h * WINDOW))
            .zip(vsv.par_chunks(f * width))
            .for_each(|((ob, wb), vsb)| {
                ob.par_chunks_mut(ROWS_PER_TASK * c)
                    .zip(wb.par_chunks_mut(ROWS_PER_TASK * h * WINDOW))
                    .enumerate()
                    .for_each(|(j, (orows, wrows))| {
                        attend_rows(orows, wrows, vsb, rpev, j * ROWS_PER_TASK, dims);
                    });
            });
        (tensor(o, &[b, f, c]), Saved { dims, vs, w })
    }

    /// One sequence's ∂vs (accumulated into `gb`) and its ∂rpe `[H · 3]` partial sums.
    #[multiversion(targets("x86_64+avx2+fma"))]
    fn attend_sequence_grad(
        gb: &mut [f32],
        vsb: &[f32],
        gob: &[f32],
        wb: &[f32],
        dims: Dims,
    ) -> Vec<f64> {
        let Dims { f, c, h, .. } = dims;
        let width = dims.width();
        let d = c / h;
        let mut grpe = vec![0f64; h * WINDOW];
        for t in 0..f {
            let gorow = &gob[t * c..(t + 1) * c];
            for hi in 0..h {
                let range = hi * d..(hi + 1) * d;
                let wt = &wb[(t * h + hi) * WINDOW..(t * h + hi + 1) * WINDOW];
                let mut dw = [0f32; WINDOW];
                for (k, dwk) in dw.iter_mut().enumerate() {
                    if let Some(src) = source(t, k, f) {
                        let vrow = &vsb[src * width + range.start..src * width + range.end];
                        *dwk = gorow[range.clone()]
                            .iter()
                            .zip(vrow)
                            .map(|(a, b)| a * b)
                            .sum();
                    }
                }
                let mean = wt[0] * dw[0] + wt[1] * dw[1] + wt[2] * dw[2];
                for k in 0..WINDOW {
                    let Some(src) = source(t, k, f) else { continue };
                    let dl = wt[k] * (dw[k] - mean);
                    gb[src * width + c + hi] += dl;
                    grpe[hi * WINDOW + k] += f64::from(dl);
                    let wk = wt[k];
                    let gv = &mut gb[src * width + range.start..src * width + range.end];
                    for (g, &go) in gv.iter_mut().zip(&gorow[range.clone()]) {
                        *g += wk * go;
                    }
                }
            }
        }
        grpe
    }

    /// Gradients of (vs, rpe).
    fn backward(saved: &Saved, go: FlexTensor) -> (FlexTensor, FlexTensor) {
        let Dims { b, f, c, h } = saved.dims;
        let width = saved.dims.width();
        let go = contiguous(go);
        let (gov, vsv) = (values(&go), values(&saved.vs));
        let mut gvs = zeros(b * f * width);
        let partial: Vec<Vec<f64>> = gvs
            .par_chunks_mut(f * width)
            .zip(vsv.par_chunks(f * width))
            .zip(
                gov.par_chunks(f * c)
                    .zip(saved.w.par_chunks(f * h * WINDOW)),
            )
            .map(|((gb, vsb), (gob, wb))| attend_sequence_grad(gb, vsb, gob, wb, saved.dims))
            .collect();
        let mut grpe = vec![0f64; h * WINDOW];
        for p in partial {
            for (a, v) in grpe.iter_mut().zip(p) {
                *a += v;
            }
        }
        let grpe: Vec<f32> = grpe.into_iter().map(|v| v as f32).collect();
        (tensor(gvs, &[b, f, width]), tensor(grpe, &[h, WINDOW]))
    }

    #[derive(Debug)]
    struct WindowAttentionBackward;

    impl Backward<Flex, 2> for WindowAttentionBackward {
        type State = Saved;

        fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [pvs, prpe] = ops.parents;
            let go = grads.consume::<Flex>(&ops.node);
            let (gvs, grpe) = backward(&ops.state, go);
            for (parent, grad) in [(pvs, gvs), (prpe, grpe)] {
                if let Some(node) = parent {
                    grads.register::<Flex>(node.id, grad);
                }
            }
        }
    }

    fn autodiff(vs: bridge::AdTensor, rpe: bridge::AdTensor, heads: usize) -> bridge::AdTensor {
        let (vs, gvs) = vs.into_parts();
        let (rpe, grpe) = rpe.into_parts();
        match WindowAttentionBackward
            .prepare::<NoCheckpointing>([gvs, grpe])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (o, saved) = forward(vs, rpe, heads);
                prep.finish(saved, o)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(vs, rpe, heads).0),
        }
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{assert_close, grad_of, random};

    #[test]
    fn forward_matches_reference() {
        let dev = Device::flex();
        // (1, 70, ..): one sequence split into 3 tasks of rows, the last one short.
        for (b, f, h, d) in [(2, 5, 2, 4), (1, 1, 1, 3), (3, 2, 4, 8), (1, 70, 2, 4)] {
            let vs = random([b, f, h * d + h], &dev) * 2.0;
            let rpe = random([h, WINDOW], &dev);
            let got = window_attention(vs.clone(), rpe.clone(), h);
            let want = window_attention_reference(vs, rpe, h);
            assert_close("window_attention o", got, want, 1e-5);
        }
    }

    #[test]
    fn gradients_match_reference() {
        let dev = Device::flex().autodiff();
        for (b, f, h, d) in [(2, 5, 2, 4), (1, 1, 1, 3), (2, 7, 4, 8)] {
            let vs = (random([b, f, h * d + h], &dev) * 2.0)
                .detach()
                .require_grad();
            let rpe = random([h, WINDOW], &dev).require_grad();
            let r = random([b, f, h * d], &dev);
            let got = (window_attention(vs.clone(), rpe.clone(), h) * r.clone())
                .sum()
                .backward();
            let want = (window_attention_reference(vs.clone(), rpe.clone(), h) * r)
                .sum()
                .backward();
            assert_close(
                "window_attention dvs",
                grad_of(&vs, &got),
                grad_of(&vs, &want),
                1e-5,
            );
            if f > 1 {
                assert_close(
                    "window_attention drpe",
                    grad_of(&rpe, &got),
                    grad_of(&rpe, &want),
                    1e-5,
                );
            }
        }
    }
}
