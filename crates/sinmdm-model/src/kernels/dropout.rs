//! Inverted dropout for training: `y = x · m / (1 − p)` with `m ~ Bernoulli(1 − p)` per element,
//! the identity off an autodiff device or at `p = 0` (as `burn::nn::Dropout`).
//!
//! Flex path: why not Burn's `Dropout`? At the CPU preset's shapes (~131k elements) Flex runs the
//! Bernoulli draw and both multiplies on one thread (its element-wise ops go parallel from 256k
//! elements), which with the backward multiply made dropout a visible slice of the serial part
//! of a training step. Here the mask is a counter-based hash of (call seed, element index): it
//! is drawn in parallel chunks, needs no buffer, and the backward pass recomputes it instead of
//! storing it. The call seed comes from the device's RNG, so `Device::seed` still makes a step
//! reproducible, independent of the thread count.

use burn::prelude::*;

/// `x · m / (1 − p)` with a fresh Bernoulli(1 − p) mask `m`, on an autodiff device; `x` itself
/// otherwise or when `p = 0`.
///
/// # Panics
/// If `p` is not in `[0, 1)` (a caller bug: `UNetConfig::validate` checks user values).
pub fn dropout(x: Tensor<3>, p: f64) -> Tensor<3> {
    assert!(
        (0.0..1.0).contains(&p),
        "dropout probability {p} not in [0, 1)"
    );
    if p == 0.0 || !x.device().is_autodiff() {
        return x;
    }
    #[cfg(feature = "flex")]
    if let Some(y) = fast::dropout(&x, p) {
        return y;
    }
    dropout_reference(x, p)
}

/// Burn's own `Dropout` (a Bernoulli tensor and two multiplies); the fallback for other
/// backends.
pub fn dropout_reference(x: Tensor<3>, p: f64) -> Tensor<3> {
    burn::nn::DropoutConfig::new(p).init().forward(x)
}

/// The Flex fast path: the hashed mask, its forward and backward, and the autodiff op.
#[cfg(feature = "flex")]
mod fast {
    use super::*;
    use burn::tensor::Distribution;
    use burn_autodiff::checkpoint::base::Checkpointer;
    use burn_autodiff::checkpoint::strategy::NoCheckpointing;
    use burn_autodiff::grads::Gradients;
    use burn_autodiff::ops::{Backward, Ops, OpsKind};
    use burn_flex::{Flex, FlexTensor};
    use rayon::prelude::*;

    use crate::kernels::bridge::{self, Placement};
    use crate::kernels::flex_buf::{contiguous, tensor, values, zeros};

    /// Elements per parallel task.
    const CHUNK: usize = 16 * 1024;

    /// One call's mask: element `i` is kept iff the top 32 bits of `hash(seed, i)` are ≥
    /// `threshold` (= p · 2³²), and kept values are multiplied by `scale` = 1 / (1 − p).
    #[derive(Clone, Copy, Debug)]
    pub(super) struct Mask {
        seed: u64,
        threshold: u64,
        scale: f32,
    }

    impl Mask {
        pub(super) fn new(seed: u64, p: f64) -> Self {
            Self {
                seed,
                threshold: (p * 4_294_967_296.0).round() as u64,
                scale: (1.0 / (1.0 - p)) as f32,
            }
        }

        /// The factor of element `i`: `scale` or 0.
        #[inline]
        pub(super) fn factor(&self, i: usize) -> f32 {
            let h = splitmix64(self.seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            if (h >> 32) >= self.threshold {
                self.scale
            } else {
                0.0
            }
        }

        /// `v · factor(i)` for every element, in parallel.
        pub(super) fn apply(&self, v: &[f32]) -> Vec<f32> {
            let mut out = zeros(v.len());
            out.par_chunks_mut(CHUNK)
                .zip(v.par_chunks(CHUNK))
                .enumerate()
                .for_each(|(chunk, (dst, src))| {
                    let base = chunk * CHUNK;
                    for (j, (o, &x)) in dst.iter_mut().zip(src).enumerate() {
                        *o = x * self.factor(base + j);
                    }
                });
            out
        }
    }

    /// SplitMix64's finaliser: a bijective 64-bit mix whose outputs pass BigCrush as a counter
    /// hash.
    fn splitmix64(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A 64-bit seed drawn from the device's RNG (two uniform draws, mixed), so that
    /// `Device::seed` governs the mask like it governs Burn's own random tensors.
    fn call_seed(device: &Device) -> u64 {
        let u = Tensor::<1>::random([2], Distribution::Default, device)
            .into_data()
            .try_into_vec::<f32>()
            // A float tensor on Flex is f32; a silent fallback would repeat one mask every call.
            .expect("a float tensor converts to f32");
        u.iter().fold(0x5EED_u64, |acc, v| {
            splitmix64(acc ^ u64::from(v.to_bits()))
        })
    }

    /// The fast path, or None if `x` is not a Flex autodiff tensor.
    pub(super) fn dropout(x: &Tensor<3>, p: f64) -> Option<Tensor<3>> {
        let input = [bridge::peek(x)];
        if bridge::placement(&input) != Placement::FlexAutodiff {
            return None;
        }
        let mask = Mask::new(call_seed(&x.device()), p);
        let [x] = input.map(bridge::into_ad);
        Some(bridge::from_ad(autodiff(x, mask)))
    }

    fn forward(x: FlexTensor, mask: Mask) -> FlexTensor {
        let x = contiguous(x);
        let shape: Vec<usize> = x.layout().shape().to_vec();
        tensor(mask.apply(values(&x)), &shape)
    }

    #[derive(Debug)]
    struct DropoutBackward;

    impl Backward<Flex, 1> for DropoutBackward {
        type State = Mask;

        fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [px] = ops.parents;
            let gy = grads.consume::<Flex>(&ops.node);
            if let Some(node) = px {
                // ∂x = m / (1 − p) · ∂y: the same mask, recomputed from its seed.
                grads.register::<Flex>(node.id, forward(gy, ops.state));
            }
        }
    }

