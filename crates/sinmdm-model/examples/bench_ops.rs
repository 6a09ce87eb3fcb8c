//! Times each fused op against its generic-Burn reference at the paper's training shape
//! (forward alone on plain Flex, forward + backward on autodiff Flex).
//! `cargo run -p sinmdm-model --example bench_ops [B F C]`

use burn::prelude::*;
use burn::tensor::Distribution;
use sinmdm_model::kernels::*;
use std::time::Instant;

mod common;
use common::{cpu_ms, numeric_args};

fn time(name: &str, iters: usize, mut f: impl FnMut()) {
    f();
    let c0 = cpu_ms();
    let mut ts: Vec<f64> = (0..iters)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let cpu = (cpu_ms() - c0) / iters as f64;
    ts.sort_by(f64::total_cmp);
    println!(
        "{name:44} {:8.2} ms (min {:.2}, cpu {cpu:.1} ms/iter)",
        ts[ts.len() / 2],
        ts[0]
    );
}

fn rnd<const D: usize>(shape: [usize; D], dev: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), dev)
}

fn main() {
    sinmdm_model::allocator::keep_freed_memory();
    let args = numeric_args();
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
    let a2 = rnd([b * f, 3 * c], &dev);
    let w2d = rnd([3 * c, c], &dev);
    time("matmul 2D [BF,3C]x[3C,C] fwd", iters, || {
        let _ = a2.clone().matmul(w2d.clone()).into_data();
    });
    let a3 = rnd([b, f, 3 * c], &dev);
    let w3 = w2d.clone().unsqueeze::<3>();
    time("matmul batched [B,F,3C]x[1,3C,C] fwd", iters, || {
        let _ = a3.clone().matmul(w3.clone()).into_data();
    });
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
        let _ = conv_k3_reference(xa.clone(), wa.clone(), ba.clone())
            .sum()
            .backward();
    });
    let spec = GroupNormSpec {
        groups: 32,
        eps: 1e-5,
        activation: Activation::Silu,
    };
    let sa = rnd([b, c], &ad).require_grad();
    let ta = rnd([b, c], &ad).require_grad();
    time("group_norm_act f+b (fused)", iters, || {
        let _ = group_norm_act(xa.clone(), sa.clone(), ta.clone(), spec)
            .sum()
            .backward();
    });
    time("group_norm_act f+b (burn ops)", iters, || {
        let _ = group_norm_act_reference(xa.clone(), sa.clone(), ta.clone(), spec)
            .sum()
            .backward();
    });
    let s = rnd([b, c], &dev);
    time("group_norm_act fwd (fused)", iters, || {
        let _ = group_norm_act(x.clone(), s.clone(), s.clone(), spec).into_data();
    });
    let h = c / 64;
    let vsa = rnd([b, f, c + h], &ad).require_grad();
    let rpe = rnd([h, 3], &ad).require_grad();
    time("window_attention f+b (fused)", iters, || {
        let _ = window_attention(vsa.clone(), rpe.clone(), h)
            .sum()
            .backward();
    });
    time("window_attention f+b (burn ops)", iters, || {
        let _ = window_attention_reference(vsa.clone(), rpe.clone(), h)
            .sum()
            .backward();
    });
    // The loss at the training shape (the clip's 174 channels, channels first).
    let x0 = rnd([b, 174, f], &ad);
    let pred = rnd([b, 174, f], &ad).require_grad();
    time("mse_per_item f+b (fused)", iters, || {
        let _ = mse_per_item(x0.clone(), pred.clone()).mean().backward();
    });
    time("mse_per_item f+b (burn ops)", iters, || {
        let _ = mse_per_item_reference(x0.clone(), pred.clone())
            .mean()
            .backward();
    });
    let x2 = rnd([b * f, c], &ad).require_grad();
    let w2 = rnd([c, c], &ad).require_grad();
    time("matmul [BF,C]x[C,C] f+b", iters, || {
        let _ = x2.clone().matmul(w2.clone()).sum().backward();
    });
}
