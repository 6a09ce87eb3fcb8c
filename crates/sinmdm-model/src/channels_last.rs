//! The network's layers applied to channels-last activations `[B, F, C]` (frames before
//! channels), which is how the UNet runs internally: every convolution becomes a GEMM over rows
//! of frames (see [`crate::kernels`]). The parameters stay in Burn's standard modules and layouts
//! (`Conv1d [out, in, k]`, `GroupNorm` γ/β), so reference import and model files do not change.

use crate::kernels::{Activation, GroupNormSpec, conv_k3, conv_k3_dilated, group_norm_act, linear};
use burn::nn::conv::Conv1d;
use burn::nn::{GroupNorm, Linear};
use burn::prelude::*;

/// `Conv1d` with kernel 3 and "same" padding on `x [B, F, in]` → `[B, F, out]`.
pub(crate) fn conv3(conv: &Conv1d, x: Tensor<3>) -> Tensor<3> {
    conv_k3(x, conv.weight.val(), bias_of(conv))
}

/// `Conv1d` with kernel 3, dilation `d` and "same" zero padding (`d` frames each side) on
/// `x [B, F, in]` → `[B, F, out]`: `y[t] = b + Σ_k W_k · x[t + (k − 1)·d]`. `d = 1` is
/// [`conv3`].
pub(crate) fn conv3_dilated(conv: &Conv1d, x: Tensor<3>, d: usize) -> Tensor<3> {
    conv_k3_dilated(x, conv.weight.val(), bias_of(conv), d)
}

/// A 1×1 `Conv1d` (a per-frame linear map) on `x [B, F, in]` → `[B, F, out]`, plus
/// `residual [B, F, out]` if given, in one fused op ([`linear`]).
pub(crate) fn conv1(conv: &Conv1d, x: Tensor<3>, residual: Option<Tensor<3>>) -> Tensor<3> {
    linear(x, conv1_matrix(conv), bias_of(conv), residual)
}

/// A `Linear` layer on `x [B, in]` → `[B, out]`, through the same fused op as the 1×1
/// convolutions ([`linear`]): Burn's matmul would run the one-row products of a sampling step
/// (the timestep MLP and the ResBlocks' scale-shift projections) on one thread.
pub(crate) fn dense(layer: &Linear, x: Tensor<2>) -> Tensor<2> {
    let [b, cin] = x.dims();
    let bias = match &layer.bias {
        Some(bias) => bias.val(),
        None => Tensor::zeros([layer.weight.dims()[1]], &x.device()),
    };
    let y = linear(x.reshape([1, b, cin]), layer.weight.val(), bias, None);
    let [_, _, cout] = y.dims();
    y.reshape([b, cout])
}

/// The weight matrix `[in, out]` of a 1×1 `Conv1d` (for fusing several projections in one GEMM).
/// A weight in [`inference_layout`](crate::kernels::conv_k3::inference_layout) (a sampling
/// network's) already lies as this matrix, row-major, and is read in place: the `gemm` crate
/// packs a weight whose output columns are not contiguous one element at a time, about a third
/// of its packing in a sampling step. Any other weight (training) is copied into it, a few
/// hundred KiB a layer per forward.
pub(crate) fn conv1_matrix(conv: &Conv1d) -> Tensor<2> {
    let [cout, cin, _] = conv.weight.dims();
    conv.weight.val().permute([2, 1, 0]).reshape([cin, cout])
}

/// The bias of a conv built by this crate (always present).
pub(crate) fn bias_of(conv: &Conv1d) -> Tensor<1> {
    conv.bias
        .as_ref()
        .map(|b| b.val())
        .expect("the network's convolutions all have a bias")
}

/// The affine `(γ, β)` of a GroupNorm built by this crate (always affine).
pub(crate) fn affine_of(norm: &GroupNorm) -> (Tensor<1>, Tensor<1>) {
    let gamma = norm.gamma.as_ref().map(|g| g.val());
    let beta = norm.beta.as_ref().map(|b| b.val());
    match (gamma, beta) {
        (Some(g), Some(b)) => (g, b),
        _ => unreachable!("the network's GroupNorms are all affine"),
    }
}

fn spec(norm: &GroupNorm, activation: Activation) -> GroupNormSpec {
    GroupNormSpec {
        groups: norm.num_groups,
        eps: norm.epsilon,
        activation,
    }
}

/// `act(GroupNorm(x))` for `x [B, F, C]`.
pub(crate) fn norm_act(norm: &GroupNorm, x: Tensor<3>, activation: Activation) -> Tensor<3> {
    let [b, _, c] = x.dims();
    let (gamma, beta) = affine_of(norm);
    let scale = gamma.reshape([1, c]).expand([b, c]);
    let shift = beta.reshape([1, c]).expand([b, c]);
    group_norm_act(x, scale, shift, spec(norm, activation))
}

/// `act(GroupNorm(x)·(1 + s) + t)` with per-sequence `s`, `t` `[B, C]`, folded into the norm's
/// affine: scale `γ·(1 + s)`, shift `β·(1 + s) + t`.
pub(crate) fn norm_scale_shift_act(
    norm: &GroupNorm,
    x: Tensor<3>,
    s: Tensor<2>,
    t: Tensor<2>,
    activation: Activation,
) -> Tensor<3> {
    let [_, _, c] = x.dims();
    let (gamma, beta) = affine_of(norm);
    let one_plus = s + 1.0;
    let scale = gamma.reshape([1, c]) * one_plus.clone();
    let shift = beta.reshape([1, c]) * one_plus + t;
    group_norm_act(x, scale, shift, spec(norm, activation))
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::bridge;
    use crate::kernels::conv_k3::inference_layout;
    use crate::resblock::torch_conv;

    /// Where a tensor's first element lies (its storage plus offset) and its strides.
    fn placement<const D: usize>(t: &Tensor<D>) -> (*const f32, Vec<isize>) {
        let flex = bridge::into_flex(bridge::peek(t));
        let start = flex.layout().start_offset();
        let ptr = flex.storage::<f32>()[start..].as_ptr();
        (ptr, flex.layout().strides().to_vec())
    }

    #[test]
    fn a_1x1_weight_in_inference_layout_is_its_matrix_in_place() {
        let dev = Device::flex();
        let (cin, cout) = (7, 5);
        let mut conv = torch_conv(cin, cout, 1, &dev);
        let want = conv.weight.val().reshape([cout, cin]).transpose();
        // An ordinary weight: the matrix is a row-major copy with the same values.
        let copied = conv1_matrix(&conv);
        assert_eq!(placement(&copied).1, vec![cout as isize, 1]);
        assert_ne!(placement(&copied).0, placement(&conv.weight.val()).0);
        copied
            .clone()
            .into_data()
            .assert_eq(&want.clone().into_data(), true);
        // In inference layout: the same values, read where they lie.
        conv.weight = conv.weight.map(inference_layout);
        let in_place = conv1_matrix(&conv);
        assert_eq!(
            placement(&in_place),
            (placement(&conv.weight.val()).0, vec![cout as isize, 1])
        );
        in_place.into_data().assert_eq(&want.into_data(), true);
        // And the convolution computes the same either way.
        let x = Tensor::<3>::random([2, 9, cin], burn::tensor::Distribution::Default, &dev);
        let plain = torch_conv(cin, cout, 1, &dev);
        let mut laid = plain.clone();
        laid.weight = laid.weight.map(inference_layout);
        conv1(&laid, x.clone(), None)
            .into_data()
            .assert_approx_eq::<f32>(&conv1(&plain, x, None).into_data(), Default::default());
    }
}
