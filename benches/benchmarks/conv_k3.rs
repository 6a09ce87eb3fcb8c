//! The kernel-3 temporal convolution by each algorithm (im2col, Winograd F(4, 3) or F(6, 3)), forward
//! alone and forward + backward, at the shapes that matter: the paper's training step
//! (B = 64 × 128 frames, 256 → 256), the fast preset's (B = 11 × 96, 128 → 128, dilation 2) and
//! one sampling sequence (128 frames, 256 → 256). `Algorithm::for_shape` picks between them.
//! Each call runs inside the rayon pool, as the trainer's and the sampler's do.
//!
//! Run it with glibc told to keep freed memory:
//! `GLIBC_TUNABLES=glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=1073741824
//! cargo bench --bench main -- conv_k3`. By default glibc hands the big buffers of one call back
//! to the OS and the next call faults them in again, which here cost more than the arithmetic
//! (paper shape, forward: im2col 32 ms, Winograd 42 ms by default; 23 and 17 ms with the
//! tunables). A training step allocates in a steadier pattern: the same tunables gained it only
//! 3–5 % (`sinmdm bench step`), so the binary keeps glibc's defaults.

use burn::prelude::*;
use burn::tensor::Distribution;
use criterion::{Criterion, criterion_group};
use sinmdm::model::kernels::conv_k3::{Algorithm, conv_k3_dilated_with};
use std::time::Duration;

fn shape(c: &mut Criterion, name: &str, [b, f, cin, cout, d]: [usize; 5]) {
    let mut g = c.benchmark_group(format!("conv_k3/{name}"));
    g.sample_size(10).measurement_time(Duration::from_secs(5));
    for algorithm in [Algorithm::Im2col, Algorithm::Winograd] {
        let dev = Device::flex();
        let normal = Distribution::Normal(0.0, 1.0);
        let x = Tensor::<3>::random([b, f, cin], normal, &dev);
        let w = Tensor::<3>::random([cout, cin, 3], normal, &dev);
        let bias = Tensor::<1>::random([cout], normal, &dev);
        g.bench_function(format!("{algorithm:?}/forward"), |bench| {
            bench.iter(|| {
                rayon::scope(|_| {
                    conv_k3_dilated_with(x.clone(), w.clone(), bias.clone(), d, algorithm)
                        .into_data()
                })
            })
        });
        let dev = Device::flex().autodiff();
        let x = Tensor::<3>::random([b, f, cin], normal, &dev).require_grad();
        let w = Tensor::<3>::random([cout, cin, 3], normal, &dev).require_grad();
        let bias = Tensor::<1>::random([cout], normal, &dev).require_grad();
        g.bench_function(format!("{algorithm:?}/forward_backward"), |bench| {
            bench.iter(|| {
                rayon::scope(|_| {
                    let y = conv_k3_dilated_with(x.clone(), w.clone(), bias.clone(), d, algorithm);
                    let grads = y.sum().backward();
                    w.grad(&grads).map(|g| g.into_data())
                })
            })
        });
    }
    g.finish();
}

fn shapes(c: &mut Criterion) {
    shape(c, "paper_b64_f128_w256", [64, 128, 256, 256, 1]);
    shape(c, "fast_b11_f96_w128_d2", [11, 96, 128, 128, 2]);
    shape(c, "sample_b1_f128_w256", [1, 128, 256, 256, 1]);
}

criterion_group!(group, shapes);
