//! The residual connection `x + h` of two tensors of one shape (the ResBlocks without a skip
//! projection).
//!
//! Why not `x + h`: Flex adds on the one thread that runs the autodiff graph below 4 Mi
//! elements, and the paper's training activations have 2 Mi (24 MB read and written per add
//! while the other cores wait). Here the add runs in parallel chunks; its backward hands the
//! output gradient to both inputs, as Burn's add does.

use burn::prelude::*;

/// `x + h`, element by element.
///
/// # Panics
/// If the shapes differ (a caller bug).
pub fn residual_add(x: Tensor<3>, h: Tensor<3>) -> Tensor<3> {
    assert_eq!(x.dims(), h.dims(), "residual_add: shapes");
    #[cfg(feature = "flex")]
    if let Some(y) = fast::residual_add(&x, &h) {
        return y;
    }
    residual_add_reference(x, h)
}

/// The same with Burn's add (fallback and test oracle).
pub fn residual_add_reference(x: Tensor<3>, h: Tensor<3>) -> Tensor<3> {
    x + h
}

/// The Flex fast path: the parallel add and the autodiff op.
#[cfg(feature = "flex")]
mod fast {
    use super::*;
    use burn_autodiff::checkpoint::base::Checkpointer;
    use burn_autodiff::checkpoint::strategy::NoCheckpointing;
    use burn_autodiff::grads::Gradients;
    use burn_autodiff::ops::{Backward, Ops};
    use burn_flex::{Flex, FlexTensor};
    use rayon::prelude::*;

    use crate::kernels::bridge::{self, Placement};
    use crate::kernels::flex_buf::{contiguous, tensor, values};
    use crate::kernels::unwritten::Unwritten;

    /// Elements per parallel task; a smaller tensor (a sampling step's) is one task, on the
    /// calling thread.
    const CHUNK: usize = 32 * 1024;

    /// The fast path, or None if the tensors are not both on Flex.
    pub(super) fn residual_add(x: &Tensor<3>, h: &Tensor<3>) -> Option<Tensor<3>> {
        let inputs = [bridge::peek(x), bridge::peek(h)];
        match bridge::placement(&inputs) {
            Placement::Flex => {
                let [x, h] = inputs.map(bridge::into_flex);
                Some(bridge::from_flex(forward(x, h)))
            }
            Placement::FlexAutodiff => {
                let [x, h] = inputs.map(bridge::into_ad);
                Some(bridge::from_ad(autodiff(x, h)))
            }
            Placement::Other => None,
        }
    }

    #[allow(unsafe_code)] // The output's slots are all written: see the SAFETY note.
    fn forward(x: FlexTensor, h: FlexTensor) -> FlexTensor {
        let shape: Vec<usize> = x.layout().shape().to_vec();
        let (x, h) = (contiguous(x), contiguous(h));
        let (xv, hv) = (values(&x), values(&h));
        let mut out = Unwritten::new(xv.len());
        out.slots()
            .par_chunks_mut(CHUNK)
            .zip(xv.par_chunks(CHUNK).zip(hv.par_chunks(CHUNK)))
            .for_each(|(dst, (a, b))| add_into(dst, a, b));
        // SAFETY: the chunks of `out` pair with the chunks of `x` and `h` of the same length,
        // and `add_into` writes every slot of its chunk.
        tensor(unsafe { out.assume_written() }, &shape)
    }

    /// `dst[i] = a[i] + b[i]` (three slices of one length).
    #[multiversion::multiversion(targets("x86_64+avx2+fma"))]
    fn add_into(dst: &mut [std::mem::MaybeUninit<f32>], a: &[f32], b: &[f32]) {
        for ((d, &u), &v) in dst.iter_mut().zip(a).zip(b) {
            d.write(u + v);
        }
    }

    #[derive(Debug)]
    struct ResidualBackward;

    impl Backward<Flex, 2> for ResidualBackward {
        type State = ();

        fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [px, ph] = ops.parents;
            let gy = grads.consume::<Flex>(&ops.node);
            // ∂x = ∂h = ∂y: one buffer, shared (reference counted).
            match (px, ph) {
                (Some(x), Some(h)) => {
                    grads.register::<Flex>(x.id, gy.clone());
                    grads.register::<Flex>(h.id, gy);
                }
                (Some(node), None) | (None, Some(node)) => grads.register::<Flex>(node.id, gy),
                (None, None) => {}
            }
        }
    }

    fn autodiff(x: bridge::AdTensor, h: bridge::AdTensor) -> bridge::AdTensor {
        let ((x, nx), (h, nh)) = (x.into_parts(), h.into_parts());
        ResidualBackward
            .prepare::<NoCheckpointing>([nx, nh])
            .compute_bound()
            .stateless(forward(x, h))
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{assert_close, grad_of, random};

    /// Values and both gradients against Burn's add, across a chunk boundary and with a
    /// strided input; and on plain Flex.
    #[test]
    fn matches_burns_add_values_and_gradients() {
        let dev = Device::flex().autodiff();
        for [b, f, c] in [[1, 1, 3], [2, 130, 257], [4, 64, 256]] {
            let x = random([b, f, c], &dev).require_grad();
            let ht = random([b, c, f], &dev).require_grad();
            let r = random([b, f, c], &dev);
            let fast = residual_add(x.clone(), ht.clone().swap_dims(1, 2));
            let reference = residual_add_reference(x.clone(), ht.clone().swap_dims(1, 2));
            assert_close("y", fast.clone(), reference.clone(), 0.0);
            let gf = (fast * r.clone()).sum().backward();
            let gr = (reference * r.clone()).sum().backward();
            assert_close("∂x", grad_of(&x, &gf), grad_of(&x, &gr), 0.0);
            assert_close("∂h", grad_of(&ht, &gf), grad_of(&ht, &gr), 0.0);
        }
        let plain = Device::flex();
        let (x, h) = (random([2, 5, 7], &plain), random([2, 5, 7], &plain));
        assert_close(
            "plain",
            residual_add(x.clone(), h.clone()),
            residual_add_reference(x, h),
            0.0,
        );
    }
}
