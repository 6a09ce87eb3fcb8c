//! AdamW with decoupled weight decay, the reference's optimizer (`torch.optim.AdamW`), on host
//! buffers. Per parameter tensor, with its own step count t (a tensor that gets no gradient in a
//! step is left as it is, optimizer state included, as torch and Burn do):
//!
//! ```text
//! m ← β1·m + (1 − β1)·g        v ← β2·v + (1 − β2)·g²
//! p ← p·(1 − lr·λ) − lr · (m / (1 − β1^t)) / (√(v / (1 − β2^t)) + ε)
//! ```
//!
//! in f32, in the order Burn's `AdamW` computes it (the unit test holds the two together).
//!
//! Why not Burn's `AdamW`: it runs about a dozen element-wise tensor ops per parameter tensor,
//! and at the CPU preset's sizes (72 tensors, 1.4 M floats, none above Flex's 256k-element
//! threshold for parallel element-wise ops) each runs on one thread and allocates: 7.7 ms of an
//! 84 ms step. Here every parameter and gradient is read once, all tensors are updated in
//! parallel, and the trainer's weight average is blended in the same task as each tensor's
//! update ([`AdamW::step_averaged`]), instead of a second pass over a copy of the new values.
//! On a GPU device this is a device → host → device copy of every parameter each step (as the weight average already is): there, Burn's on-device optimizer would be the
//! better design.
//!
//! The state serialises to one little-endian blob for checkpoints ([`AdamW::to_bytes`]).

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::unet::UNet;

/// First bytes of a serialised state (a checkpoint's optimizer blob).
const MAGIC: &[u8; 13] = b"SINMDM-ADAMW1";

/// The optimizer: hyper-parameters and one state per parameter tensor, in module visit order.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamW {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    weight_decay: f32,
    states: Vec<State>,
}

/// One parameter tensor's moments; empty before its first gradient.
#[derive(Clone, Debug, Default, PartialEq)]
struct State {
    time: u32,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// Every float parameter (and its gradient, taken out of `grads`), in visit order, as jobs that
/// copy it to the host: run in parallel afterwards (one after the other in the visit, those
/// copies were a serial 15 % of the paper step's single-threaded stretches).
struct Collect<'a> {
    grads: &'a mut GradientsParams,
    values: Vec<HostCopy>,
    gradients: Vec<Option<HostCopy>>,
}

/// A parameter's (or gradient's) copy to the host, to be run on any thread.
type HostCopy = Box<dyn FnOnce() -> Vec<f32> + Send>;

/// The job copying `t` to the host. A float parameter always converts to f32; an empty vector
/// (never seen) would make the update skip it rather than mix parameters up.
fn host_copy<const D: usize>(t: Tensor<D>) -> HostCopy {
    Box::new(move || t.into_data().try_into_vec_as::<f32>().unwrap_or_default())
}

impl ModuleVisitor for Collect<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.values.push(host_copy(param.val()));
        self.gradients
            .push(self.grads.remove::<D>(param.id).map(host_copy));
    }
}

/// Writes the updated values back into the parameters that had a gradient.
struct Assign {
    updated: std::vec::IntoIter<(Vec<f32>, bool)>,
}

impl ModuleMapper for Assign {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        match self.updated.next() {
            Some((values, true)) => param.map(|t| {
                let (shape, device) = (t.shape(), t.device());
                let tracked = t.is_require_grad();
                let t = Tensor::from_data(TensorData::new(values, shape), &device);
                if tracked { t.require_grad() } else { t }
            }),
            _ => param,
        }
    }
}

impl AdamW {
    /// The reference's settings: β = (0.9, 0.999), ε = 1e-8, no weight decay.
    pub fn reference() -> Self {
        Self::new(0.9, 0.999, 1e-8, 0.0)
    }

    /// AdamW with these hyper-parameters and no state yet.
    pub fn new(beta_1: f32, beta_2: f32, epsilon: f32, weight_decay: f32) -> Self {
        Self {
            beta_1,
            beta_2,
            epsilon,
            weight_decay,
            states: Vec::new(),
        }
    }

