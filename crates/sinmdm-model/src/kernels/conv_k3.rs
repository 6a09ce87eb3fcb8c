//! Temporal convolution, kernel 3, stride 1, dilation `d`, `d` zero frames of padding on each
//! side, on channels-last tensors: `x [B, F, Cin]` → `y [B, F, Cout]`, with the weight in
//! PyTorch/Burn layout `[Cout, Cin, 3]` (tap k reads frame t + (k − 1)·d) and bias `[Cout]`:
//! `y[b,t,o] = bias[o] + Σ_{k,i} w[o,i,k] · x[b,t+(k−1)·d,i]`.
//!
//! Flex path: the input is copied once into a zero-padded `[B, F+2d, Cin]` buffer. With d = 1,
//! row t of the im2col matrix `[x[t−1] | x[t] | x[t+1]]` is then the contiguous slice starting at
//! padded row t, so a strided view with row stride Cin (rows overlap) *is* the im2col matrix and
//! goes straight into the GEMM with the weight as `[3·Cin, Cout]`. The backward pass reuses the
//! trick: the padded output gradient viewed the same way gives ∂x with the flipped, transposed
//! weight, and the padded input viewed as one `[B·(F+2)−2, 3·Cin]` matrix gives ∂w in a single
//! GEMM (the rows that straddle two sequences meet zero gradient rows, so they add nothing).
//! With d > 1 the three taps of a row are not adjacent, so the im2col matrix `[B·F, 3·Cin]` is
//! copied out (in parallel, once, and kept for ∂w) and the same single GEMMs run on it: one
//! GEMM with K = 3·Cin instead of three with K = Cin and the adds between them.

use burn::prelude::*;
use burn::tensor::module::conv1d;
use burn::tensor::ops::ConvOptions;

/// `y = conv1d(x, weight, bias)` with kernel 3 and "same" zero padding, channels last.
/// `x [B, F, Cin]`, `weight [Cout, Cin, 3]`, `bias [Cout]` → `[B, F, Cout]` (contiguous).
///
/// # Panics
/// If the shapes do not fit together (a caller bug).
pub fn conv_k3(x: Tensor<3>, weight: Tensor<3>, bias: Tensor<1>) -> Tensor<3> {
    conv_k3_dilated(x, weight, bias, 1)
}

/// [`conv_k3`] with dilation `d ≥ 1` (`d` zero frames of padding each side, so the length is
/// kept): `y[t] = bias + Σ_k W_k · x[t + (k − 1)·d]`.
///
/// # Panics
/// If the shapes do not fit together or `d` is 0 (caller bugs).
pub fn conv_k3_dilated(x: Tensor<3>, weight: Tensor<3>, bias: Tensor<1>, d: usize) -> Tensor<3> {
    let [_, _, cin] = x.dims();
    let [_, w_cin, k] = weight.dims();
    assert!(
        w_cin == cin && k == 3 && d >= 1,
        "conv_k3: weight {:?} for {cin} input channels, dilation {d}",
        weight.dims()
    );
    #[cfg(feature = "flex")]
    if let Some(y) = fast::conv_k3(&x, &weight, &bias, d) {
        return y;
    }
    conv_k3_dilated_reference(x, weight, bias, d)
}

/// The same convolution with Burn's generic `conv1d` (channels first inside); the fallback for
/// other backends and the oracle of the tests.
pub fn conv_k3_reference(x: Tensor<3>, weight: Tensor<3>, bias: Tensor<1>) -> Tensor<3> {
    conv_k3_dilated_reference(x, weight, bias, 1)
}

