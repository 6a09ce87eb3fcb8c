//! The QnA local-attention layer and its residual block (MODEL.md §2.5), on channels-last
//! `[B, F, C]` tensors. C = heads × head_dim; hidden channel c belongs to head `c / head_dim`.
//!
//! ```text
//! q̂_h     = query_h / (‖query_h‖ + 1e-6) / √head_dim        one learned query per head
//! s_h[t]  = q̂_h · (Wk_hᵀ u[:, t] + bk_h)                     depends on the key frame only
//! w_h[t,k] = softmax_k( s_h[t+k−1] + rpe_h[k] ),  k = 0,1,2   out-of-range frames weigh 0
//! o[c,t]  = Σ_k w_{h(c)}[t,k] · (W_v u)[c, t+k−1]
//! QnA(u)  = W_o o + b_o;   block(h) = h + QnA(GN(h))
//! ```
//!
//! Because q̂ is shared by all windows, `s` is computed once per frame with the query folded into
//! Wk (`Wk·q̂`, a `[C, H]` matrix), in the same GEMM as the values: `u·[W_vᵀ | Wk·q̂]`. The window
//! softmax and weighted sum are one fused op (`crate::kernels::window_attention`, which subtracts
//! the per-window maximum: allowed by MODEL.md §2.5; the reference does not).

use crate::kernels::conv_k3::inference_layout;
use crate::kernels::{Activation, linear, window_attention};
use burn::module::Param;
use burn::nn::conv::Conv1d;
use burn::nn::{GroupNorm, Initializer};
use burn::prelude::*;

use crate::channels_last::{bias_of, conv1, conv1_matrix, norm_act};
use crate::resblock::{group_norm, torch_conv};

/// Window size of the local attention (fixed at 3 in the reference's UNet).
pub const WINDOW: usize = crate::kernels::window_attention::WINDOW;

/// The fused QnA layer (reference `FusedQnA1d`, key prefix `….attention`).
#[derive(Module, Debug)]
pub struct QnA {
    /// `query [C]`: one learned query per head, concatenated.
    pub(crate) query: Param<Tensor<1>>,
    /// `Wk [C_in, C_hidden]`.
    pub(crate) wk: Param<Tensor<2>>,
    /// `Wk_bias [C_hidden]`.
    pub(crate) wk_bias: Param<Tensor<1>>,
    /// `rpe [H, WINDOW]` (the reference stores `[H, 1, 1, WINDOW]`); k = 0 is the previous frame.
    pub(crate) rpe: Param<Tensor<2>>,
    /// `to_v`: 1×1 conv C → C.
    pub(crate) to_v: Conv1d,
    /// `to_out`: 1×1 conv C → C.
    pub(crate) to_out: Conv1d,
    /// Number of heads H.
    pub(crate) num_heads: usize,
    /// Channels per head d.
    pub(crate) head_dim: usize,
    /// Inference only, set by [`Self::prepared_for_inference`]: the fused value-and-score
    /// projection `[C, C + H]` and its bias `[C + H]` ([`Self::fused_projection`]), computed
    /// once instead of at every forward. Not a parameter: a network that trains never has it.
    #[module(skip)]
    pub(crate) fused: Option<(Tensor<2>, Tensor<1>)>,
}

impl QnA {
    /// A freshly initialised layer: query, Wk ~ N(0, 1/head_dim); Wk_bias, rpe = 0; to_v and
    /// to_out PyTorch default (MODEL.md §2.6).
    pub fn new(num_heads: usize, head_dim: usize, device: &Device) -> Self {
        let c = num_heads * head_dim;
        let std = (1.0 / head_dim as f64).sqrt();
        let normal = Initializer::Normal { mean: 0.0, std };
        Self {
            query: normal.init([c], device),
            wk: normal.init([c, c], device),
            wk_bias: Initializer::Zeros.init([c], device),
            rpe: Initializer::Zeros.init([num_heads, WINDOW], device),
            to_v: torch_conv(c, c, 1, device),
            to_out: torch_conv(c, c, 1, device),
            num_heads,
            head_dim,
            fused: None,
        }
    }