    /// One step at learning rate `lr`: returns the updated network and every parameter's new
    /// values in visit order (for [`crate::ema::Ema::update_with`]).
    pub fn step(&mut self, lr: f64, model: UNet, grads: GradientsParams) -> (UNet, Vec<Vec<f32>>) {
        let (model, values) = self.step_inner(lr, model, grads, None, true);
        (model, values.unwrap_or_default())
    }

    /// [`AdamW::step`] that also blends each tensor into a weight average (`average`: its
    /// tensors in visit order and the decay, from `Ema::blend_targets`) in the same parallel
    /// task, right after updating it, and hands no values back: the same average as
    /// `Ema::update_with` on the values [`AdamW::step`] returns, without their copy and a
    /// second pass over them.
    pub(crate) fn step_averaged(
        &mut self,
        lr: f64,
        model: UNet,
        grads: GradientsParams,
        average: Option<(&mut [Vec<f32>], f32)>,
    ) -> UNet {
        self.step_inner(lr, model, grads, average, false).0
    }

    /// The step; the new values are returned (copied) when `keep_values`.
    fn step_inner(
        &mut self,
        lr: f64,
        model: UNet,
        mut grads: GradientsParams,
        average: Option<(&mut [Vec<f32>], f32)>,
        keep_values: bool,
    ) -> (UNet, Option<Vec<Vec<f32>>>) {
        let mut c = Collect {
            grads: &mut grads,
            values: Vec::new(),
            gradients: Vec::new(),
        };
        model.visit(&mut c);
        let (mut values, gradients): (Vec<Vec<f32>>, Vec<Option<Vec<f32>>>) = c
            .values
            .into_par_iter()
            .zip(c.gradients)
            .map(|(v, g)| (v(), g.map(|g| g())))
            .unzip();
        self.states.resize_with(values.len(), State::default);
        let hyper = (self.beta_1, self.beta_2, self.epsilon, self.weight_decay);
        // Each tensor's place in the average (none past its end, or without one).
        let n = values.len();
        let (targets, decay): (Vec<Option<&mut Vec<f32>>>, f32) = match average {
            Some((avg, d)) => (
                avg.iter_mut()
                    .map(Some)
                    .chain(std::iter::repeat_with(|| None))
                    .take(n)
                    .collect(),
                d,
            ),
            None => ((0..n).map(|_| None).collect(), 0.0),
        };
        // Which tensors were updated (had a gradient of their own size): only those are written.
        let done: Vec<bool> = values
            .par_iter_mut()
            .zip(&gradients)
            .zip(&mut self.states)
            .zip(targets)
            .map(|(((p, g), state), target)| {
                let updated = match g.as_deref() {
                    Some(g) if g.len() == p.len() && !p.is_empty() => {
                        update(p, g, state, lr, hyper);
                        true
                    }
                    _ => false,
                };
                if let Some(avg) = target {
                    crate::ema::blend_matching(avg, p, decay);
                }
                updated
            })
            .collect();
        let (updated, kept): (Vec<(Vec<f32>, bool)>, _) = if keep_values {
            (values.par_iter().cloned().zip(done).collect(), Some(values))
        } else {
            (values.into_iter().zip(done).collect(), None)
        };
        let model = model.map(&mut Assign {
            updated: updated.into_iter(),
        });
        (model, kept)
    }

