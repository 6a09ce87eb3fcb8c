//! Times each fused op against its generic-Burn reference at the paper's training shape
//! (forward alone on plain Flex, forward + backward on autodiff Flex).
//! `cargo run -p sinmdm-kernels --example bench_ops [B F C]`

use burn::prelude::*;
use burn::tensor::Distribution;
use sinmdm_kernels::*;
use std::time::Instant;

fn time(name: &str, iters: usize, mut f: impl FnMut()) {
    f();
    let mut ts: Vec<f64> = (0..iters)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ts.sort_by(f64::total_cmp);
    println!("{name:44} {:8.2} ms (min {:.2})", ts[ts.len() / 2], ts[0]);
}

fn rnd<const D: usize>(shape: [usize; D], dev: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), dev)
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let (b, f, c) = (
        *args.first().unwrap_or(&64),
        *args.get(1).unwrap_or(&128),
        *args.get(2).unwrap_or(&256),
    );
    let iters = 7;
    let dev = Device::flex();
    let ad = Device::flex().autodiff();
    println!("B={b} F={f} C={c}");
    let x = rnd([b, f, c], &dev);
    let w = rnd([c, c, 3], &dev);
    let bias = rnd([c], &dev);
    time("conv_k3 fwd (fused)", iters, || {
        let _ = conv_k3(x.clone(), w.clone(), bias.clone()).into_data();
    });
    time("conv_k3 fwd (burn conv1d)", iters, || {
        let _ = conv_k3_reference(x.clone(), w.clone(), bias.clone()).into_data();
    });
    let xa = rnd([b, f, c], &ad).require_grad();
    let wa = rnd([c, c, 3], &ad).require_grad();
    let ba = rnd([c], &ad).require_grad();
    time("conv_k3 f+b (fused)", iters, || {
        let _ = conv_k3(xa.clone(), wa.clone(), ba.clone()).sum().backward();
    });
    time("conv_k3 f+b (burn conv1d)", 3, || {
        let _ = conv_k3_reference(xa.clone(), wa.clone(), ba.clone()).sum().backward();
    });
    let x2 = rnd([b * f, c], &ad).require_grad();
    let w2 = rnd([c, c], &ad).require_grad();
    time("matmul [BF,C]x[C,C] f+b", iters, || {
        let _ = x2.clone().matmul(w2.clone()).sum().backward();
    });
}