    /// This layer with [`Self::fused_projection`] computed once and kept, and its output
    /// projection's weight in [`inference_layout`] (read in place, see
    /// [`conv1_matrix`]), for a network that only samples (its parameters must not change
    /// afterwards).
    pub(crate) fn prepared_for_inference(mut self) -> Self {
        self.fused = Some(self.fused_projection());
        self.to_out.weight = self.to_out.weight.map(inference_layout);
        self
    }

    /// The key-score projection with the query folded in: `M [C, H]` and bias `[H]`, so that
    /// `s[t, h] = u[t]·M[:, h] + bias[h]`.
    fn score_projection(&self) -> (Tensor<2>, Tensor<1>) {
        let (h, d) = (self.num_heads, self.head_dim);
        let c = h * d;
        let q = self.query.val().reshape([h, d]);
        let norm = q.clone().square().sum_dim(1).sqrt(); // [H, 1]
        let q_hat = q / (norm + 1e-6) / (d as f64).sqrt(); // [H, d]
        // M[i, h] = Σ_j Wk[i, h·d + j] · q̂[h, j].
        let m = (self.wk.val().reshape([c, h, d]) * q_hat.clone().reshape([1, h, d]))
            .sum_dim(2)
            .reshape([c, h]);
        let bias = (self.wk_bias.val().reshape([h, d]) * q_hat)
            .sum_dim(1)
            .reshape([h]);
        (m, bias)
    }

    /// The values and the key scores as one projection: `[W_vᵀ | Wk·q̂]` `[C, C + H]` and its
    /// bias `[C + H]`.
    fn fused_projection(&self) -> (Tensor<2>, Tensor<1>) {
        let (m, score_bias) = self.score_projection();
        let w = Tensor::cat(vec![conv1_matrix(&self.to_v), m], 1);
        let bias = Tensor::cat(vec![bias_of(&self.to_v), score_bias], 0);
        (w, bias)
    }

    /// `QnA(u)`: `u [B, F, C]` (already GroupNorm'd) → `[B, F, C]`.
    pub fn forward(&self, u: Tensor<3>) -> Tensor<3> {
        self.forward_plus(u, None)
    }

    /// `QnA(u) + residual`, the add fused into the output projection.
    pub(crate) fn forward_plus(&self, u: Tensor<3>, residual: Option<Tensor<3>>) -> Tensor<3> {
        let (w, bias) = match &self.fused {
            Some(fused) => fused.clone(),
            None => self.fused_projection(),
        };
        // Values and key scores in one GEMM: [B·F, C] × [C, C + H].
        let vs = linear(u, w, bias, None);
        let attended = window_attention(vs, self.rpe.val(), self.num_heads);
        conv1(&self.to_out, attended, residual)
    }
}

/// The attention block (reference `AttentionBlock`, key prefix e.g. `input_blocks.1.1`):
/// `out = h + QnA(GN(h))`, no projection after and no zero init.
#[derive(Module, Debug)]
pub struct QnaBlock {
    /// `norm`: GroupNorm(C).
    pub(crate) norm: GroupNorm,
    /// `attention`: the QnA layer.
    pub(crate) attention: QnA,
}

impl QnaBlock {
    /// A freshly initialised block.
    pub fn new(num_heads: usize, head_dim: usize, groups: usize, device: &Device) -> Self {
        Self {
            norm: group_norm(groups, num_heads * head_dim, device),
            attention: QnA::new(num_heads, head_dim, device),
        }
    }

    /// This block with its QnA layer prepared for sampling ([`QnA::prepared_for_inference`]).
    pub(crate) fn prepared_for_inference(mut self) -> Self {
        self.attention = self.attention.prepared_for_inference();
        self
    }

    /// The attention term alone, `QnA(GN(h))` (the reference's `in1_qna_core`), `[B, F, C]`.
    pub fn core(&self, h: Tensor<3>) -> Tensor<3> {
        self.attention
            .forward(norm_act(&self.norm, h, Activation::Identity))
    }