    /// The state as one little-endian blob: magic, tensor count, then per tensor its step count,
    /// length and the two moments.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend((self.states.len() as u64).to_le_bytes());
        for s in &self.states {
            out.extend(s.time.to_le_bytes());
            out.extend((s.m.len() as u64).to_le_bytes());
            for x in s.m.iter().chain(&s.v) {
                out.extend(x.to_le_bytes());
            }
        }
        out
    }

    /// Restores the state of [`AdamW::to_bytes`] into an optimizer with `self`'s settings.
    pub fn with_state(mut self, bytes: &[u8]) -> Result<Self> {
        let bad = |why: &str| Error::Invalid(format!("the optimizer state {why}"));
        let rest = bytes.strip_prefix(MAGIC.as_slice()).ok_or_else(|| {
            bad(
                "is not sinmdm's AdamW state (a checkpoint of an older sinmdm, whose optimizer \
                 state was Burn's record: start the run again without --resume)",
            )
        })?;
        let mut r = Reader(rest);
        let count = r.u64().ok_or_else(|| bad("is truncated"))? as usize;
        let mut states = Vec::with_capacity(count.min(1 << 16));
        for _ in 0..count {
            let time = r.u32().ok_or_else(|| bad("is truncated"))?;
            let n = r.u64().ok_or_else(|| bad("is truncated"))? as usize;
            let m = r.floats(n).ok_or_else(|| bad("is truncated"))?;
            let v = r.floats(n).ok_or_else(|| bad("is truncated"))?;
            states.push(State { time, m, v });
        }
        if !r.0.is_empty() {
            return Err(bad("has trailing bytes"));
        }
        self.states = states;
        Ok(self)
    }
}

/// The update of one parameter tensor, in place. `lr` in f64 as Burn takes it (its decay factor
/// is formed in f64, the rest in f32).
fn update(p: &mut [f32], g: &[f32], s: &mut State, lr: f64, hyper: (f32, f32, f32, f32)) {
    let (b1, b2, eps, wd) = hyper;
    if s.m.len() != p.len() {
        // First gradient: zero moments, so the first update gives (1 − β)·g and (1 − β)·g², the
        // initialisation of torch and Burn (0·β adds exactly nothing).
        s.m = vec![0.0; p.len()];
        s.v = vec![0.0; p.len()];
        s.time = 0;
    }
    s.time += 1;
    let t = s.time as i32;
    let (f1, f2) = (1.0 - b1, 1.0 - b2);
    let (c1, c2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
    let decay = (1.0 - lr * f64::from(wd)) as f32;
    let lr = lr as f32;
    let coefs = Coefs {
        b1,
        b2,
        f1,
        f2,
        c1,
        c2,
        eps,
        decay: (wd != 0.0).then_some(decay),
        lr,
    };
    apply_update(p, g, &mut s.m, &mut s.v, coefs);
}

/// The constants of one tensor's update.
#[derive(Clone, Copy)]
struct Coefs {
    b1: f32,
    b2: f32,
    f1: f32,
    f2: f32,
    c1: f32,
    c2: f32,
    eps: f32,
    /// The weight-decay factor, if any.
    decay: Option<f32>,
    lr: f32,
}

/// The element-wise update (vectorised for the CPU it runs on: the same IEEE operations on
/// any of them, so the same result).
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn apply_update(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: Coefs) {
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m).zip(v) {
        *m = *m * k.b1 + g * k.f1;
        *v = *v * k.b2 + (g * g) * k.f2;
        let delta = (*m / k.c1) / ((*v / k.c2).sqrt() + k.eps);
        let decayed = match k.decay {
            None => *p,
            Some(decay) => *p * decay,
        };
        *p = decayed - delta * k.lr;
    }
}

