//! Concatenation of two channels-last tensors along the channels: `[B, F, Ca]` and `[B, F, Cb]`
//! → `[B, F, Ca + Cb]` (the UNet's skip connection).
//!
//! Why not `Tensor::cat`: Flex copies the rows on the one thread that runs the autodiff graph
//! (16 MB at the paper's training shape), and its backward hands each input a strided slice of
//! the gradient, which the next op then copies to a dense buffer, serially again. Here both
//! passes copy rows in parallel, and the backward writes both dense gradients in one pass.

use burn::prelude::*;

/// `[a | b]` along the last axis. `a [B, F, Ca]`, `b [B, F, Cb]` → `[B, F, Ca + Cb]`.
///
/// # Panics
/// If the leading dimensions differ (a caller bug).
pub fn concat_channels(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    let ([ba, fa, _], [bb, fb, _]) = (a.dims(), b.dims());
    assert!(
        ba == bb && fa == fb,
        "concat_channels: {:?} and {:?}",
        a.dims(),
        b.dims()
    );
    #[cfg(feature = "flex")]
    if let Some(y) = fast::concat_channels(&a, &b) {
        return y;
    }
    concat_channels_reference(a, b)
}

/// The same with `Tensor::cat` (fallback and test oracle).
pub fn concat_channels_reference(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    Tensor::cat(vec![a, b], 2)
}

/// The Flex fast path: the row copies and the autodiff op.
#[cfg(feature = "flex")]
mod fast {
    use super::*;
    use burn_autodiff::checkpoint::base::Checkpointer;
    use burn_autodiff::checkpoint::strategy::NoCheckpointing;
    use burn_autodiff::grads::Gradients;
    use burn_autodiff::ops::{Backward, Ops, OpsKind};
    use burn_flex::{Flex, FlexTensor};
    use rayon::prelude::*;
    use std::mem::MaybeUninit;

    use crate::kernels::bridge::{self, Placement};
    use crate::kernels::flex_buf::{contiguous, tensor, values};
    use crate::kernels::unwritten::Unwritten;

    /// Rows per parallel task (64 rows of 512 channels: 128 KiB written).
    const ROWS_PER_TASK: usize = 64;

    /// The fast path, or None if the tensors are not both on Flex.
    pub(super) fn concat_channels(a: &Tensor<3>, b: &Tensor<3>) -> Option<Tensor<3>> {
        let inputs = [bridge::peek(a), bridge::peek(b)];
        match bridge::placement(&inputs) {
            Placement::Flex => {
                let [a, b] = inputs.map(bridge::into_flex);
                Some(bridge::from_flex(forward(a, b)))
            }
            Placement::FlexAutodiff => {
                let [a, b] = inputs.map(bridge::into_ad);
                Some(bridge::from_ad(autodiff(a, b)))
            }
            Placement::Other => None,
        }
    }

    /// `[B, F, C]` of a channels-last tensor.
    fn dims(t: &FlexTensor) -> [usize; 3] {
        let s = t.layout().shape();
        [s[0], s[1], s[2]]
    }

    #[allow(unsafe_code)] // The output's slots are all written: see the SAFETY note.
    fn forward(a: FlexTensor, b: FlexTensor) -> FlexTensor {
        let ([bs, f, ca], [_, _, cb]) = (dims(&a), dims(&b));
        if ca + cb == 0 {
            return tensor(Vec::new(), &[bs, f, 0]);
        }
        let (a, b) = (contiguous(a), contiguous(b));
        let (av, bv) = (values(&a), values(&b));
        let c = ca + cb;
        let mut out = Unwritten::new(bs * f * c);
        out.slots()
            .par_chunks_mut(ROWS_PER_TASK * c)
            .enumerate()
            .for_each(|(task, rows)| {
                let first = task * ROWS_PER_TASK;
                for (i, row) in rows.chunks_exact_mut(c).enumerate() {
                    let r = first + i;
                    let (left, right) = row.split_at_mut(ca);
                    left.write_copy_of_slice(&av[r * ca..(r + 1) * ca]);
                    right.write_copy_of_slice(&bv[r * cb..(r + 1) * cb]);
                }
            });
        // SAFETY: the tasks cover every row, and each row's two halves were both written.
        tensor(unsafe { out.assume_written() }, &[bs, f, c])
    }

