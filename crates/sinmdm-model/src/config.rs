//! Hyper-parameters of the QnA-UNet (MODEL.md §2.1). [`UNetConfig::paper`] is the paper's network;
//! [`UNetConfig::with_width`] gives narrower/wider variants (tiny ones for tests).

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::kernels::conv_k3::{Algorithm, winograd_work};
use crate::qna::WINDOW;
use crate::unet::UNet;

/// The network's shape. All widths are channel counts; the network is fully convolutional in
/// time, so no frame count appears here.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct UNetConfig {
    /// Motion channels C (174 for the Mixamo layout).
    pub in_channels: usize,
    /// Hidden width (256 in the paper).
    pub model_channels: usize,
    /// QnA heads (4 in the paper).
    pub num_heads: usize,
    /// Channels per QnA head (64 in the paper); `num_heads · head_dim = model_channels`.
    pub head_dim: usize,
    /// Width of the timestep embedding (4 × model_channels).
    pub time_embed_dim: usize,
    /// ResBlock dropout probability during training (0.5).
    pub dropout: f64,
    /// GroupNorm groups (32).
    pub groups: usize,
    /// Dilation of the second (output) k=3 convolution of each of the three ResBlocks, in block
    /// order; `[1, 1, 1]` is the paper's network (receptive field 23 frames, MODEL.md §2.8).
    /// Dilations widen the receptive field to `23 + 2·Σ(d − 1)` frames without adding
    /// parameters; the parameter layout and model files do not change.
    #[serde(default = "paper_dilations")]
    pub dilations: [usize; 3],
}

fn paper_dilations() -> [usize; 3] {
    [1, 1, 1]
}

impl UNetConfig {
    /// The paper's network for `in_channels` motion channels (5,262,546 parameters at C = 174).
    pub fn paper(in_channels: usize) -> Self {
        Self {
            in_channels,
            model_channels: 256,
            num_heads: 4,
            head_dim: 64,
            time_embed_dim: 1024,
            dropout: 0.5,
            groups: 32,
            dilations: paper_dilations(),
        }
    }

    /// The same network at hidden width `model_channels`: head_dim stays 64, so heads =
    /// width / 64 (widths below 64 get one head of the full width); time_embed = 4·width;
    /// groups stay 32, so the width must be a multiple of 32 (checked by [`Self::validate`]).
    pub fn with_width(self, model_channels: usize) -> Self {
        let (num_heads, head_dim) = if model_channels >= 64 {
            (model_channels / 64, 64)
        } else {
            (1, model_channels)
        };
        Self {
            model_channels,
            num_heads,
            head_dim,
            time_embed_dim: 4 * model_channels,
            ..self
        }
    }

    /// Checks that the settings describe a buildable network.
    pub fn validate(&self) -> Result<()> {
        let fail = |msg: String| Err(Error::Config(msg));
        if self.in_channels == 0 {
            return fail("in_channels must be at least 1".into());
        }
        if self.model_channels == 0 || !self.model_channels.is_multiple_of(2) {
            return fail(format!(
                "model_channels must be even and positive, got {}",
                self.model_channels
            ));
        }
        if self.groups == 0 || !self.model_channels.is_multiple_of(self.groups) {
            return fail(format!(
                "model_channels {} is not a multiple of groups {}",
                self.model_channels, self.groups
            ));
        }
        if self.num_heads == 0 || self.num_heads * self.head_dim != self.model_channels {
            return fail(format!(
                "num_heads {} × head_dim {} must equal model_channels {}",
                self.num_heads, self.head_dim, self.model_channels
            ));
        }
        if self.time_embed_dim == 0 {
            return fail("time_embed_dim must be at least 1".into());
        }
        if self.dilations.iter().any(|&d| d == 0 || d > 64) {
            return fail(format!(
                "dilations must lie in 1..=64, got {:?}",
                self.dilations
            ));
        }
        if !self.dropout.is_finite() || !(0.0..1.0).contains(&self.dropout) {
            return fail(format!("dropout must lie in [0, 1), got {}", self.dropout));
        }
        Ok(())
    }

    /// Builds a freshly initialised network (MODEL.md §2.6) on `device`. Its output is exactly 0.
    pub fn init(&self, device: &Device) -> Result<UNet> {
        self.validate()?;
        Ok(UNet::new(self.clone(), device).materialize())
    }

    /// The parameter count, from the formulas of MODEL.md §2.7
    /// (P(C) = 4,995,108 + 1,537·C for the paper's widths).
    pub fn num_params(&self) -> usize {
        let (c, w, e, h) = (
            self.in_channels,
            self.model_channels,
            self.time_embed_dim,
            self.num_heads,
        );
        let conv = |cin: usize, cout: usize, k: usize| cin * cout * k + cout;
        let gn = |ch: usize| 2 * ch;
        let time_embed = conv(w, e, 1) + conv(e, e, 1);
        let resblock = |cin: usize| {
            gn(cin)
                + conv(cin, w, 3)
                + conv(e, 2 * w, 1)
                + gn(w)
                + conv(w, w, 3)
                + if cin != w { conv(cin, w, 1) } else { 0 }
        };
        let qna = gn(w) + w + w * w + w + h * WINDOW + 2 * conv(w, w, 1);
        time_embed
            + conv(c, w, 3)
            + resblock(w)
            + resblock(w)
            + resblock(2 * w)
            + 3 * qna
            + gn(w)
            + conv(w, c, 3)
    }
}