/// A cursor over little-endian bytes.
struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let (head, rest) = self.0.split_first_chunk::<N>()?;
        self.0 = rest;
        Some(*head)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take::<4>().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Option<u64> {
        self.take::<8>().map(u64::from_le_bytes)
    }
    fn floats(&mut self, n: usize) -> Option<Vec<f32>> {
        let bytes = self.0.get(..n.checked_mul(4)?)?;
        self.0 = &self.0[bytes.len()..];
        Some(
            bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::UNetConfig;
    use crate::ema::Ema;
    use burn::optim::AdamWConfig;

    /// A fixed input (no RNG: the backend's is process-global and other tests draw from it).
    fn loss(model: &UNet, dev: &Device) -> Tensor<1> {
        let data: Vec<f32> = (0..2 * 6 * 16).map(|i| (i as f32 * 0.37).sin()).collect();
        let x = Tensor::<3>::from_data(TensorData::new(data, [2, 6, 16]), dev);
        let t = Tensor::<1, Int>::from_data(TensorData::new(vec![3i64, 700], [2]), dev);
        (model.forward(x.clone(), t) - x).square().mean()
    }

    fn params(model: &UNet) -> Vec<f32> {
        struct All(Vec<f32>);
        impl ModuleVisitor for All {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                self.0
                    .extend(p.val().into_data().try_into_vec_as::<f32>().unwrap());
            }
        }
        let mut a = All(Vec::new());
        model.visit(&mut a);
        a.0
    }

    /// A width-32 network without dropout (so that two runs see the same losses).
    fn small_net(dev: &Device) -> UNet {
        let mut cfg = UNetConfig::paper(6).with_width(32);
        cfg.dropout = 0.0;
        cfg.init(dev).unwrap()
    }

    #[test]
    fn matches_burns_adamw_and_round_trips() {
        let dev = Device::flex().autodiff();
        let start = small_net(&dev);
        let before = params(&start);
        let (mut ours, mut theirs) = (start.clone(), start);
        let mut ours_opt = AdamW::new(0.9, 0.999, 1e-8, 0.01);
        let mut burn_opt = AdamWConfig::new()
            .with_beta_1(0.9)
            .with_beta_2(0.999)
            .with_epsilon(1e-8)
            .with_weight_decay(0.01)
            .init();
        for _ in 0..3 {
            let g = GradientsParams::from_grads(loss(&ours, &dev).backward(), &ours);
            ours = ours_opt.step(1e-3, ours, g).0;
            let g = GradientsParams::from_grads(loss(&theirs, &dev).backward(), &theirs);
            theirs = burn_opt.step(1e-3, theirs, g);
        }
        let (a, b) = (params(&ours), params(&theirs));
        let moved = a.iter().zip(&before).filter(|(x, y)| x != y).count();
        assert!(
            moved > 10_000,
            "only {moved} of {} parameters moved",
            a.len()
        );
        let err = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        // Three steps of 1e-3 move a weight by up to 3e-3; the two agree to rounding.
        assert!(err < 2e-6, "max parameter difference {err:e}");

        // Training goes on from the state read back exactly as from the original.
        let back = AdamW::new(0.9, 0.999, 1e-8, 0.01)
            .with_state(&ours_opt.to_bytes())
            .unwrap();
        assert_eq!(back, ours_opt);
        let bytes = ours_opt.to_bytes();
        let e = AdamW::reference()
            .with_state(&bytes[..bytes.len() - 1])
            .unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
        let e = AdamW::reference().with_state(b"burn record").unwrap_err();
        assert!(e.to_string().contains("older sinmdm"), "{e}");
    }

    /// The average blended inside the update is the one `Ema::update_with` makes from the
    /// values `step` returns, bit for bit, and so are the network and the optimizer state.
    #[test]
    fn the_average_blended_in_the_update_is_the_separate_passes() {
        let dev = Device::flex().autodiff();
        let start = small_net(&dev);
        let (mut a, mut b) = (start.clone(), start.clone());
        let (mut opt_a, mut opt_b) = (AdamW::reference(), AdamW::reference());
        let (mut ema_a, mut ema_b) = (Ema::new(0.999, &start), Ema::new(0.999, &start));
        for step in 1..=3 {
            let g = GradientsParams::from_grads(loss(&a, &dev).backward(), &a);
            let (model, values) = opt_a.step(1e-3, a, g);
            ema_a.update_with(&values, step);
            a = model;
            let g = GradientsParams::from_grads(loss(&b, &dev).backward(), &b);
            b = opt_b.step_averaged(1e-3, b, g, Some(ema_b.blend_targets(step)));
        }
        assert_eq!(params(&a), params(&b));
        assert_eq!(opt_a, opt_b);
        let dev_plain = Device::flex();
        let (avg_a, avg_b) = (
            params(&ema_a.apply(a.valid().to_device(&dev_plain))),
            params(&ema_b.apply(b.valid().to_device(&dev_plain))),
        );
        assert_eq!(avg_a, avg_b);
        assert_ne!(
            avg_a,
            params(&a.valid()),
            "the average moved with the weights"
        );
    }
}