    /// `h + QnA(GN(h))` for `h [B, F, C]`.
    pub fn forward(&self, h: Tensor<3>) -> Tensor<3> {
        let u = norm_act(&self.norm, h.clone(), Activation::Identity);
        self.attention.forward_plus(u, Some(h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_into_vec::<f32>().unwrap()
    }

    fn random_param<const D: usize>(shape: [usize; D], dev: &Device) -> Param<Tensor<D>> {
        Param::from_tensor(Tensor::random(shape, Distribution::Normal(0.0, 0.7), dev))
    }

    /// The QnA layer written out per frame and window on the host, straight from MODEL.md §2.5
    /// (plain softmax over the in-range window positions).
    fn naive(layer: &QnA, u: &[f32], b: usize, f: usize) -> Vec<f32> {
        let (h, d) = (layer.num_heads, layer.head_dim);
        let c = h * d;
        let q = host(layer.query.val());
        let wk = host(layer.wk.val()); // [in, hidden]
        let bk = host(layer.wk_bias.val());
        let rpe = host(layer.rpe.val()); // [H, 3]
        let wv = host(layer.to_v.weight.val()); // [out, in, 1]
        let bv = host(layer.to_v.bias.as_ref().unwrap().val());
        let wo = host(layer.to_out.weight.val());
        let bo = host(layer.to_out.bias.as_ref().unwrap().val());
        let at = |bi: usize, ch: usize, t: usize| u[(bi * c + ch) * f + t];
        let mut out = vec![0f32; b * c * f];
        for bi in 0..b {
            let mut s = vec![0f64; h * f];
            let mut v = vec![0f64; c * f];
            for t in 0..f {
                for hd in 0..h {
                    let qh = &q[hd * d..(hd + 1) * d];
                    let norm = qh.iter().map(|x| (x * x) as f64).sum::<f64>().sqrt();
                    let mut acc = 0f64;
                    for (j, &qj) in qh.iter().enumerate() {
                        let hid = hd * d + j;
                        let mut k = bk[hid] as f64;
                        for i in 0..c {
                            k += wk[i * c + hid] as f64 * at(bi, i, t) as f64;
                        }
                        acc += qj as f64 / (norm + 1e-6) / (d as f64).sqrt() * k;
                    }
                    s[hd * f + t] = acc;
                }
                for o in 0..c {
                    let mut acc = bv[o] as f64;
                    for i in 0..c {
                        acc += wv[o * c + i] as f64 * at(bi, i, t) as f64;
                    }
                    v[o * f + t] = acc;
                }
            }
            let mut o = vec![0f64; c * f];
            for t in 0..f {
                for hd in 0..h {
                    let window: Vec<(usize, f64)> = (0..WINDOW)
                        .filter_map(|k| {
                            let src = (t + k).checked_sub(1).filter(|&p| p < f)?;
                            Some((src, s[hd * f + src] + rpe[hd * WINDOW + k] as f64))
                        })
                        .collect();
                    let z: f64 = window.iter().map(|(_, l)| l.exp()).sum();
                    for j in 0..d {
                        let ch = hd * d + j;
                        o[ch * f + t] = window
                            .iter()
                            .map(|&(src, l)| l.exp() / z * v[ch * f + src])
                            .sum();
                    }
                }
            }
            for t in 0..f {
                for oc in 0..c {
                    let mut acc = bo[oc] as f64;
                    for i in 0..c {
                        acc += wo[oc * c + i] as f64 * o[i * f + t];
                    }
                    out[(bi * c + oc) * f + t] = acc as f32;
                }
            }
        }
        out
    }

    #[test]
    fn qna_equals_explicit_window_softmax() {
        let dev = Device::flex();
        let (heads, d) = (2, 4);
        let mut layer = QnA::new(heads, d, &dev);
        // Non-zero bias and position terms, so every parameter is exercised.
        layer.wk_bias = random_param([heads * d], &dev);
        layer.rpe = random_param([heads, WINDOW], &dev);
        layer.query = random_param([heads * d], &dev);
        for f in [1, 2, 5] {
            let u = Tensor::<3>::random([2, heads * d, f], Distribution::Normal(0.0, 1.5), &dev);
            let host_u = host(u.clone());
            let got = host(layer.forward(u.swap_dims(1, 2)).swap_dims(1, 2));
            let want = naive(&layer, &host_u, 2, f);
            let err = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            let scale = want.iter().map(|v| v.abs()).fold(0f32, f32::max);
            println!("QnA F={f}: max abs err {err:.3e} (max |ref| {scale:.3e})");
            assert!(scale > 0.1, "test must produce non-trivial outputs");
            assert!(err < 1e-5 * scale.max(1.0), "F={f}: {err:e}");
        }
    }
}
