//! A projection over the channels of a channels-last tensor, with its bias and an optional
//! residual in the same op: `y = x · W + bias (+ residual)`, `x [B, F, Cin]`, `W [Cin, Cout]`
//! (any strides: the 1×1 convolutions pass their `[Cout, Cin, 1]` weight as a transposed view),
//! `bias [Cout]`, `residual [B, F, Cout]`.
//!
//! Written as generic Burn ops this is a matmul, a broadcast add and an add. On Flex those adds
//! run on one thread (Flex's elementwise ops are serial), over the step's largest activations,
//! and the matmul allocates its output twice (see `kernels/gemm.rs`); here the GEMM writes the
//! output once and the bias and residual are added to it in parallel. The backward pass:
//! `∂x = ∂y · Wᵀ`, `∂W = xᵀ · ∂y`, `∂bias = Σ_rows ∂y`, `∂residual = ∂y`.

use burn::prelude::*;

/// `x · w + bias (+ residual)` over the last dimension. `x [B, F, Cin]`, `w [Cin, Cout]`,
/// `bias [Cout]`, `residual [B, F, Cout]` → `[B, F, Cout]`.
///
/// # Panics
/// If the shapes do not fit together (a caller bug).
pub fn linear(
    x: Tensor<3>,
    w: Tensor<2>,
    bias: Tensor<1>,
    residual: Option<Tensor<3>>,
) -> Tensor<3> {
    let [b, f, cin] = x.dims();
    let [w_in, cout] = w.dims();
    assert!(
        w_in == cin && bias.dims() == [cout],
        "linear: x {:?}, w {:?}, bias {:?}",
        x.dims(),
        w.dims(),
        bias.dims()
    );
    if let Some(r) = &residual {
        assert_eq!(r.dims(), [b, f, cout], "linear: residual shape");
    }
    #[cfg(feature = "flex")]
    if let Some(y) = fast::linear(&x, &w, &bias, residual.as_ref()) {
        return y;
    }
    linear_reference(x, w, bias, residual)
}

