//! The QnA-UNet (MODEL.md §2.2): one input conv, ResBlock+QnA, ResBlock+QnA, a single long skip
//! (concat `[current, skip]`), ResBlock+QnA, then GN → SiLU → zero conv. No down/upsampling.
//!
//! The interface is `[B, C, F]`, channels first, time last, like the reference. Inside, the
//! network runs channels last (`[B, F, C]`, one transpose at each end) so that every convolution
//! is a GEMM over frames and GroupNorm+SiLU are fused (see `crate::channels_last`). An odd F gets
//! one zero frame appended before the first conv (it takes part in every GroupNorm) and the output
//! is cropped back, as in the reference. The output is the x0 prediction.

use crate::kernels::{Activation, concat_channels};
use burn::module::{ModuleVisitor, Param};
use burn::nn::GroupNorm;
use burn::nn::conv::Conv1d;
use burn::prelude::*;
use burn::tensor::activation::silu;
use burn::tensor::ops::PadMode;

use crate::channels_last::{conv3, norm_act};
use crate::config::UNetConfig;
use crate::embedding::{TimestepEmbedding, sinusoid};
use crate::qna::QnaBlock;
use crate::resblock::{ResBlock, group_norm, torch_conv, zero_conv};

/// The SinMDM network. Build it with [`UNetConfig::init`].
#[derive(Module, Debug)]
pub struct UNet {
    /// `time_embed`.
    pub(crate) time_embed: TimestepEmbedding,
    /// `input_blocks.0.0`: Conv1d C → width, k3.
    pub(crate) input_conv: Conv1d,
    /// `input_blocks.1.0`.
    pub(crate) in1_res: ResBlock,
    /// `input_blocks.1.1`.
    pub(crate) in1_attn: QnaBlock,
    /// `output_blocks.0.0`.
    pub(crate) out0_res: ResBlock,
    /// `output_blocks.0.1`.
    pub(crate) out0_attn: QnaBlock,
    /// `output_blocks.1.0` (2·width → width, with a 1×1 skip conv).
    pub(crate) out1_res: ResBlock,
    /// `output_blocks.1.1`.
    pub(crate) out1_attn: QnaBlock,
    /// `out.0`: GroupNorm(width).
    pub(crate) out_norm: GroupNorm,
    /// `out.2`: Conv1d width → C, k3, zero-initialised.
    pub(crate) out_conv: Conv1d,
    /// The shape this network was built with (not a parameter).
    #[module(skip)]
    pub(crate) config: UNetConfig,
}

/// Activations of one forward pass, for parity tests against the reference
/// (`unet_c174/intermediates.safetensors`). F' is F rounded up to even.
#[derive(Debug, Clone)]
pub struct Intermediates {
    /// Cos-first sinusoid of t, `[B, width]`.
    pub temb_sinusoid: Tensor<2>,
    /// Timestep embedding, `[B, time_embed_dim]`.
    pub emb: Tensor<2>,
    /// Input conv output, `[B, width, F']`.
    pub h0: Tensor<3>,
    /// `input_blocks.1.0` ResBlock output, `[B, width, F']`.
    pub in1_res: Tensor<3>,
    /// `QnA(GN(in1_res))`, before the residual add, `[B, width, F']`.
    pub in1_qna_core: Tensor<3>,
    /// `input_blocks.1` output, `[B, width, F']`.
    pub h1: Tensor<3>,
    /// `output_blocks.0` output, `[B, width, F']`.
    pub h2: Tensor<3>,
    /// `output_blocks.1` output, `[B, width, F']`.
    pub h3: Tensor<3>,
    /// Output before the crop to F, `[B, C, F']`.
    pub out_padded: Tensor<3>,
}

/// What a forward pass takes from its timesteps: every ResBlock's `[scale | shift]`
/// `[B, 2·width]` (`emb_layers` of SiLU(time_embed(sinusoid(t))), in block order). It depends
/// on t alone, so a sampler that knows its timesteps computes them all in one batch
/// ([`UNet::conditioning`]) instead of reading the embedding's weights again at every step.
#[derive(Clone, Debug)]
pub struct Conditioning {
    scale_shift: [Tensor<2>; 3],
}

