//! Test helpers: seeded random tensors and element-wise comparison with a printed error.

use burn::prelude::*;
use burn::tensor::Distribution;
use burn::tensor::Gradients;

/// A standard-normal tensor.
pub(crate) fn random<const D: usize>(shape: [usize; D], dev: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), dev)
}

/// The gradient of `t` (panics if it has none: the test expects one).
pub(crate) fn grad_of<const D: usize>(t: &Tensor<D>, grads: &Gradients) -> Tensor<D> {
    t.grad(grads).expect("tensor has a gradient")
}

/// Asserts max |a − b| ≤ tol · max(1, max |b|) and prints the error.
pub(crate) fn assert_close<const D: usize>(name: &str, a: Tensor<D>, b: Tensor<D>, tol: f32) {
    assert_eq!(a.dims(), b.dims(), "{name}: shapes");
    let a = a.into_data().try_into_vec::<f32>().unwrap();
    let b = b.into_data().try_into_vec::<f32>().unwrap();
    // `f32::max` below would drop a NaN (an unwritten slot reads as NaN in the tests).
    assert!(
        a.iter().chain(&b).all(|v| v.is_finite()),
        "{name}: a non-finite value"
    );
    let err = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    let scale = b.iter().map(|v| v.abs()).fold(0f32, f32::max);
    println!("{name}: max abs err {err:.3e} (max |ref| {scale:.3e})");
    assert!(
        scale > 0.0,
        "{name}: reference is all zero, the test proves nothing"
    );
    assert!(
        err <= tol * scale.max(1.0),
        "{name}: {err:e} > {tol:e} × {scale:e}"
    );
}