impl UNetConfig {
    /// The temporal receptive field in frames: ±1 for each k=3 conv, ±d for a dilated one, ±1
    /// per QnA window (23 for the paper's network).
    pub fn receptive_field(&self) -> usize {
        let half = 1 + self.dilations.iter().map(|d| 1 + d).sum::<usize>() + 3 + 1;
        2 * half + 1
    }

    /// Multiply-adds of one forward pass that grow with the frame count, per frame: every
    /// convolution and projection, plus the QnA window logits and weighted sums (GroupNorm, SiLU
    /// and the other elementwise work are not counted: they are memory-bound, not arithmetic).
    pub fn forward_macs_per_frame(&self) -> usize {
        let (c, w) = (self.in_channels, self.model_channels);
        let resblock = |cin: usize| 3 * cin * w + 3 * w * w + if cin != w { cin * w } else { 0 };
        // Key, value and output projections; logits q·k and the weighted value sum over the window.
        let qna = 3 * w * w + 2 * WINDOW * w;
        3 * c * w + resblock(w) + resblock(w) + resblock(2 * w) + 3 * qna + 3 * w * c
    }

    /// The kernel-3 convolutions of one forward pass: multiply-adds per frame and dilation each
    /// (input conv, each ResBlock's two convs — the second one dilated —, output conv).
    fn k3_convs(&self) -> [(usize, usize); 8] {
        let (c, w) = (self.in_channels, self.model_channels);
        let [d0, d1, d2] = self.dilations;
        [
            (3 * c * w, 1),
            (3 * w * w, 1),
            (3 * w * w, d0),
            (3 * w * w, 1),
            (3 * w * w, d1),
            (3 * 2 * w * w, 1),
            (3 * w * w, d2),
            (3 * w * c, 1),
        ]
    }

    /// The part of [`Self::forward_macs_per_frame`] in kernel-3 convolutions: the products that
    /// Winograd does with about half (F(4, 3)) or four ninths (F(6, 3)) of the multiplies
    /// (`kernels::conv_k3::Algorithm`).
    pub fn k3_conv_macs_per_frame(&self) -> usize {
        self.k3_convs().iter().map(|(macs, _)| macs).sum()
    }

    /// Multiply-adds of one forward pass per batch item that do not depend on the frame count:
    /// the timestep embedding MLP and the three ResBlocks' scale-shift projections.
    pub fn forward_macs_per_item(&self) -> usize {
        let (w, e) = (self.model_channels, self.time_embed_dim);
        w * e + e * e + 3 * e * 2 * w
    }

    /// Floating-point operations (2 per multiply-add) of one forward pass over `batch` × `frames`.
    pub fn forward_flops(&self, batch: usize, frames: usize) -> f64 {
        2.0 * batch as f64
            * (frames as f64 * self.forward_macs_per_frame() as f64
                + self.forward_macs_per_item() as f64)
    }

    /// Floating-point operations of one training step (forward, then the backward pass's two
    /// products per layer — input and weight gradients — except the input gradient of the first
    /// convolution, whose input is data). The optimizer's elementwise update is not counted.
    pub fn train_step_flops(&self, batch: usize, frames: usize) -> f64 {
        let first_conv_dx =
            2.0 * (batch * frames * 3 * self.in_channels * self.model_channels) as f64;
        3.0 * self.forward_flops(batch, frames) - first_conv_dx
    }