impl Conditioning {
    /// Number of timesteps (rows).
    pub fn len(&self) -> usize {
        self.scale_shift[0].dims()[0]
    }

    /// Whether it holds no timestep.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row `i` (the i-th timestep) for a batch of `n` items at that timestep.
    ///
    /// # Panics
    /// If `i` is out of range (a caller bug).
    pub fn row(&self, i: usize, n: usize) -> Conditioning {
        assert!(i < self.len(), "conditioning row {i} of {}", self.len());
        Conditioning {
            scale_shift: self.scale_shift.clone().map(|ss| {
                let [_, w] = ss.dims();
                ss.narrow(0, i, 1).expand([n, w])
            }),
        }
    }
}

impl UNet {
    /// A freshly initialised network; prefer [`UNetConfig::init`], which validates `config`.
    pub(crate) fn new(config: UNetConfig, device: &Device) -> Self {
        let (c, w, e, g) = (
            config.in_channels,
            config.model_channels,
            config.time_embed_dim,
            config.groups,
        );
        let res = |cin: usize, dilation: usize| {
            ResBlock::new(cin, w, e, g, config.dropout, dilation, device)
        };
        let [d0, d1, d2] = config.dilations;
        let attn = || QnaBlock::new(config.num_heads, config.head_dim, g, device);
        Self {
            time_embed: TimestepEmbedding::new(w, e, device),
            input_conv: torch_conv(c, w, 3, device),
            in1_res: res(w, d0),
            in1_attn: attn(),
            out0_res: res(w, d1),
            out0_attn: attn(),
            out1_res: res(2 * w, d2),
            out1_attn: attn(),
            out_norm: group_norm(g, w, device),
            out_conv: zero_conv(w, c, 3, device),
            config,
        }
    }