/// The same in generic Burn ops (fallback and test oracle).
pub fn linear_reference(
    x: Tensor<3>,
    w: Tensor<2>,
    bias: Tensor<1>,
    residual: Option<Tensor<3>>,
) -> Tensor<3> {
    let [b, f, cin] = x.dims();
    let [_, cout] = w.dims();
    let y = (x.reshape([b * f, cin]).matmul(w) + bias.reshape([1, cout])).reshape([b, f, cout]);
    match residual {
        Some(r) => y + r,
        None => y,
    }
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
        add_rows, column_sums, contiguous, reshape, tensor, values, view,
    };
    use crate::kernels::gemm::matmul;

    /// The fast path, or None if the tensors are not all on Flex.
    pub(super) fn linear(
        x: &Tensor<3>,
        w: &Tensor<2>,
        bias: &Tensor<1>,
        residual: Option<&Tensor<3>>,
    ) -> Option<Tensor<3>> {
        let mut inputs = vec![bridge::peek(x), bridge::peek(w), bridge::peek(bias)];
        inputs.extend(residual.map(bridge::peek));
        match bridge::placement(&inputs) {
            Placement::Flex => {
                let mut t = inputs.into_iter().map(bridge::into_flex);
                let (x, w, b) = (t.next()?, t.next()?, t.next()?);
                Some(bridge::from_flex(forward(x, &w, &b, t.next()).y))
            }
            Placement::FlexAutodiff => {
                let t: Vec<bridge::AdTensor> = inputs.into_iter().map(bridge::into_ad).collect();
                let out = match <[bridge::AdTensor; 4]>::try_from(t) {
                    Ok(four) => autodiff(four),
                    Err(t) => {
                        let three: [bridge::AdTensor; 3] = t.try_into().ok()?;
                        autodiff(three)
                    }
                };
                Some(bridge::from_ad(out))
            }
            Placement::Other => None,
        }
    }

    /// What the backward pass needs: the input as `[rows, Cin]` and the weight as given.
    #[derive(Clone, Debug)]
    struct Saved {
        x: FlexTensor,
        w: FlexTensor,
    }

    struct Forward {
        y: FlexTensor,
        saved: Saved,
    }

    fn forward(
        x: FlexTensor,
        w: &FlexTensor,
        bias: &FlexTensor,
        residual: Option<FlexTensor>,
    ) -> Forward {
        let shape = x.layout().shape().clone();
        let (b, f, cin) = (shape[0], shape[1], shape[2]);
        let cout = w.layout().shape()[1];
        let x = reshape(x, &[b * f, cin]);
        let mut y = matmul(x.clone(), w.clone());
        let (bias, residual) = (contiguous(bias.clone()), residual.map(contiguous));
        // `y` is new and unshared: its storage is written in place.
        let residual = residual.as_ref().map(values);
        add_rows(y.storage_mut::<f32>(), values(&bias), residual);
        Forward {
            y: reshape(y, &[b, f, cout]),
            saved: Saved { x, w: w.clone() },
        }
    }

    /// `[∂x, ∂W, ∂bias, ∂residual]` for `gy [B, F, Cout]`, each only if wanted.
    fn backward(saved: &Saved, gy: FlexTensor, want: [bool; 4]) -> [Option<FlexTensor>; 4] {
        let (rows, cin) = {
            let s = saved.x.layout().shape();
            (s[0], s[1])
        };
        let shape = gy.layout().shape().clone();
        let cout = shape[2];
        let g = reshape(gy, &[rows, cout]);
        let wl = saved.w.layout();
        let (rs, cs) = (wl.strides()[0], wl.strides()[1]);
        let dx = want[0].then(|| {
            let wt = view(&saved.w, &[cout, cin], &[cs, rs], wl.start_offset());
            reshape(matmul(g.clone(), wt), &[shape[0], shape[1], cin])
        });
        let dw = want[1].then(|| {
            let xt = view(&saved.x, &[cin, rows], &[1, cin as isize], 0);
            matmul(xt, g.clone())
        });
        let db = want[2].then(|| tensor(column_sums(values(&g), cout), &[cout]));
        let dr = want[3].then(|| reshape(g, &[shape[0], shape[1], cout]));
        [dx, dw, db, dr]
    }

    #[derive(Debug)]
    struct LinearBackward;

    impl<const N: usize> Backward<Flex, N> for LinearBackward {
        type State = Saved;

        fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _: &mut Checkpointer) {
            let gy = grads.consume::<Flex>(&ops.node);
            let want: [bool; 4] =
                std::array::from_fn(|i| ops.parents.get(i).is_some_and(Option::is_some));
            let g = backward(&ops.state, gy, want);
            for (parent, grad) in ops.parents.iter().zip(g) {
                if let (Some(node), Some(grad)) = (parent, grad) {
                    grads.register::<Flex>(node.id, grad);
                }
            }
        }
    }

    /// `[x, w, bias]` or `[x, w, bias, residual]`.
    fn autodiff<const N: usize>(inputs: [bridge::AdTensor; N]) -> bridge::AdTensor
    where
        LinearBackward: Backward<Flex, N, State = Saved>,
    {
        let (prims, nodes): (Vec<FlexTensor>, Vec<_>) =
            inputs.into_iter().map(|t| t.into_parts()).unzip();
        let nodes: [_; N] = match nodes.try_into() {
            Ok(n) => n,
            Err(_) => unreachable!("N inputs give N nodes"),
        };
        let mut prims = prims.into_iter();
        let (Some(x), Some(w), Some(b)) = (prims.next(), prims.next(), prims.next()) else {
            unreachable!("at least three inputs")
        };
        let residual = prims.next();
        match LinearBackward
            .prepare::<NoCheckpointing>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = forward(x, &w, &b, residual);
                prep.finish(out.saved, out.y)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(x, &w, &b, residual).y),
        }
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{assert_close, grad_of, random};

    /// Output and every gradient against the generic formulation, with and without the
    /// residual, with a dense weight and with a transposed view (a 1×1 conv's weight).
    #[test]
    fn matches_the_generic_ops_values_and_gradients() {
        let dev = Device::flex().autodiff();
        for (b, f, cin, cout, with_residual, transposed) in [
            (2, 5, 3, 4, false, false),
            (3, 7, 8, 6, true, false),
            (2, 64, 32, 40, true, true),
            (1, 1, 5, 2, false, true),
        ] {
            let name = |what: &str| format!("{what} (B{b} F{f} {cin}→{cout} res {with_residual})");
            let x = random([b, f, cin], &dev).require_grad();
            let w = if transposed {
                random([cout, cin], &dev).require_grad()
            } else {
                random([cin, cout], &dev).require_grad()
            };
            // A separate view per use: the two backward passes must not share a graph node.
            let wv = || {
                if transposed {
                    w.clone().transpose()
                } else {
                    w.clone()
                }
            };
            let bias = random([cout], &dev).require_grad();
            let res = with_residual.then(|| random([b, f, cout], &dev).require_grad());
            let r = random([b, f, cout], &dev);
            let y = linear(x.clone(), wv(), bias.clone(), res.clone());
            let y_ref = linear_reference(x.clone(), wv(), bias.clone(), res.clone());
            assert_close(&name("y"), y.clone(), y_ref.clone(), 1e-5);
            let grads = (y * r.clone()).sum().backward();
            let want = (y_ref * r).sum().backward();
            assert_close(&name("dx"), grad_of(&x, &grads), grad_of(&x, &want), 1e-5);
            assert_close(&name("dw"), grad_of(&w, &grads), grad_of(&w, &want), 1e-5);
            assert_close(
                &name("db"),
                grad_of(&bias, &grads),
                grad_of(&bias, &want),
                1e-5,
            );
            if let Some(res) = &res {
                assert_close(
                    &name("dres"),
                    grad_of(res, &grads),
                    grad_of(res, &want),
                    1e-5,
                );
            }
            // Without autodiff (sampling).
            let plain = Device::flex();
            let (xp, wp, bp) = (
                random([b, f, cin], &plain),
                random([cin, cout], &plain),
                random([cout], &plain),
            );
            let rp = with_residual.then(|| random([b, f, cout], &plain));
            assert_close(
                &name("plain y"),
                linear(xp.clone(), wp.clone(), bp.clone(), rp.clone()),
                linear_reference(xp, wp, bp, rp),
                1e-5,
            );
        }
    }

    /// An input that needs no gradient (data) still trains the weight and the bias.
    #[test]
    fn untracked_input_still_trains_the_weight() {
        let dev = Device::flex().autodiff();
        let x = random([2, 6, 4], &dev);
        let w = random([4, 3], &dev).require_grad();
        let bias = random([3], &dev).require_grad();
        let grads = linear(x.clone(), w.clone(), bias.clone(), None)
            .sum()
            .backward();
        let want = linear_reference(x, w.clone(), bias.clone(), None)
            .sum()
            .backward();
        assert_close("dw", grad_of(&w, &grads), grad_of(&w, &want), 1e-5);
        assert_close("db", grad_of(&bias, &grads), grad_of(&bias, &want), 1e-5);
    }
}
