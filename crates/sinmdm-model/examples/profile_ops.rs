//! Times the network's building blocks (forward + backward on an autodiff Flex device) at the
//! paper's training shape, to see where a training step spends its time.
//! `cargo run -p sinmdm-model --example profile_ops [B F]`

use burn::nn::conv::Conv1dConfig;
use burn::nn::{GroupNormConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::Distribution;
use burn::tensor::activation::silu;
use std::time::Instant;

fn time(name: &str, iters: usize, mut f: impl FnMut()) {
    f();
    let mut ts = vec![];
    for _ in 0..iters {
        let s = Instant::now();
        f();
        ts.push(s.elapsed().as_secs_f64() * 1e3);
    }
    ts.sort_by(f64::total_cmp);
    println!("{name:40} {:8.1} ms", ts[ts.len() / 2]);
}

fn main() {
    sinmdm_model::allocator::keep_freed_memory();
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (b, f) = (*args.first().unwrap_or(&64), *args.get(1).unwrap_or(&128));
    let c = 256;
    let dev = Device::flex().autodiff();
    let x0 = Tensor::<3>::random([b, c, f], Distribution::Normal(0.0, 1.0), &dev).require_grad();
    let x = || x0.clone();
    let gn = GroupNormConfig::new(32, c).init(&dev);
    time("groupnorm+silu (burn-nn) f+b", 5, || {
        let y = silu(gn.forward(x()));
        let _ = y.sum().backward();
    });
    time("groupnorm+silu (fused stats) f+b", 5, || {
        let xi = x();
        let g = xi.clone().reshape([b, 32, c / 32 * f]);
        let mean = g.clone().mean_dim(2);
        let msq = g.clone().square().mean_dim(2);
        let var = msq - mean.clone().square();
        let inv = (var + 1e-5).sqrt().recip();
        let y = ((g - mean) * inv).reshape([b, c, f]);
        let y = silu(
            y * gn.gamma.as_ref().unwrap().val().reshape([1, c, 1])
                + gn.beta.as_ref().unwrap().val().reshape([1, c, 1]),
        );
        let _ = y.sum().backward();
    });
    let conv = Conv1dConfig::new(c, c, 3)
        .with_padding(PaddingConfig1d::Explicit(1, 1))
        .init(&dev);
    time("conv1d k3 256->256 f+b", 5, || {
        let _ = conv.forward(x()).sum().backward();
    });
    time("conv1d k3 256->256 fwd", 5, || {
        let _ = conv.forward(x()).sum().into_scalar::<f32>();
    });
    let w = Tensor::<2>::random([3 * c, c], Distribution::Normal(0.0, 0.05), &dev).require_grad();
    let xt = Tensor::<3>::random([b, f, c], Distribution::Normal(0.0, 1.0), &dev).require_grad();
    time("conv as matmul (channels-last) f+b", 5, || {
        // [B, F, C] layout: unfold the 3 taps into [B*F, 3C] and one GEMM.
        let p = xt
            .clone()
            .pad([(1, 1), (0, 0)], burn::tensor::ops::PadMode::Constant(0.0));
        let taps = Tensor::cat(
            vec![
                p.clone().narrow(1, 0, f),
                p.clone().narrow(1, 1, f),
                p.narrow(1, 2, f),
            ],
            2,
        );
        let y = taps.reshape([b * f, 3 * c]).matmul(w.clone());
        let _ = y.sum().backward();
    });
    let lin = Tensor::<2>::random([c, c], Distribution::Normal(0.0, 0.05), &dev).require_grad();
    let x2 = Tensor::<2>::random([b * f, c], Distribution::Normal(0.0, 1.0), &dev).require_grad();
    time("matmul [B*F,256]x[256,256] f+b", 5, || {
        let _ = x2.clone().matmul(lin.clone()).sum().backward();
    });
    time("elementwise add f+b", 5, || {
        let _ = (x() + x()).sum().backward();
    });
    time("sum backward only f+b", 5, || {
        let _ = x().sum().backward();
    });
    let xi = Device::flex();
    let xs = Tensor::<3>::random([b, c, f], Distribution::Normal(0.0, 1.0), &xi);
    time("elementwise add (no autodiff)", 5, || {
        let _ = (xs.clone() + xs.clone()).sum().into_scalar::<f32>();
    });
    time("silu (no autodiff)", 5, || {
        let _ = silu(xs.clone()).sum().into_scalar::<f32>();
    });
}