    /// [`Self::train_step_flops`] as sinmdm's Flex path multiplies them: each kernel-3
    /// convolution for which `Algorithm::for_shape` picks Winograd at its dilation counts
    /// `winograd_work` of its products (0.5 where F(4, 3)'s 4·dilation divides the length; from
    /// 2,048 frames F(6, 3) where it multiplies less, 0.458 at 128 frames, d = 1), and each QnA
    /// layer projects onto its H key scores (`Wk·q̂`, C × H) instead of computing C keys per
    /// frame (C × C: the query is shared by all windows, `qna.rs`), in all three passes.
    pub fn train_step_flops_multiplied(&self, batch: usize, frames: usize) -> f64 {
        let rows = (batch * frames) as f64;
        let winograd: f64 = self
            .k3_convs()
            .iter()
            .enumerate()
            .map(|(i, &(macs, d))| {
                if Algorithm::for_shape(batch, frames, d) != Algorithm::Winograd {
                    return 0.0;
                }
                // Forward, ∂x and ∂w, except the first convolution's ∂x (its input is data).
                let passes = if i == 0 { 2.0 } else { 3.0 };
                passes * 2.0 * rows * macs as f64 * (1.0 - winograd_work(batch, frames, d))
            })
            .sum();
        let w = self.model_channels;
        let key_fold = 3.0 * 3.0 * 2.0 * rows * (w * w - w * self.num_heads) as f64;
        self.train_step_flops(batch, frames) - winograd - key_fold
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_flop_count() {
        let p = UNetConfig::paper(174);
        // Per frame: input conv 133,632; ResBlocks 393,216 + 393,216 + 720,896; QnA 3 × 198,144;
        // output conv 133,632 (MODEL.md §2.2 shapes).
        assert_eq!(p.forward_macs_per_frame(), 2_369_024);
        // Input conv 133,632, ResBlocks 393,216 + 393,216 + 589,824, output conv 133,632.
        assert_eq!(p.k3_conv_macs_per_frame(), 1_643_520);
        assert_eq!(p.receptive_field(), 23);
        let wide = UNetConfig {
            dilations: [2, 4, 8],
            ..UNetConfig::paper(174)
        };
        assert_eq!(wide.receptive_field(), 45);
        assert_eq!(wide.num_params(), 5_262_546);
        wide.validate().unwrap();
        let bad = UNetConfig {
            dilations: [1, 0, 1],
            ..UNetConfig::paper(174)
        };
        assert!(bad.validate().is_err());
        assert_eq!(p.forward_macs_per_item(), 1_310_720 + 1_572_864);
        let fwd = p.forward_flops(64, 128);
        assert!((fwd / 1e9 - 39.1832).abs() < 1e-3, "{fwd}");
        let train = p.train_step_flops(64, 128);
        assert!((train / 1e9 - 115.3601).abs() < 1e-3, "{train}");
        // 115.36 − (1 − 176/384) · (3 · 2 · 8192 · 1,643,520 − 2 · 8192 · 133,632) (Winograd
        // F(6, 3): 22 tiles of 8 products for 128 frames) − 3 layers · 3 passes · 2 · 8192 ·
        // (256² − 256 · 4) (QnA keys) = 72.7890 − 9.5127.
        let multiplied = p.train_step_flops_multiplied(64, 128);
        assert!((multiplied / 1e9 - 63.2763).abs() < 1e-3, "{multiplied}");
        // The fast preset's shape (B = 11 × 96 frames, width 128, dilations 2, 5, 10: F(4, 3),
        // under 2,048 frames): its dilated convs do 0.5, 0.521 (25 tiles for 96 frames) and
        // 0.625 (30 tiles) of their products; per row saved = 2·66,816·½ + 3·(3·49,152·½
        // + 49,152·(1 − 25/48) + 98,304·½ + 49,152·(1 − 5/8) + 66,816·½) = 661,632
        // multiply-adds; the QnA keys 3 · 3 · (128² − 128 · 2) = 145,152 more.
        let fast = UNetConfig {
            dilations: [2, 5, 10],
            ..UNetConfig::paper(174).with_width(128)
        };
        let saved = fast.train_step_flops(11, 96) - fast.train_step_flops_multiplied(11, 96);
        assert!(
            (saved - 2.0 * 1056.0 * (661_632.0 + 145_152.0)).abs() < 1.0,
            "{saved}"
        );
        // One sampling-sized sequence stays on im2col: only the QnA keys are saved.
        let keys = 9.0 * 2.0 * 128.0 * (65_536.0 - 1_024.0);
        let one = p.train_step_flops(1, 128) - p.train_step_flops_multiplied(1, 128);
        assert!((one - keys).abs() < 1.0, "{one}");
    }

    #[test]
    fn paper_param_count() {
        assert_eq!(UNetConfig::paper(174).num_params(), 5_262_546);
        assert_eq!(UNetConfig::paper(189).num_params(), 5_285_601);
        for c in [1, 174, 263] {
            assert_eq!(UNetConfig::paper(c).num_params(), 4_995_108 + 1537 * c);
        }
    }

    #[test]
    fn with_width_and_validate() {
        let cfg = UNetConfig::paper(12).with_width(128);
        assert_eq!(
            (cfg.num_heads, cfg.head_dim, cfg.time_embed_dim),
            (2, 64, 512)
        );
        assert!(cfg.validate().is_ok());
        let tiny = UNetConfig::paper(12).with_width(32);
        assert_eq!((tiny.num_heads, tiny.head_dim), (1, 32));
        assert!(tiny.validate().is_ok());
        assert!(UNetConfig::paper(12).with_width(48).validate().is_err());
        let mut bad = UNetConfig::paper(12);
        bad.dropout = 1.0;
        assert!(matches!(bad.validate(), Err(Error::Config(_))));
        assert_eq!(
            UNetConfig::paper(174),
            UNetConfig::paper(174).with_width(256)
        );
    }
}
