//! The training loss per batch item: `loss[b] = mean_i (x0[b, i] − pred[b, i])²` over all of an
//! item's other axes, with `∂pred = −∂x0 = −2 (x0 − pred) · ∂loss[b] / n` (n values per item).
//!
//! Flex path: why not Burn's ops (`(x0 − pred).square()`, a reshape, `mean_dim`)? Flex runs
//! each of them, forward and backward, on one thread, a pass over all 1.4 M values of the
//! paper's training shape (64 × 174 × 128) apiece, while the other thread waits: the trainer's
//! loss took 4–5 ms of a step (in a slow stretch of 415–476 ms steps), and `bench_ops` times
//! their forward and backward at 2.25 ms against 0.99 here. Here the forward pass reads both
//! inputs once, one item per task, and keeps only their handles; the backward pass recomputes
//! the difference, in parallel too.

use burn::prelude::*;

/// `loss[b] = mean((x0[b] − pred[b])²)` for `x0`, `pred` `[B, …]` of the same shape → `[B]`.
///
/// # Panics
/// If the shapes differ (a caller bug).
pub fn mse_per_item<const D: usize>(x0: Tensor<D>, pred: Tensor<D>) -> Tensor<1> {
    assert_eq!(x0.dims(), pred.dims(), "mse_per_item: shapes differ");
    #[cfg(feature = "flex")]
    if let Some(loss) = fast::mse_per_item(&x0, &pred) {
        return loss;
    }
    mse_per_item_reference(x0, pred)
}

/// The same in Burn's generic ops: the fallback for other backends and the tests' oracle.
pub fn mse_per_item_reference<const D: usize>(x0: Tensor<D>, pred: Tensor<D>) -> Tensor<1> {
    let dims = x0.dims();
    let b = dims[0];
    let n: usize = dims[1..].iter().product();
    (x0 - pred)
        .square()
        .reshape([b, n])
        .mean_dim(1)
        .reshape([b])
}

/// The Flex fast path: forward, backward and the autodiff op.
#[cfg(feature = "flex")]
mod fast {
    use super::*;
    use burn_autodiff::checkpoint::base::Checkpointer;
    use burn_autodiff::checkpoint::strategy::NoCheckpointing;
    use burn_autodiff::grads::Gradients;
    use burn_autodiff::ops::{Backward, Ops, OpsKind};
    use burn_flex::{Flex, FlexTensor};
    use rayon::prelude::*;

    use crate::kernels::bridge::{self, Placement};
    use crate::kernels::flex_buf::{contiguous, tensor, values, zeros};

    /// Partial sums per item, so that the f32 additions vectorise (the lanes are added in f64).
    const LANES: usize = 16;

    /// The fast path, or None off Flex.
    pub(super) fn mse_per_item<const D: usize>(
        x0: &Tensor<D>,
        pred: &Tensor<D>,
    ) -> Option<Tensor<1>> {
        let inputs = [bridge::peek(x0), bridge::peek(pred)];
        match bridge::placement(&inputs) {
            Placement::Flex => {
                let [x0, pred] = inputs.map(bridge::into_flex);
                Some(bridge::from_flex(forward(x0, pred).0))
            }
            Placement::FlexAutodiff => {
                let [x0, pred] = inputs.map(bridge::into_ad);
                Some(bridge::from_ad(autodiff(x0, pred)))
            }
            Placement::Other => None,
        }
    }

    /// The inputs, contiguous, for the backward pass.
    #[derive(Debug, Clone)]
    struct Saved {
        x0: FlexTensor,
        pred: FlexTensor,
    }

    /// The per-item losses `[B]`, and the contiguous inputs.
    fn forward(x0: FlexTensor, pred: FlexTensor) -> (FlexTensor, Saved) {
        let (x0, pred) = (contiguous(x0), contiguous(pred));
        let b = x0.layout().shape()[0];
        let (xv, pv) = (values(&x0), values(&pred));
        let n = xv.len().checked_div(b).unwrap_or(0);
        let loss: Vec<f32> = if n == 0 {
            vec![f32::NAN; b]
        } else {
            xv.par_chunks(n)
                .zip(pv.par_chunks(n))
                .map(|(x, p)| (squared_distance(x, p) / n as f64) as f32)
                .collect()
        };
        (tensor(loss, &[b]), Saved { x0, pred })
    }