    fn autodiff(x: bridge::AdTensor, mask: Mask) -> bridge::AdTensor {
        let (x, gx) = x.into_parts();
        match DropoutBackward
            .prepare::<NoCheckpointing>([gx])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(mask, forward(x, mask)),
            OpsKind::UnTracked(prep) => prep.finish(forward(x, mask)),
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn mask_keeps_the_expected_fraction_and_scales() {
            for p in [0.1, 0.5] {
                let mask = Mask::new(42, p);
                let n = 200_000;
                let kept = (0..n).filter(|&i| mask.factor(i) != 0.0).count();
                let frac = kept as f64 / n as f64;
                // Binomial sd ≈ 0.0011 at p = 0.5: 5 sd.
                assert!((frac - (1.0 - p)).abs() < 0.006, "p {p}: kept {frac}");
                let scale = (0..n).map(|i| mask.factor(i)).fold(0.0f32, f32::max);
                assert!((scale - (1.0 / (1.0 - p)) as f32).abs() < 1e-6);
            }
            // Different seeds give different masks (about half the decisions differ at p = 0.5).
            let (a, b) = (Mask::new(1, 0.5), Mask::new(2, 0.5));
            let differ = (0..10_000).filter(|&i| a.factor(i) != b.factor(i)).count();
            assert!((4_500..5_500).contains(&differ), "{differ}");
        }

        #[test]
        fn apply_matches_factor_across_chunks() {
            let mask = Mask::new(7, 0.3);
            let v: Vec<f32> = (0..3 * CHUNK + 5).map(|i| 1.0 + i as f32).collect();
            let out = mask.apply(&v);
            for i in [0, 1, CHUNK - 1, CHUNK, 2 * CHUNK + 3, 3 * CHUNK + 4] {
                assert_eq!(out[i], v[i] * mask.factor(i), "element {i}");
            }
        }
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{grad_of, random};

    fn host(t: Tensor<3>) -> Vec<f32> {
        t.into_data().try_into_vec::<f32>().expect("f32 tensor")
    }

    #[test]
    fn identity_off_autodiff_and_at_zero() {
        let x = random([2, 3, 4], &Device::flex());
        assert_eq!(host(dropout(x.clone(), 0.5)), host(x));
        let x = random([2, 3, 4], &Device::flex().autodiff());
        assert_eq!(host(dropout(x.clone(), 0.0)), host(x));
    }

    #[test]
    fn drops_scales_and_backpropagates_through_the_same_mask() {
        let dev = Device::flex().autodiff();
        let p = 0.25;
        // Strictly positive inputs, so a zero output means a dropped element.
        let x = (random([4, 50, 64], &dev).abs() + 0.1)
            .detach()
            .require_grad();
        let r = random([4, 50, 64], &dev);
        let y = dropout(x.clone(), p);
        let grads = (y.clone() * r.clone()).sum().backward();
        let (xs, ys, rs) = (host(x.clone()), host(y), host(r));
        let gx = host(grad_of(&x, &grads));
        let scale = (1.0 / (1.0 - p)) as f32;
        let mut kept = 0;
        for i in 0..xs.len() {
            if ys[i] == 0.0 {
                assert_eq!(gx[i], 0.0, "dropped element {i} has a gradient");
            } else {
                kept += 1;
                assert!(
                    (ys[i] - xs[i] * scale).abs() < 1e-6,
                    "element {i} not scaled"
                );
                assert!((gx[i] - rs[i] * scale).abs() < 1e-6, "element {i} gradient");
            }
        }
        let frac = kept as f64 / xs.len() as f64;
        assert!((frac - 0.75).abs() < 0.02, "kept {frac}");
    }

    #[test]
    fn every_call_draws_a_new_mask() {
        // (That `Device::seed` makes the masks reproducible is checked end to end, in separate
        // processes, by the CLI's interrupted-and-resumed training test: the seed is global to
        // the process, so an in-process test would race with the other tests' random draws.)
        let dev = Device::flex().autodiff();
        let x = Tensor::<3>::ones([2, 40, 32], &dev);
        let (a, b) = (host(dropout(x.clone(), 0.5)), host(dropout(x, 0.5)));
        let differ = a.iter().zip(&b).filter(|(u, v)| u != v).count();
        assert!(differ > a.len() / 3, "{differ} of {} differ", a.len());
    }
}