    /// Splits `gy [B, F, Ca + Cb]` into `(∂a, ∂b)`, each only if wanted, in one parallel pass.
    #[allow(unsafe_code)] // The gradients' slots are all written: see the SAFETY note.
    fn backward(
        gy: FlexTensor,
        ca: usize,
        want: [bool; 2],
    ) -> (Option<FlexTensor>, Option<FlexTensor>) {
        let [bs, f, c] = dims(&gy);
        let cb = c - ca;
        if c == 0 {
            let empty = || tensor(Vec::new(), &[bs, f, 0]);
            return (want[0].then(empty), want[1].then(empty));
        }
        let gy = contiguous(gy);
        let g = values(&gy);
        let rows = bs * f;
        let mut ga = Unwritten::new(if want[0] { rows * ca } else { 0 });
        let mut gb = Unwritten::new(if want[1] { rows * cb } else { 0 });
        let tasks = rows.div_ceil(ROWS_PER_TASK);
        let (pa, pb) = (
            pieces(&mut ga, ROWS_PER_TASK * ca, tasks),
            pieces(&mut gb, ROWS_PER_TASK * cb, tasks),
        );
        pa.into_par_iter()
            .zip(pb)
            .enumerate()
            .for_each(|(task, (da, db))| {
                let first = task * ROWS_PER_TASK;
                let here = ROWS_PER_TASK.min(rows - first);
                for i in 0..here {
                    let src = &g[(first + i) * c..(first + i + 1) * c];
                    if want[0] {
                        da[i * ca..(i + 1) * ca].write_copy_of_slice(&src[..ca]);
                    }
                    if want[1] {
                        db[i * cb..(i + 1) * cb].write_copy_of_slice(&src[ca..]);
                    }
                }
            });
        // SAFETY: a wanted side's pieces are one per task, and each task wrote all its rows;
        // an unwanted side has no slots.
        let (ga, gb) = unsafe { (ga.assume_written(), gb.assume_written()) };
        (
            want[0].then(|| tensor(ga, &[bs, f, ca])),
            want[1].then(|| tensor(gb, &[bs, f, cb])),
        )
    }

    /// `u`'s slots in pieces of `len` (the last may be shorter), padded with empty pieces to
    /// `tasks` (an unwanted gradient is an empty buffer: every task gets an empty piece).
    fn pieces(u: &mut Unwritten, len: usize, tasks: usize) -> Vec<&mut [MaybeUninit<f32>]> {
        let mut v: Vec<_> = u.slots().chunks_mut(len.max(1)).collect();
        v.resize_with(tasks, Default::default);
        v
    }

    #[derive(Debug)]
    struct ConcatBackward;

    impl Backward<Flex, 2> for ConcatBackward {
        /// The channel count of the first input.
        type State = usize;

        fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [pa, pb] = ops.parents;
            let gy = grads.consume::<Flex>(&ops.node);
            let (ga, gb) = backward(gy, ops.state, [pa.is_some(), pb.is_some()]);
            for (parent, grad) in [(pa, ga), (pb, gb)] {
                if let (Some(node), Some(grad)) = (parent, grad) {
                    grads.register::<Flex>(node.id, grad);
                }
            }
        }
    }

    fn autodiff(a: bridge::AdTensor, b: bridge::AdTensor) -> bridge::AdTensor {
        let ((a, na), (b, nb)) = (a.into_parts(), b.into_parts());
        let ca = dims(&a)[2];
        match ConcatBackward
            .prepare::<NoCheckpointing>([na, nb])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(ca, forward(a, b)),
            OpsKind::UnTracked(prep) => prep.finish(forward(a, b)),
        }
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{assert_close, grad_of, random};

    /// Values and both gradients against `Tensor::cat`, on shapes with a last partial task, a
    /// strided input and one side without a gradient.
    #[test]
    fn matches_tensor_cat_values_and_gradients() {
        let dev = Device::flex().autodiff();
        for (b, f, ca, cb) in [
            (1, 1, 1, 2),
            (2, 37, 5, 3),
            (3, 64, 16, 8),
            (2, 130, 24, 40),
        ] {
            let name = |w: &str| format!("{w} ({b}, {f}, {ca} + {cb})");
            let a = random([b, f, ca], &dev).require_grad();
            // A transposed view, made contiguous by the op.
            let bt = random([b, cb, f], &dev).require_grad();
            let r = random([b, f, ca + cb], &dev);
            let fast = concat_channels(a.clone(), bt.clone().swap_dims(1, 2));
            let reference = concat_channels_reference(a.clone(), bt.clone().swap_dims(1, 2));
            assert_close(&name("y"), fast.clone(), reference.clone(), 0.0);
            let gf = (fast * r.clone()).sum().backward();
            let gr = (reference * r.clone()).sum().backward();
            assert_close(&name("∂a"), grad_of(&a, &gf), grad_of(&a, &gr), 0.0);
            assert_close(&name("∂b"), grad_of(&bt, &gf), grad_of(&bt, &gr), 0.0);
            // Only the second input tracked.
            let a0 = random([b, f, ca], &dev);
            let g = (concat_channels(a0, bt.clone().swap_dims(1, 2)) * r.clone())
                .sum()
                .backward();
            let want = r.clone().narrow(2, ca, cb).swap_dims(1, 2);
            assert_close(&name("∂b alone"), grad_of(&bt, &g), want, 0.0);
        }
        // No channels at all: an empty result, as Tensor::cat gives.
        let empty = Tensor::<3>::zeros([2, 3, 0], &dev);
        assert_eq!(concat_channels(empty.clone(), empty).dims(), [2, 3, 0]);
        // Plain Flex (inference).
        let plain = Device::flex();
        let (a, b) = (random([2, 9, 3], &plain), random([2, 9, 4], &plain));
        assert_close(
            "plain",
            concat_channels(a.clone(), b.clone()),
            concat_channels_reference(a, b),
            0.0,
        );
    }
}