/// [`conv_k3_reference`] with dilation `d`.
pub fn conv_k3_dilated_reference(
    x: Tensor<3>,
    weight: Tensor<3>,
    bias: Tensor<1>,
    d: usize,
) -> Tensor<3> {
    let options = ConvOptions::new([1], [d], [d], 1);
    conv1d(x.swap_dims(1, 2), weight, Some(bias), options).swap_dims(1, 2)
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

    use crate::kernels::bridge::{self, Placement};
    use crate::kernels::flex_buf::{
        column_sums, contiguous, im2col_k3, matmul, pad_time, reshape, tensor, values, view,
    };

    /// The fast path, or None if the tensors are not all on Flex.
    pub(super) fn conv_k3(
        x: &Tensor<3>,
        weight: &Tensor<3>,
        bias: &Tensor<1>,
        d: usize,
    ) -> Option<Tensor<3>> {
        let inputs = [bridge::peek(x), bridge::peek(weight), bridge::peek(bias)];
        match bridge::placement(&inputs) {
            Placement::Flex => {
                let [x, w, b] = inputs.map(bridge::into_flex);
                Some(bridge::from_flex(forward(x, w, b, d).y))
            }
            Placement::FlexAutodiff => {
                let [x, w, b] = inputs.map(bridge::into_ad);
                Some(bridge::from_ad(autodiff(x, w, b, d)))
            }
            Placement::Other => None,
        }
    }

    /// Sizes of one convolution.
    #[derive(Clone, Copy, Debug)]
    struct Dims {
        b: usize,
        f: usize,
        cin: usize,
        cout: usize,
        /// Dilation (and padding each side).
        d: usize,
    }

    /// What the backward pass needs.
    #[derive(Clone, Debug)]
    struct Saved {
        dims: Dims,
        /// d = 1: the zero-padded input `[B, F+2, Cin]`; d > 1: the im2col matrix
        /// `[B·F, 3·Cin]` (row `b·F + t` = padded rows t, t+d, t+2d).
        cols: FlexTensor,
        /// The weight as a GEMM operand `[3·Cin, Cout]`, row `k·Cin + i`.
        wcat: FlexTensor,
    }

    struct Forward {
        y: FlexTensor,
        saved: Saved,
    }

    fn forward(x: FlexTensor, w: FlexTensor, bias: FlexTensor, d: usize) -> Forward {
        let x = contiguous(x);
        let w = contiguous(w);
        let bias = contiguous(bias);
        let [b, f, cin] = dims3(&x);
        let cout = w.layout().shape()[0];
        let dims = Dims { b, f, cin, cout, d };
        let wcat = tensor(weight_as_gemm(values(&w), cin, cout), &[3 * cin, cout]);
        let (cols, mut y) = if d == 1 {
            let xp = tensor(pad_time(values(&x), b, f, cin, 1), &[b, f + 2, cin]);
            // The im2col matrix of sequence b: row t = padded rows t, t+1, t+2.
            let view = view(
                &xp,
                &[b, f, 3 * cin],
                &[((f + 2) * cin) as isize, cin as isize, 1],
                0,
            );
            (xp, matmul(view, wcat.clone()))
        } else {
            let cols = tensor(im2col_k3(values(&x), b, f, cin, d), &[b * f, 3 * cin]);
            let y = reshape(matmul(cols.clone(), wcat.clone()), &[b, f, cout]);
            (cols, y)
        };
        add_bias(y.storage_mut::<f32>(), values(&bias));
        Forward {
            y,
            saved: Saved { dims, cols, wcat },
        }
    }

    // The three weight re-layouts below run every step on the training thread: each fills its
    // output rows in parallel (a row is contiguous in the output, strided in the input).

    /// `[Cout, Cin, 3]` → `[3·Cin, Cout]` with row `k·Cin + i`.
    fn weight_as_gemm(w: &[f32], cin: usize, cout: usize) -> Vec<f32> {
        use rayon::prelude::*;
        let mut out = vec![0.0f32; 3 * cin * cout];
        out.par_chunks_mut(cout).enumerate().for_each(|(r, row)| {
            let (k, i) = (r / cin, r % cin);
            for (o, v) in row.iter_mut().enumerate() {
                *v = w[(o * cin + i) * 3 + k];
            }
        });
        out
    }

    /// The backward GEMM operand for ∂x: `[3·Cout, Cin]` with row `k'·Cout + o` = `w[o, :, 2 − k']`.
    fn weight_flipped_t(wcat: &[f32], cin: usize, cout: usize) -> Vec<f32> {
        use rayon::prelude::*;
        let mut out = vec![0.0f32; 3 * cout * cin];
        out.par_chunks_mut(cin).enumerate().for_each(|(r, row)| {
            let (kf, o) = (r / cout, r % cout);
            let k = 2 - kf;
            for (i, v) in row.iter_mut().enumerate() {
                *v = wcat[(k * cin + i) * cout + o];
            }
        });
        out
    }

    /// `[3·Cin, Cout]` gradient → `[Cout, Cin, 3]`.
    fn gemm_grad_as_weight(g: &[f32], cin: usize, cout: usize) -> Vec<f32> {
        use rayon::prelude::*;
        let mut out = vec![0.0f32; cout * cin * 3];
        out.par_chunks_mut(cin * 3)
            .enumerate()
            .for_each(|(o, row)| {
                for (j, v) in row.iter_mut().enumerate() {
                    let (i, k) = (j / 3, j % 3);
                    *v = g[(k * cin + i) * cout + o];
                }
            });
        out
    }

    fn add_bias(y: &mut [f32], bias: &[f32]) {
        use rayon::prelude::*;
        let c = bias.len();
        y.par_chunks_mut(c * 64).for_each(|rows| {
            for row in rows.chunks_exact_mut(c) {
                for (v, &b) in row.iter_mut().zip(bias) {
                    *v += b;
                }
            }
        });
    }

    fn dims3(t: &FlexTensor) -> [usize; 3] {
        let s = t.layout().shape();
        [s[0], s[1], s[2]]
    }

    /// Gradients of the three inputs (None where not wanted).
    struct Grads {
        x: Option<FlexTensor>,
        w: Option<FlexTensor>,
        bias: Option<FlexTensor>,
    }

    fn backward(saved: &Saved, gy: FlexTensor, want: [bool; 3]) -> Grads {
        let Dims { b, f, cin, cout, d } = saved.dims;
        let gy = contiguous(gy);
        let wflip = || {
            tensor(
                weight_flipped_t(values(&saved.wcat), cin, cout),
                &[3 * cout, cin],
            )
        };
        let (x, w) = if d == 1 {
            let gyp = tensor(pad_time(values(&gy), b, f, cout, 1), &[b, f + 2, cout]);
            let x = want[0].then(|| {
                let cols = view(
                    &gyp,
                    &[b, f, 3 * cout],
                    &[((f + 2) * cout) as isize, cout as isize, 1],
                    0,
                );
                matmul(cols, wflip())
            });
            let w = want[1].then(|| {
                // All padded rows as one im2col matrix; row r pairs with output row r of the
                // flat sequence, i.e. padded gradient row r + 1 (zero for the rows straddling
                // sequences).
                let rows = b * (f + 2) - 2;
                let cols_t = view(&saved.cols, &[3 * cin, rows], &[1, cin as isize], 0);
                let g = view(&gyp, &[rows, cout], &[cout as isize, 1], cout);
                matmul(cols_t, g)
            });
            (x, w)
        } else {
            // ∂x[s] = Σ_k' W_{2−k'}ᵀ · gy_padded[s + k'·d]: the same dilated im2col, of ∂y.
            let x = want[0].then(|| {
                let gcols = tensor(im2col_k3(values(&gy), b, f, cout, d), &[b * f, 3 * cout]);
                reshape(matmul(gcols, wflip()), &[b, f, cin])
            });
            let w = want[1].then(|| {
                let cols_t = view(&saved.cols, &[3 * cin, b * f], &[1, (3 * cin) as isize], 0);
                matmul(cols_t, reshape(gy.clone(), &[b * f, cout]))
            });
            (x, w)
        };
        let w = w.map(|gcat| {
            tensor(
                gemm_grad_as_weight(values(&contiguous(gcat)), cin, cout),
                &[cout, cin, 3],
            )
        });
        let bias = want[2].then(|| tensor(column_sums(values(&gy), cout), &[cout]));
        Grads { x, w, bias }
    }

    #[derive(Debug)]
    struct ConvK3Backward;

    impl Backward<Flex, 3> for ConvK3Backward {
        type State = Saved;

        fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [px, pw, pb] = ops.parents;
            let gy = grads.consume::<Flex>(&ops.node);
            let g = backward(&ops.state, gy, [px.is_some(), pw.is_some(), pb.is_some()]);
            for (parent, grad) in [(px, g.x), (pw, g.w), (pb, g.bias)] {
                if let (Some(node), Some(grad)) = (parent, grad) {
                    grads.register::<Flex>(node.id, grad);
                }
            }
        }
    }

    fn autodiff(
        x: bridge::AdTensor,
        w: bridge::AdTensor,
        b: bridge::AdTensor,
        d: usize,
    ) -> bridge::AdTensor {
        let (x, gx) = x.into_parts();
        let (w, gw) = w.into_parts();
        let (b, gb) = b.into_parts();
        match ConvK3Backward
            .prepare::<NoCheckpointing>([gx, gw, gb])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = forward(x, w, b, d);
                prep.finish(out.saved, out.y)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(x, w, b, d).y),
        }
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{assert_close, grad_of, random};

    #[test]
    fn forward_matches_burn_conv1d() {
        let dev = Device::flex();
        for (b, f, cin, cout) in [(2, 5, 3, 4), (3, 1, 8, 2), (1, 16, 33, 17)] {
            let x = random([b, f, cin], &dev);
            let w = random([cout, cin, 3], &dev);
            let bias = random([cout], &dev);
            let got = conv_k3(x.clone(), w.clone(), bias.clone());
            let want = conv_k3_reference(x, w, bias);
            assert_close("conv_k3 y", got, want, 1e-5);
        }
    }

    #[test]
    fn gradients_match_burn_conv1d() {
        let dev = Device::flex().autodiff();
        for (b, f, cin, cout) in [(2, 5, 3, 4), (3, 2, 8, 6), (2, 9, 16, 24)] {
            let x = random([b, f, cin], &dev).require_grad();
            let w = random([cout, cin, 3], &dev).require_grad();
            let bias = random([cout], &dev).require_grad();
            let r = random([b, f, cout], &dev);
            let grads = (conv_k3(x.clone(), w.clone(), bias.clone()) * r.clone())
                .sum()
                .backward();
            let want = (conv_k3_reference(x.clone(), w.clone(), bias.clone()) * r)
                .sum()
                .backward();
            assert_close("conv_k3 dx", grad_of(&x, &grads), grad_of(&x, &want), 1e-5);
            assert_close("conv_k3 dw", grad_of(&w, &grads), grad_of(&w, &want), 1e-5);
            assert_close(
                "conv_k3 db",
                grad_of(&bias, &grads),
                grad_of(&bias, &want),
                1e-5,
            );
        }
    }

    #[test]
    fn dilated_matches_burn_conv1d_forward_and_gradients() {
        for (b, f, cin, cout, d) in [(2, 9, 3, 4, 2), (1, 16, 8, 5, 3), (3, 5, 4, 6, 4)] {
            let dev = Device::flex();
            let x = random([b, f, cin], &dev);
            let w = random([cout, cin, 3], &dev);
            let bias = random([cout], &dev);
            let got = conv_k3_dilated(x.clone(), w.clone(), bias.clone(), d);
            let want = conv_k3_dilated_reference(x, w, bias, d);
            assert_close("dilated y", got, want, 1e-5);

            let dev = Device::flex().autodiff();
            let x = random([b, f, cin], &dev).require_grad();
            let w = random([cout, cin, 3], &dev).require_grad();
            let bias = random([cout], &dev).require_grad();
            let r = random([b, f, cout], &dev);
            let y = conv_k3_dilated(x.clone(), w.clone(), bias.clone(), d);
            let grads = (y * r.clone()).sum().backward();
            let y_ref = conv_k3_dilated_reference(x.clone(), w.clone(), bias.clone(), d);
            let want = (y_ref * r).sum().backward();
            assert_close("dilated dx", grad_of(&x, &grads), grad_of(&x, &want), 1e-5);
            assert_close("dilated dw", grad_of(&w, &grads), grad_of(&w, &want), 1e-4);
            let (gb, wb) = (grad_of(&bias, &grads), grad_of(&bias, &want));
            assert_close("dilated db", gb, wb, 1e-5);
        }
    }

    #[test]
    fn input_without_grad_still_trains_the_weight() {
        let dev = Device::flex().autodiff();
        let x = random([2, 4, 3], &dev);
        let w = random([5, 3, 3], &dev).require_grad();
        let bias = random([5], &dev);
        let grads = conv_k3(x.clone(), w.clone(), bias.clone()).sum().backward();
        let want = conv_k3_reference(x, w.clone(), bias).sum().backward();
        assert_close("conv_k3 dw", grad_of(&w, &grads), grad_of(&w, &want), 1e-5);
    }
}
