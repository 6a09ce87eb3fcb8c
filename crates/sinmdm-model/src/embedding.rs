//! Timestep embedding (MODEL.md §2.3): the integer diffusion step t ∈ 0..999 (not rescaled) goes
//! through a cos-first sinusoid of width `model_channels`, then Linear → SiLU → Linear to
//! `time_embed_dim`. Shapes: t `[B]` Int → sinusoid `[B, model_channels]` → emb `[B, time_embed_dim]`.

use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::silu;

use crate::channels_last::dense;

/// Frequencies `f_i = exp(−ln(10000)·i/half)`, i = 0..half, computed in f32 in the same order of
/// operations as the reference (scale, divide, exp).
pub fn sinusoid_frequencies(half: usize) -> Vec<f32> {
    let neg_log = -(10000f64.ln() as f32);
    (0..half)
        .map(|i| ((neg_log * i as f32) / half as f32).exp())
        .collect()
}

/// The sinusoidal embedding `[cos(t·f), sin(t·f)]` (cos first), `[B, dim]`. `dim` must be even.
pub fn sinusoid(t: Tensor<1, Int>, dim: usize) -> Tensor<2> {
    let half = dim / 2;
    let device = t.device();
    let [batch] = t.dims();
    let freqs =
        Tensor::<1>::from_data(TensorData::new(sinusoid_frequencies(half), [half]), &device)
            .reshape([1, half]);
    let args = t.float().reshape([batch, 1]) * freqs;
    Tensor::cat(vec![args.clone().cos(), args.sin()], 1)
}

/// The learned part of the timestep embedding: Linear(dim → embed) → SiLU → Linear(embed → embed)
/// (reference keys `time_embed.0` and `time_embed.2`).
#[derive(Module, Debug)]
pub struct TimestepEmbedding {
    /// `time_embed.0`: model_channels → time_embed_dim.
    pub(crate) linear1: Linear,
    /// `time_embed.2`: time_embed_dim → time_embed_dim.
    pub(crate) linear2: Linear,
    /// Width of the sinusoid (model_channels).
    pub(crate) dim: usize,
}

/// A Linear layer with PyTorch's default init U(±1/√fan_in) for weight and bias.
pub(crate) fn torch_linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    let k = 1.0 / (d_in as f64).sqrt();
    LinearConfig::new(d_in, d_out)
        .with_initializer(Initializer::Uniform { min: -k, max: k })
        .init(device)
}

impl TimestepEmbedding {
    /// A freshly initialised embedding (PyTorch default init).
    pub fn new(dim: usize, embed_dim: usize, device: &Device) -> Self {
        Self {
            linear1: torch_linear(dim, embed_dim, device),
            linear2: torch_linear(embed_dim, embed_dim, device),
            dim,
        }
    }

    /// `emb` from a precomputed sinusoid `[B, dim]`.
    pub fn forward_sinusoid(&self, sin: Tensor<2>) -> Tensor<2> {
        dense(&self.linear2, silu(dense(&self.linear1, sin)))
    }

    /// `emb [B, embed_dim]` for integer steps `t [B]`.
    pub fn forward(&self, t: Tensor<1, Int>) -> Tensor<2> {
        self.forward_sinusoid(sinusoid(t, self.dim))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoid_at_zero_is_ones_then_zeros() {
        let dev = Device::flex();
        let t = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64, 0], [2]), &dev);
        let e = sinusoid(t, 256).into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(e.len(), 512);
        for row in e.chunks(256) {
            assert!(row[..128].iter().all(|&v| v == 1.0));
            assert!(row[128..].iter().all(|&v| v == 0.0));
        }
    }

    #[test]
    fn sinusoid_matches_host_formula() {
        let dev = Device::flex();
        let t = Tensor::<1, Int>::from_data(TensorData::new(vec![803i64], [1]), &dev);
        let e = sinusoid(t, 256).into_data().try_into_vec::<f32>().unwrap();
        let f = sinusoid_frequencies(128);
        let mut worst = 0f32;
        for i in 0..128 {
            let a = 803.0f32 * f[i];
            worst = worst
                .max((e[i] - a.cos()).abs())
                .max((e[128 + i] - a.sin()).abs());
        }
        println!("sinusoid vs host max abs err {worst:e}");
        assert!(worst < 1e-6);
        assert!((f[127] - (-(10000f64.ln()) * 127.0 / 128.0).exp() as f32).abs() < 1e-9);
    }
}
