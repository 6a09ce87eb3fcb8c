//! The scale-shift ResBlock (MODEL.md §2.4), on channels-last `[B, F, C]` tensors:
//!
//! ```text
//! h     = Conv3(SiLU(GN(x)))                 in_layers
//! [s|b] = Linear(SiLU(emb))                  emb_layers; scale first, then shift
//! h     = GN(h)·(1 + s) + b                  s, b broadcast over time
//! h     = ZeroConv3(Dropout(SiLU(h)))        out_layers
//! out   = skip(x) + h                        skip = identity, or a 1×1 conv when cin ≠ width
//! ```
//!
//! `SiLU(emb)` is shared by every block, so the caller passes it in precomputed. GroupNorm, the
//! scale-shift and SiLU run as one fused op; the convolutions as GEMMs (`crate::channels_last`).

use crate::kernels::{Activation, dropout, residual_add};
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{
    Dropout, DropoutConfig, GroupNorm, GroupNormConfig, Initializer, Linear, PaddingConfig1d,
};
use burn::prelude::*;

use crate::channels_last::{conv1, conv3, conv3_dilated, dense, norm_act, norm_scale_shift_act};
use crate::embedding::torch_linear;

/// A Conv1d with PyTorch's default init U(±1/√(cin·k)), zero "same" padding.
pub(crate) fn torch_conv(cin: usize, cout: usize, k: usize, device: &Device) -> Conv1d {
    let bound = 1.0 / ((cin * k) as f64).sqrt();
    conv_with(
        cin,
        cout,
        k,
        Initializer::Uniform {
            min: -bound,
            max: bound,
        },
        device,
    )
}

/// A Conv1d whose weight and bias start at zero.
pub(crate) fn zero_conv(cin: usize, cout: usize, k: usize, device: &Device) -> Conv1d {
    conv_with(cin, cout, k, Initializer::Zeros, device)
}

fn conv_with(cin: usize, cout: usize, k: usize, init: Initializer, device: &Device) -> Conv1d {
    let pad = (k - 1) / 2;
    Conv1dConfig::new(cin, cout, k)
        .with_padding(PaddingConfig1d::Explicit(pad, pad))
        .with_initializer(init)
        .init(device)
}

/// GroupNorm with eps 1e-5 and affine γ = 1, β = 0 (as torch).
pub(crate) fn group_norm(groups: usize, channels: usize, device: &Device) -> GroupNorm {
    GroupNormConfig::new(groups, channels)
        .with_epsilon(1e-5)
        .init(device)
}

/// ResBlock(cin → width) with scale-shift norm; reference key prefix e.g. `input_blocks.1.0`.
#[derive(Module, Debug)]
pub struct ResBlock {
    /// `in_layers.0`: GroupNorm(cin).
    pub(crate) in_norm: GroupNorm,
    /// `in_layers.2`: Conv1d cin → width, k3.
    pub(crate) in_conv: Conv1d,
    /// `emb_layers.1`: Linear emb → 2·width (scale, shift).
    pub(crate) emb_linear: Linear,
    /// `out_layers.0`: GroupNorm(width).
    pub(crate) out_norm: GroupNorm,
    /// `out_layers.2`: Dropout (active only in training on an autodiff device).
    pub(crate) dropout: Dropout,
    /// `out_layers.3`: Conv1d width → width, k3, zero-initialised.
    pub(crate) out_conv: Conv1d,
    /// `skip_connection`: 1×1 conv when cin ≠ width.
    pub(crate) skip: Option<Conv1d>,
    /// Output channels.
    pub(crate) width: usize,
    /// Dilation of `out_conv` (1 in the paper's network).
    pub(crate) dilation: usize,
}

impl ResBlock {
    /// A freshly initialised block (MODEL.md §2.6).
    pub fn new(
        cin: usize,
        width: usize,
        emb_dim: usize,
        groups: usize,
        dropout: f64,
        dilation: usize,
        device: &Device,
    ) -> Self {
        Self {
            in_norm: group_norm(groups, cin, device),
            in_conv: torch_conv(cin, width, 3, device),
            emb_linear: torch_linear(emb_dim, 2 * width, device),
            out_norm: group_norm(groups, width, device),
            dropout: DropoutConfig::new(dropout).init(),
            out_conv: zero_conv(width, width, 3, device),
            skip: (cin != width).then(|| torch_conv(cin, width, 1, device)),
            width,
            dilation,
        }
    }

    /// `x [B, F, cin]` (channels last), `emb_silu = SiLU(emb) [B, emb_dim]` → `[B, F, width]`.
    pub fn forward(&self, x: Tensor<3>, emb_silu: Tensor<2>) -> Tensor<3> {
        self.forward_scale_shift(x, self.scale_shift(emb_silu))
    }

    /// The block's `[scale | shift]` `[B, 2·width]` for `emb_silu = SiLU(emb) [B, emb_dim]`.
    pub fn scale_shift(&self, emb_silu: Tensor<2>) -> Tensor<2> {
        dense(&self.emb_linear, emb_silu)
    }

    /// [`Self::forward`] from the block's precomputed [`Self::scale_shift`] `ss [B, 2·width]`.
    pub fn forward_scale_shift(&self, x: Tensor<3>, ss: Tensor<2>) -> Tensor<3> {
        let h = conv3(
            &self.in_conv,
            norm_act(&self.in_norm, x.clone(), Activation::Silu),
        );
        let scale = ss.clone().narrow(1, 0, self.width);
        let shift = ss.narrow(1, self.width, self.width);
        let h = norm_scale_shift_act(&self.out_norm, h, scale, shift, Activation::Silu);
        // Burn's `Dropout` semantics (off when frozen or off autodiff), with the fused kernel.
        let h = if self.dropout.training.is_enabled() {
            dropout(h, self.dropout.prob)
        } else {
            h
        };
        let h = conv3_dilated(&self.out_conv, h, self.dilation);
        match &self.skip {
            // The projection and the residual add in one op.
            Some(conv) => conv1(conv, x, Some(h)),
            None => residual_add(x, h),
        }
    }
}