    /// Draws every parameter now, in field order. Burn initialises parameters lazily (on first
    /// use), which would tie the initial weights to whatever random draws happen before the first
    /// forward, and lets clones of a fresh model share uninitialised state (STACK.md §4 gotcha 1).
    pub(crate) fn materialize(self) -> Self {
        struct Touch;
        impl ModuleVisitor for Touch {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                let _ = p.val();
            }
        }
        self.visit(&mut Touch);
        self
    }

    /// The same network with its convolution weights (kernel 3 and 1×1) stored in
    /// [`inference_layout`](crate::kernels::conv_k3::inference_layout), which the CPU sampling
    /// path reads as its GEMM operand in place instead of re-laying every weight out at every
    /// step, and with each QnA layer's fused projection computed once
    /// ([`QnA::prepared_for_inference`](crate::qna::QnA)). Outputs and the saved form are
    /// unchanged. Only for a network that samples and never trains again (`NetworkDenoiser`
    /// makes one): the QnA projections are a cache of the parameters, not parameters.
    pub(crate) fn prepared_for_inference(mut self) -> Self {
        use crate::kernels::conv_k3::inference_layout;
        let prepare = |mut conv: Conv1d| {
            conv.weight = conv.weight.map(inference_layout);
            conv
        };
        self.input_conv = prepare(self.input_conv);
        self.out_conv = prepare(self.out_conv);
        for block in [&mut self.in1_res, &mut self.out0_res, &mut self.out1_res] {
            block.in_conv = prepare(block.in_conv.clone());
            block.out_conv = prepare(block.out_conv.clone());
            block.skip = block.skip.take().map(prepare);
        }
        self.in1_attn = self.in1_attn.prepared_for_inference();
        self.out0_attn = self.out0_attn.prepared_for_inference();
        self.out1_attn = self.out1_attn.prepared_for_inference();
        self
    }

    /// The configuration this network was built with.
    pub fn config(&self) -> &UNetConfig {
        &self.config
    }

    /// Predicts x0. `x [B, C, F]` (any F ≥ 1), `t [B]` Int diffusion step indices 0..999.
    /// Returns `[B, C, F]`.
    ///
    /// # Panics
    /// If C differs from `config().in_channels` or `t` does not have B entries (shape bugs of
    /// the caller, not data errors).
    pub fn forward(&self, x: Tensor<3>, t: Tensor<1, Int>) -> Tensor<3> {
        self.run(x, t, false).0
    }

    /// [`Self::forward`] that also returns every intermediate activation the reference vectors
    /// record. Meant for parity tests; it costs only a few extra handles.
    pub fn forward_with_intermediates(
        &self,
        x: Tensor<3>,
        t: Tensor<1, Int>,
    ) -> (Tensor<3>, Intermediates) {
        let (y, inter) = self.run(x, t, true);
        // `run` always records when asked to.
        (y, inter.expect("intermediates recorded"))
    }

    /// The [`Conditioning`] of timesteps `t [B]` (Int diffusion step indices 0..999).
    pub fn conditioning(&self, t: Tensor<1, Int>) -> Conditioning {
        let emb = self
            .time_embed
            .forward_sinusoid(sinusoid(t, self.config.model_channels));
        self.conditioning_of(silu(emb))
    }

    fn conditioning_of(&self, emb_silu: Tensor<2>) -> Conditioning {
        Conditioning {
            scale_shift: [&self.in1_res, &self.out0_res, &self.out1_res]
                .map(|block| block.scale_shift(emb_silu.clone())),
        }
    }

    /// [`Self::forward`] with the timesteps' precomputed [`Conditioning`] (one row per item).
    ///
    /// # Panics
    /// If C differs from `config().in_channels` or `cond` does not have B rows (shape bugs of
    /// the caller).
    pub fn forward_conditioned(&self, x: Tensor<3>, cond: &Conditioning) -> Tensor<3> {
        self.run_conditioned(x, cond, None).0
    }

    fn run(
        &self,
        x: Tensor<3>,
        t: Tensor<1, Int>,
        record: bool,
    ) -> (Tensor<3>, Option<Intermediates>) {
        let [batch, _, _] = x.dims();
        assert_eq!(t.dims(), [batch], "t must have one step per batch item");
        let temb_sinusoid = sinusoid(t, self.config.model_channels);
        let emb = self.time_embed.forward_sinusoid(temb_sinusoid.clone());
        let cond = self.conditioning_of(silu(emb.clone()));
        self.run_conditioned(x, &cond, record.then_some((temb_sinusoid, emb)))
    }

    /// The network after the timestep embedding; records the intermediates when given the
    /// embedding's own (sinusoid, emb) to record with them.
    fn run_conditioned(
        &self,
        x: Tensor<3>,
        cond: &Conditioning,
        record: Option<(Tensor<2>, Tensor<2>)>,
    ) -> (Tensor<3>, Option<Intermediates>) {
        let [batch, channels, frames] = x.dims();
        assert_eq!(
            channels, self.config.in_channels,
            "UNet built for {} channels got {channels}",
            self.config.in_channels
        );
        assert_eq!(cond.len(), batch, "one conditioning row per batch item");
        let x = if frames % 2 == 1 {
            x.pad([(0, 1)], PadMode::Constant(0.0))
        } else {
            x
        };
        let [ss_in1, ss_out0, ss_out1] = cond.scale_shift.clone();

        // Channels last from here on.
        let h0 = conv3(&self.input_conv, x.swap_dims(1, 2));
        let in1_res = self.in1_res.forward_scale_shift(h0.clone(), ss_in1);
        let (h1, in1_qna_core) = if record.is_some() {
            let core = self.in1_attn.core(in1_res.clone());
            (in1_res.clone() + core.clone(), Some(core))
        } else {
            (self.in1_attn.forward(in1_res.clone()), None)
        };
        let h2 = self
            .out0_attn
            .forward(self.out0_res.forward_scale_shift(h1.clone(), ss_out0));
        let cat = concat_channels(h2.clone(), h0.clone());
        let h3 = self
            .out1_attn
            .forward(self.out1_res.forward_scale_shift(cat, ss_out1));
        let out = conv3(
            &self.out_conv,
            norm_act(&self.out_norm, h3.clone(), Activation::Silu),
        );
        // Back to channels first.
        let out_padded = out.swap_dims(1, 2);
        let y = if frames % 2 == 1 {
            out_padded.clone().narrow(2, 0, frames)
        } else {
            out_padded.clone()
        };
        let cf = |t: Tensor<3>| t.swap_dims(1, 2);
        let inter = match (record, in1_qna_core) {
            (Some((temb_sinusoid, emb)), Some(in1_qna_core)) => Some(Intermediates {
                temb_sinusoid,
                emb,
                h0: cf(h0),
                in1_res: cf(in1_res),
                in1_qna_core: cf(in1_qna_core),
                h1: cf(h1),
                h2: cf(h2),
                h3: cf(h3),
                out_padded,
            }),
            _ => None,
        };
        (y, inter)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn paper_network_has_reference_param_count() {
        let dev = Device::flex();
        for c in [174, 189] {
            let cfg = UNetConfig::paper(c);
            let net = cfg.init(&dev).unwrap();
            assert_eq!(net.num_params(), cfg.num_params());
            assert_eq!(net.num_params(), 4_995_108 + 1537 * c);
        }
        assert_eq!(
            UNetConfig::paper(174).init(&dev).unwrap().num_params(),
            5_262_546
        );
    }

    #[test]
    fn init_draws_every_parameter_eagerly() {
        struct Lazy(usize, usize);
        impl ModuleVisitor for Lazy {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                self.0 += 1;
                self.1 += usize::from(!p.is_initialized());
            }
        }
        let net = UNetConfig::paper(7)
            .with_width(32)
            .init(&Device::flex())
            .unwrap();
        let mut lazy = Lazy(0, 0);
        net.visit(&mut lazy);
        assert_eq!((lazy.0, lazy.1), (72, 0));
    }

    /// The prepared network (weights re-laid, QnA projections cached) computes the same
    /// function, on the im2col path (80 rows) and on Winograd's (512).
    #[test]
    fn preparing_for_inference_keeps_the_output() {
        struct Randomize;
        impl burn::module::ModuleMapper for Randomize {
            fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
                p.map(|t| Tensor::random(t.dims(), Distribution::Normal(0.0, 0.2), &t.device()))
            }
        }
        let dev = Device::flex();
        let net = UNetConfig::paper(12)
            .with_width(64)
            .init(&dev)
            .unwrap()
            .map(&mut Randomize);
        let prepared = net.clone().prepared_for_inference();
        for (batch, frames) in [(2, 40), (8, 64)] {
            let x = Tensor::<3>::random([batch, 12, frames], Distribution::Normal(0.0, 1.0), &dev);
            let t =
                Tensor::<1, Int>::from_data(TensorData::new(vec![500i64; batch], [batch]), &dev);
            let want = net
                .forward(x.clone(), t.clone())
                .into_data()
                .try_into_vec::<f32>()
                .unwrap();
            let got = prepared
                .forward(x, t)
                .into_data()
                .try_into_vec::<f32>()
                .unwrap();
            let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
            let err = want
                .iter()
                .zip(&got)
                .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(scale > 0.1, "outputs too small to compare: {scale}");
            assert!(err <= 1e-5 * scale, "B{batch} F{frames}: {err} vs {scale}");
        }
    }

    #[test]
    fn fresh_network_outputs_exact_zero() {
        let dev = Device::flex();
        let net = UNetConfig::paper(12).with_width(64).init(&dev).unwrap();
        for frames in [1, 6, 7] {
            let x = Tensor::<3>::random([2, 12, frames], Distribution::Normal(0.0, 1.0), &dev);
            let t = Tensor::<1, Int>::from_data(TensorData::new(vec![3i64, 998], [2]), &dev);
            let y = net.forward(x, t);
            assert_eq!(y.dims(), [2, 12, frames]);
            let v = y.into_data().try_into_vec::<f32>().unwrap();
            assert!(v.iter().all(|&e| e == 0.0), "fresh net must output 0");
        }
    }

    #[test]
    fn safetensors_store_round_trip() {
        use burn::store::{ModuleSnapshot, SafetensorsStore};
        let dev = Device::flex();
        let cfg = UNetConfig::paper(5).with_width(32);
        let mut a = cfg.init(&dev).unwrap();
        // Make the output non-zero so the comparison means something.
        a.out_conv.weight = burn::module::Param::from_tensor(Tensor::random(
            [5, 32, 3],
            Distribution::Normal(0.0, 0.1),
            &dev,
        ));
        let mut store = SafetensorsStore::from_bytes(None);
        a.save_into(&mut store).unwrap();
        let bytes = store.get_bytes().unwrap();
        let mut b = cfg.init(&dev).unwrap();
        let result = b
            .load_from(&mut SafetensorsStore::from_bytes(Some(bytes)))
            .unwrap();
        assert!(result.errors.is_empty() && result.missing.is_empty());
        assert_eq!(result.applied.len(), 72);
        let x = Tensor::<3>::random([2, 5, 9], Distribution::Normal(0.0, 1.0), &dev);
        let t = Tensor::<1, Int>::from_data(TensorData::new(vec![1i64, 500], [2]), &dev);
        let ya = a
            .forward(x.clone(), t.clone())
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        let yb = b.forward(x, t).into_data().try_into_vec::<f32>().unwrap();
        assert!(ya.iter().any(|&v| v != 0.0));
        assert_eq!(ya, yb);
    }

    #[test]
    fn backward_reaches_every_parameter() {
        use burn::module::{ModuleVisitor, Param};
        let dev = Device::flex().autodiff();
        let cfg = UNetConfig::paper(4).with_width(32);
        let mut net = cfg.init(&dev).unwrap();
        net.out_conv.weight = Param::from_tensor(Tensor::random(
            [4, 32, 3],
            Distribution::Normal(0.0, 0.1),
            &dev,
        ));
        for block in [&mut net.in1_res, &mut net.out0_res, &mut net.out1_res] {
            block.out_conv.weight = Param::from_tensor(Tensor::random(
                [32, 32, 3],
                Distribution::Normal(0.0, 0.1),
                &dev,
            ));
        }
        let x = Tensor::<3>::random([2, 4, 8], Distribution::Normal(0.0, 1.0), &dev);
        let t = Tensor::<1, Int>::from_data(TensorData::new(vec![3i64, 700], [2]), &dev);
        let loss = net.forward(x, t).square().mean();
        let grads = loss.backward();
        struct Check<'a> {
            grads: &'a burn::tensor::Gradients,
            connected: usize,
            with_grad: usize,
            total: usize,
        }
        impl ModuleVisitor for Check<'_> {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                self.total += 1;
                if let Some(g) = p.val().grad(self.grads) {
                    let g = g.into_data().try_into_vec::<f32>().unwrap();
                    assert!(g.iter().all(|v| v.is_finite()));
                    self.connected += 1;
                    if g.iter().any(|&v| v != 0.0) {
                        self.with_grad += 1;
                    }
                }
            }
        }
        let mut check = Check {
            grads: &grads,
            connected: 0,
            with_grad: 0,
            total: 0,
        };
        net.visit(&mut check);
        assert_eq!(check.total, 72);
        // Every tensor is in the graph and gets a gradient tensor.
        assert_eq!(check.connected, 72);
        // All of them non-zero, except that a QnA key bias adds the same logit q·b_k to every
        // window position, which the softmax cancels: its gradient is zero up to rounding and
        // now and then exactly zero (one per QnA block at most).
        assert!(
            check.with_grad >= 72 - 3,
            "{} of 72 tensors got a non-zero gradient",
            check.with_grad
        );
    }
}