    /// `Σ (x − p)²`, in f32 lanes added in f64.
    fn squared_distance(x: &[f32], p: &[f32]) -> f64 {
        let mut lanes = [0f32; LANES];
        let (xc, pc) = (x.chunks_exact(LANES), p.chunks_exact(LANES));
        let tail: f64 = xc
            .remainder()
            .iter()
            .zip(pc.remainder())
            .map(|(a, b)| f64::from((a - b) * (a - b)))
            .sum();
        for (xs, ps) in xc.zip(pc) {
            for ((l, a), b) in lanes.iter_mut().zip(xs).zip(ps) {
                *l += (a - b) * (a - b);
            }
        }
        lanes.iter().map(|&l| f64::from(l)).sum::<f64>() + tail
    }

    /// `∂pred = −2 (x0 − pred) · g[b] / n` (`∂x0` is its negation), for `g [B]`.
    fn gradient(saved: &Saved, g: FlexTensor, sign: f32) -> FlexTensor {
        let g = contiguous(g);
        let gv = values(&g);
        let (xv, pv) = (values(&saved.x0), values(&saved.pred));
        let b = gv.len();
        let n = xv.len().checked_div(b).unwrap_or(0);
        let mut out = zeros(xv.len());
        if n > 0 {
            let scale = sign * 2.0 / n as f32;
            out.par_chunks_mut(n)
                .zip(xv.par_chunks(n).zip(pv.par_chunks(n)))
                .zip(gv)
                .for_each(|((o, (x, p)), &gb)| {
                    let k = scale * gb;
                    for ((o, a), b) in o.iter_mut().zip(x).zip(p) {
                        *o = k * (a - b);
                    }
                });
        }
        tensor(out, saved.x0.layout().shape())
    }

    #[derive(Debug)]
    struct MseBackward;

    impl Backward<Flex, 2> for MseBackward {
        type State = Saved;

        fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [px0, ppred] = ops.parents;
            let g = grads.consume::<Flex>(&ops.node);
            if let Some(node) = px0 {
                grads.register::<Flex>(node.id, gradient(&ops.state, g.clone(), 1.0));
            }
            if let Some(node) = ppred {
                grads.register::<Flex>(node.id, gradient(&ops.state, g, -1.0));
            }
        }
    }

    fn autodiff(x0: bridge::AdTensor, pred: bridge::AdTensor) -> bridge::AdTensor {
        let (x0, gx0) = x0.into_parts();
        let (pred, gpred) = pred.into_parts();
        match MseBackward
            .prepare::<NoCheckpointing>([gx0, gpred])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (loss, saved) = forward(x0, pred);
                prep.finish(saved, loss)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(x0, pred).0),
        }
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{assert_close, grad_of, random};

    /// Forward on plain Flex, forward and both gradients on autodiff, against Burn's ops, with
    /// an item length that is not a multiple of the lanes and a per-item weighting of the loss
    /// (so that each item's gradient scale is checked).
    #[test]
    fn matches_reference() {
        let plain = Device::flex();
        let (x, p) = (random([5, 7, 13], &plain), random([5, 7, 13], &plain));
        assert_close(
            "forward",
            mse_per_item(x.clone(), p.clone()),
            mse_per_item_reference(x, p),
            1e-6,
        );
        let dev = Device::flex().autodiff();
        let x = random([5, 7, 13], &dev).require_grad();
        let p = random([5, 7, 13], &dev).require_grad();
        let w = random([5], &dev);
        let fast = (mse_per_item(x.clone(), p.clone()) * w.clone()).sum();
        let gf = fast.clone().backward();
        let slow = (mse_per_item_reference(x.clone(), p.clone()) * w).sum();
        let gs = slow.clone().backward();
        assert_close("loss", fast, slow, 1e-6);
        assert_close("∂x0", grad_of(&x, &gf), grad_of(&x, &gs), 1e-6);
        assert_close("∂pred", grad_of(&p, &gf), grad_of(&p, &gs), 1e-6);
    }

    /// The training shape's item length (174 × 128, rank 3): the lanes and the f64 total keep
    /// the reference's value.
    #[test]
    fn long_items_match() {
        let dev = Device::flex();
        let (x, p) = (random([3, 174, 128], &dev), random([3, 174, 128], &dev));
        assert_close(
            "long items",
            mse_per_item(x.clone(), p.clone()),
            mse_per_item_reference(x, p),
            1e-5,
        );
    }
}
