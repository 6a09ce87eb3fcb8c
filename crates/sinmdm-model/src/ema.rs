//! Exponential moving average (EMA) of the weights, an option of the training recipe
//! ([`crate::train::TrainConfig::ema`]; the reference has none). After optimizer step s the
//! average moves toward the weights with the decay `min(d, (1 + s) / (10 + s))`, so the first
//! steps are not dominated by the initialisation. Inference and saved models use the average;
//! the optimizer keeps working on the raw weights.
//!
//! The average is kept on the host, one `Vec<f32>` per parameter in module visit order (the
//! order in which [`Module::visit`] and [`Module::map`] walk the network), and stored in
//! checkpoints as one little-endian f32 blob, so a resumed run continues it exactly. The update
//! reads every parameter back each step: a memory copy on the CPU backend (1.4 M floats at the
//! fast width), but a device→host sync per parameter on a GPU, where an on-device average would
//! be the better design.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::prelude::*;

use crate::error::{Error, Result};
use crate::unet::UNet;

/// The running average of a network's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Ema {
    decay: f64,
    values: Vec<Vec<f32>>,
}

/// Every float parameter's values, in visit order.
fn parameters(model: &UNet) -> Vec<Vec<f32>> {
    struct Collect(Vec<Vec<f32>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            // Converting to f32 cannot fail for a float parameter; an empty entry (never seen)
            // would make `from_bytes` refuse the blob rather than mix up parameters.
            let data = param.val().into_data().try_into_vec_as::<f32>();
            self.0.push(data.unwrap_or_default());
        }
    }
    let mut c = Collect(Vec::new());
    model.visit(&mut c);
    c.0
}

impl Ema {
    /// An average that starts at `model`'s weights.
    pub fn new(decay: f64, model: &UNet) -> Self {
        Self {
            decay,
            values: parameters(model),
        }
    }

    /// The decay used after optimizer step `step` (1-based: the count of steps done).
    pub fn decay_at(&self, step: usize) -> f64 {
        let s = step as f64;
        self.decay.min((1.0 + s) / (10.0 + s))
    }

    /// Moves the average toward `model`'s weights after optimizer step `step` (steps done).
    pub fn update(&mut self, model: &UNet, step: usize) {
        self.update_with(&parameters(model), step);
    }

    /// [`Ema::update`] from the weights' values in visit order (as the optimizer returns them,
    /// so the network is not read again). Tensors whose size does not match are left alone.
    pub fn update_with(&mut self, weights: &[Vec<f32>], step: usize) {
        use rayon::prelude::*;
        let d = self.decay_at(step) as f32;
        // Parameters in parallel: at the CPU preset this runs every step, beside the network.
        self.values
            .par_iter_mut()
            .zip(weights)
            .for_each(|(avg, cur)| blend_matching(avg, cur, d));
    }

    /// The average's tensors (visit order) and the decay after optimizer step `step`, for an
    /// optimizer that blends each tensor as soon as it has updated it
    /// ([`crate::adamw::AdamW::step_averaged`]: the same result as [`Ema::update_with`] on its
    /// new values, without a second pass over them).
    pub(crate) fn blend_targets(&mut self, step: usize) -> (&mut [Vec<f32>], f32) {
        let d = self.decay_at(step) as f32;
        (&mut self.values, d)
    }

    /// `model` with its weights replaced by the average.
    pub fn apply(&self, model: UNet) -> UNet {
        struct Assign<'a> {
            values: std::slice::Iter<'a, Vec<f32>>,
        }
        impl ModuleMapper for Assign<'_> {
            fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
                match self.values.next() {
                    Some(v) => param.map(|t| {
                        let (shape, device) = (t.shape(), t.device());
                        Tensor::from_data(TensorData::new(v.clone(), shape), &device)
                    }),
                    None => param,
                }
            }
        }
        model.map(&mut Assign {
            values: self.values.iter(),
        })
    }

    /// The average as one little-endian f32 blob (for checkpoints).
    pub fn to_bytes(&self) -> Vec<u8> {
        self.values
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect()
    }

    /// Reads a blob written by [`Ema::to_bytes`] for a network shaped like `model`.
    pub fn from_bytes(decay: f64, bytes: &[u8], model: &UNet) -> Result<Self> {
        let sizes: Vec<usize> = parameters(model).iter().map(Vec::len).collect();
        let total: usize = sizes.iter().sum();
        if bytes.len() != 4 * total {
            return Err(Error::Invalid(format!(
                "the weight average holds {} bytes, the network needs {}",
                bytes.len(),
                4 * total
            )));
        }
        let mut floats = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
        let values = sizes
            .iter()
            .map(|&n| floats.by_ref().take(n).collect())
            .collect();
        Ok(Self { decay, values })
    }
}

/// [`blend`] where the sizes match; a tensor whose size does not match is left alone.
pub(crate) fn blend_matching(avg: &mut [f32], cur: &[f32], d: f32) {
    if avg.len() == cur.len() {
        blend(avg, cur, d);
    }
}

/// `avg ← d·avg + (1 − d)·cur`, vectorised for the CPU it runs on (the same result on any).
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn blend(avg: &mut [f32], cur: &[f32], d: f32) {
    for (a, &p) in avg.iter_mut().zip(cur) {
        *a = d * *a + (1.0 - d) * p;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::UNetConfig;

    fn tiny(dev: &Device) -> UNet {
        UNetConfig::paper(5).with_width(32).init(dev).unwrap()
    }

    #[test]
    fn decay_warms_up_then_holds() {
        let dev = Device::flex();
        let ema = Ema::new(0.99, &tiny(&dev));
        assert!((ema.decay_at(0) - 0.1).abs() < 1e-12);
        assert!((ema.decay_at(10) - 11.0 / 20.0).abs() < 1e-12);
        assert_eq!(ema.decay_at(100_000), 0.99);
    }

    #[test]
    fn update_moves_toward_the_weights_and_round_trips() {
        let dev = Device::flex();
        let a = tiny(&dev);
        let mut ema = Ema::new(0.5, &a);
        // A second network with other weights: the average after one update at step 100
        // (decay 0.5) is the midpoint.
        dev.seed(99);
        let b = tiny(&dev);
        ema.update(&b, 100);
        let (pa, pb) = (parameters(&a), parameters(&b));
        let applied = parameters(&ema.apply(tiny(&dev)));
        let mut moved = 0usize;
        for ((x, y), z) in pa.iter().zip(&pb).zip(&applied) {
            for ((x, y), z) in x.iter().zip(y).zip(z) {
                assert!((0.5 * (x + y) - z).abs() <= 1e-6);
                moved += usize::from(x != y);
            }
        }
        assert!(moved > 1000, "the two networks barely differ ({moved})");
        let back = Ema::from_bytes(0.5, &ema.to_bytes(), &a).unwrap();
        assert_eq!(back, ema);
        let err = Ema::from_bytes(0.5, &ema.to_bytes()[4..], &a).unwrap_err();
        assert!(err.to_string().contains("weight average"), "{err}");
    }
}
