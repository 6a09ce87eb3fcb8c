//! Sampling (MODEL.md §3, §5): the reverse-diffusion loop over a [`Schedule`], from N(0, I) to a
//! batch of motions `[N, C, F]`, with the application hooks (A) keep-mask x̂0 blend and (B) ILVR.
//!
//! Conventions:
//! * The loop state lives on the host in f32; only the network forward runs on the device (in
//!   chunks of at most `max_batch` items). All noise comes from a seeded ChaCha8 stream drawn in a
//!   fixed order (initial x, then per step z, then ILVR's ε′), so a seed reproduces a result bit
//!   for bit across runs, chunk sizes and — up to the network's own arithmetic — devices.
//! * Step indices `i` count down `len−1 … 0` in the (possibly respaced) schedule; the network and
//!   ILVR's `i > 20` rule see the original timestep `schedule.timestep(i)`.
//! * The model runs in inference mode (`model.valid()`: no autodiff, dropout off).

pub mod ddpm;
pub mod dpm_solver;
pub mod hooks;
pub mod respaced;

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};

use crate::error::{Error, Result};
use crate::features::FeatureBatch;
use crate::schedule::Schedule;
use crate::unet::{Conditioning, UNet};
pub use hooks::{ChannelBounds, Ilvr, KeepMask, Rot6Projection};

/// Default number of items per network forward.
pub const DEFAULT_MAX_BATCH: usize = 16;

/// Which reverse process to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SamplerKind {
    /// Ancestral DDPM over every step of the schedule (1000 for the paper; the default).
    Ddpm,
    /// DDIM with η = 0 over `steps` evenly spaced timesteps (deterministic after the initial noise).
    Ddim {
        /// Number of steps K (1..=1000).
        steps: usize,
    },
    /// Ancestral DDPM over a schedule respaced to `steps` evenly spaced timesteps.
    RespacedDdpm {
        /// Number of steps K (1..=1000).
        steps: usize,
    },
    /// SDE-DPM-Solver++(2M) over a schedule respaced to `steps` timesteps packed toward t = 0
    /// (quadratic spacing): the ancestral step plus a second-order correction from the previous
    /// x̂0 (see [`dpm_solver`]).
    Dpm2mSde {
        /// Number of steps K (1..=1000).
        steps: usize,
    },
}

impl SamplerKind {
    /// The fast default of the CLI and the library's generators: SDE-DPM-Solver++(2M) on 50
    /// quadratically spaced steps — one network call per step like the others, and on the bench's
    /// models closer to the full 1000-step chain than respaced DDPM on twice the steps (walk
    /// nearest-frame distance +5 % against +17 %; `bench/results/sampling_curve.md`).
    pub const FAST: SamplerKind = SamplerKind::Dpm2mSde { steps: 50 };
}

/// The optional per-step hooks of the applications.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SampleHooks {
    /// (A) keep-mask inpainting: its `[C, F]` must equal the sampled shape.
    pub keep: Option<KeepMask>,
    /// (B) ILVR: its reference `[C, F]` must equal the sampled shape.
    pub ilvr: Option<Ilvr>,
    /// (C) per-channel bounds on x̂0 (applied before the keep-mask): C must match.
    pub bounds: Option<ChannelBounds>,
    /// (D) row-6D groups of x̂0 replaced by the rotations they decode to (before the bounds).
    pub rot6: Option<Rot6Projection>,
}

/// What to sample.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleOptions {
    /// Number of motions N.
    pub n: usize,
    /// Frames per motion F (any F ≥ 1; ILVR needs F even).
    pub frames: usize,
    /// The reverse process.
    pub sampler: SamplerKind,
    /// Seed of the noise stream.
    pub seed: u64,
    /// Application hooks.
    pub hooks: SampleHooks,
    /// Most items per network forward (memory bound); results do not depend on it.
    pub max_batch: usize,
}

impl SampleOptions {
    /// `n` motions of `frames` frames with the default 1000-step DDPM, no hooks.
    pub fn new(n: usize, frames: usize, seed: u64) -> Self {
        Self {
            n,
            frames,
            sampler: SamplerKind::Ddpm,
            seed,
            hooks: SampleHooks::default(),
            max_batch: DEFAULT_MAX_BATCH,
        }
    }

    /// The same options with another sampler.
    pub fn with_sampler(mut self, sampler: SamplerKind) -> Self {
        self.sampler = sampler;
        self
    }

    /// The same options with hooks.
    pub fn with_hooks(mut self, hooks: SampleHooks) -> Self {
        self.hooks = hooks;
        self
    }
}

/// Anything that predicts x0 from a noisy batch: the network, or a stand-in in tests.
pub trait Denoiser {
    /// Number of channels C of the motions it denoises.
    fn channels(&self) -> usize;
    /// The predicted x̂0 `[N, C, F]` for `x` `[N, C, F]` at original timestep `timestep`.
    fn predict_x0(&self, x: &FeatureBatch, timestep: usize) -> Result<FeatureBatch>;
    /// Told once, before the loop, every original timestep a run will ask for, so that work
    /// that depends on the timestep alone can be done for all of them at once. Optional.
    fn prepare(&self, _timesteps: &[usize]) -> Result<()> {
        Ok(())
    }
}

/// The network as a [`Denoiser`]: inference mode, on its (non-autodiff) device, in chunks.
/// [`Denoiser::prepare`] computes the timesteps' [`Conditioning`] in one batch: at batch 1 the
/// timestep MLP and the scale-shift projections are matrix-vector products that read 11.5 MB
/// of weights per step at the paper's width, about a tenth of a sampling step's time.
pub struct NetworkDenoiser {
    model: UNet,
    device: Device,
    max_batch: usize,
    /// Prepared timesteps: the row of each in its batch's conditioning.
    prepared: Mutex<HashMap<usize, (Arc<Conditioning>, usize)>>,
}

impl NetworkDenoiser {
    /// Wraps `model` (any device; it is switched to inference mode) running on `device`.
    pub fn new(model: &UNet, device: &Device, max_batch: usize) -> Self {
        let device = device.clone().without_autodiff();
        Self {
            model: model.valid().to_device(&device).prepared_for_inference(),
            device,
            max_batch: max_batch.max(1),
            prepared: Mutex::new(HashMap::new()),
        }
    }

    fn prepared(&self) -> MutexGuard<'_, HashMap<usize, (Arc<Conditioning>, usize)>> {
        // The map is only ever extended whole, so a panic elsewhere cannot leave it torn.
        self.prepared.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Denoiser for NetworkDenoiser {
    fn channels(&self) -> usize {
        self.model.config().in_channels
    }

    fn prepare(&self, timesteps: &[usize]) -> Result<()> {
        let mut todo: Vec<usize> = {
            let known = self.prepared();
            timesteps
                .iter()
                .copied()
                .filter(|t| !known.contains_key(t))
                .collect()
        };
        todo.sort_unstable();
        todo.dedup();
        if todo.is_empty() {
            return Ok(());
        }
        let steps = todo.iter().map(|&t| t as i64).collect::<Vec<_>>();
        let t = Tensor::<1, Int>::from_data(TensorData::new(steps, [todo.len()]), &self.device);
        let cond = Arc::new(rayon::scope(|_| self.model.conditioning(t)));
        let mut known = self.prepared();
        for (row, t) in todo.into_iter().enumerate() {
            known.insert(t, (Arc::clone(&cond), row));
        }
        Ok(())
    }

    fn predict_x0(&self, x: &FeatureBatch, timestep: usize) -> Result<FeatureBatch> {
        let prepared = self.prepared().get(&timestep).cloned();
        let (c, f) = (x.channels(), x.frames());
        let mut out = Vec::with_capacity(x.data().len());
        let mut start = 0;
        while start < x.len() {
            let m = self.max_batch.min(x.len() - start);
            let chunk = x.data()[start * c * f..(start + m) * c * f].to_vec();
            let xt = Tensor::<3>::from_data(TensorData::new(chunk, [m, c, f]), &self.device);
            // Inside the pool, the network's many small parallel ops are run by a worker
            // without a cross-thread hand-off each (as `Trainer::step`).
            let y = rayon::scope(|_| {
                let y = match &prepared {
                    Some((cond, row)) => self.model.forward_conditioned(xt, &cond.row(*row, m)),
                    None => {
                        let t = Tensor::<1, Int>::from_data(
                            TensorData::new(vec![timestep as i64; m], [m]),
                            &self.device,
                        );
                        self.model.forward(xt, t)
                    }
                };
                FeatureBatch::from_tensor(y)
            })?;
            out.extend_from_slice(y.data());
            start += m;
        }
        FeatureBatch::new(x.len(), c, f, out)
    }
}

/// Samples with the network `model` (see [`sample_with`]). `device` is where the network runs.
pub fn sample(
    model: &UNet,
    schedule: &Schedule,
    opts: &SampleOptions,
    device: &Device,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<FeatureBatch> {
    let denoiser = NetworkDenoiser::new(model, device, opts.max_batch);
    sample_with(&denoiser, schedule, opts, progress)
}

/// Which step rule the loop applies.
#[derive(Clone, Copy)]
enum Rule {
    Ancestral,
    Ddim,
    Dpm2mSde,
}

fn normals(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| StandardNormal.sample(rng)).collect()
}

fn check_shape(what: &str, c: usize, f: usize, channels: usize, frames: usize) -> Result<()> {
    if c != channels || f != frames {
        return Err(Error::Invalid(format!(
            "{what} is {c}×{f}, but {channels}×{frames} motions are being sampled"
        )));
    }
    Ok(())
}

/// The reverse-diffusion loop with any [`Denoiser`]. `progress(done, total)` is called after each
/// step. Returns the N sampled motions `[N, C, F]`.
pub fn sample_with(
    denoiser: &dyn Denoiser,
    schedule: &Schedule,
    opts: &SampleOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<FeatureBatch> {
    let channels = denoiser.channels();
    if opts.n == 0 || opts.frames == 0 {
        return Err(Error::Invalid(format!(
            "cannot sample {} motions of {} frames",
            opts.n, opts.frames
        )));
    }
    if let Some(k) = &opts.hooks.keep {
        let m = k.mask();
        check_shape(
            "the keep-mask",
            m.channels(),
            m.frames(),
            channels,
            opts.frames,
        )?;
    }
    if let Some(il) = &opts.hooks.ilvr {
        let r = il.reference();
        check_shape(
            "the ILVR reference",
            r.channels(),
            r.frames(),
            channels,
            opts.frames,
        )?;
    }
    if let Some(b) = &opts.hooks.bounds
        && b.channels() != channels
    {
        return Err(Error::Invalid(format!(
            "the channel bounds cover {} channels, the model has {channels}",
            b.channels()
        )));
    }
    if let Some(r) = &opts.hooks.rot6
        && r.channels_needed() > channels
    {
        return Err(Error::Invalid(format!(
            "the 6D projection needs {} channels, the model has {channels}",
            r.channels_needed()
        )));
    }
    let (sched, rule) = match opts.sampler {
        SamplerKind::Ddpm => (schedule.clone(), Rule::Ancestral),
        SamplerKind::Ddim { steps } => (respaced::respaced_schedule(schedule, steps)?, Rule::Ddim),
        SamplerKind::RespacedDdpm { steps } => (
            respaced::respaced_schedule(schedule, steps)?,
            Rule::Ancestral,
        ),
        SamplerKind::Dpm2mSde { steps } => (
            schedule.respaced_power(steps, dpm_solver::SPACING_POWER)?,
            Rule::Dpm2mSde,
        ),
    };

    let len = opts.n * channels * opts.frames;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut x = normals(&mut rng, len);
    let total = sched.len();
    denoiser.prepare(sched.timesteps())?;
    let mut history = dpm_solver::History::default();
    for (done, i) in (0..total).rev().enumerate() {
        let coef = sched.coefficients(i);
        let batch = FeatureBatch::new(opts.n, channels, opts.frames, x)?;
        let x0_hat = denoiser.predict_x0(&batch, coef.timestep)?;
        x = batch.into_data();
        let mut x0_hat = x0_hat.into_data();
        if x0_hat.len() != len {
            return Err(Error::Invalid(format!(
                "the denoiser returned {} values for a batch of {len}",
                x0_hat.len()
            )));
        }
        if let Some(rot6) = &opts.hooks.rot6 {
            rot6.apply(&mut x0_hat, channels, opts.frames);
        }
        if let Some(bounds) = &opts.hooks.bounds {
            bounds.apply(&mut x0_hat, opts.frames);
        }
        if let Some(keep) = &opts.hooks.keep {
            keep.apply(&mut x0_hat);
        }
        match rule {
            Rule::Ddim => respaced::ddim_step(&coef, &x0_hat, &mut x),
            Rule::Ancestral | Rule::Dpm2mSde => {
                // Both stochastic rules draw their noise in the same place of the stream.
                let z = if i > 0 {
                    normals(&mut rng, len)
                } else {
                    Vec::new()
                };
                match rule {
                    Rule::Ancestral => ddpm::step(&coef, &x0_hat, &mut x, &z),
                    _ => dpm_solver::step(&sched, i, &x0_hat, &mut x, &z, &mut history),
                }
            }
        }
        if let Some(ilvr) = &opts.hooks.ilvr
            && ilvr.guides(coef.timestep)
        {
            let eps = normals(&mut rng, len);
            ilvr.apply(
                &mut x,
                coef.sqrt_alphas_cumprod,
                coef.sqrt_one_minus_alphas_cumprod,
                &eps,
            );
        }
        progress(done + 1, total);
    }
    FeatureBatch::new(opts.n, channels, opts.frames, x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::Features;
    use std::cell::RefCell;

    /// Returns a fixed x̂0 whatever the input, and records the timesteps it was called with.
    struct Fixed {
        x0: Features,
        calls: RefCell<Vec<usize>>,
    }

    impl Denoiser for Fixed {
        fn channels(&self) -> usize {
            self.x0.channels()
        }
        fn predict_x0(&self, x: &FeatureBatch, timestep: usize) -> Result<FeatureBatch> {
            self.calls.borrow_mut().push(timestep);
            let data = self.x0.data().repeat(x.len());
            FeatureBatch::new(x.len(), x.channels(), x.frames(), data)
        }
    }

    fn fixed(c: usize, f: usize) -> Fixed {
        let data = (0..c * f).map(|k| (k as f32 * 0.13).sin()).collect();
        Fixed {
            x0: Features::new(c, f, data).unwrap(),
            calls: RefCell::new(Vec::new()),
        }
    }

    #[test]
    fn every_sampler_ends_on_the_predicted_x0() {
        // Whatever the noise, the final step (i = 0) returns x̂0 itself (§7 item 6).
        let d = fixed(3, 8);
        let s = Schedule::paper();
        for kind in [
            SamplerKind::Ddim { steps: 10 },
            SamplerKind::RespacedDdpm { steps: 10 },
            SamplerKind::Dpm2mSde { steps: 10 },
            SamplerKind::Ddpm,
        ] {
            d.calls.borrow_mut().clear();
            let opts = SampleOptions::new(2, 8, 7).with_sampler(kind);
            let mut seen = 0;
            let out = sample_with(&d, &s, &opts, &mut |done, total| {
                seen = done;
                assert!(done <= total);
            })
            .unwrap();
            assert_eq!(out.item_data(0), d.x0.data(), "{kind:?}");
            assert_eq!(out.item_data(1), d.x0.data(), "{kind:?}");
            let calls = d.calls.borrow();
            assert_eq!(calls.len(), seen);
            assert_eq!(*calls.last().unwrap(), 0);
            assert_eq!(calls[0], 999);
        }
    }

    /// Preparing timesteps moves where their conditioning is computed, not the prediction: a
    /// network with every weight perturbed (the zero-initialised convolutions would hide the
    /// timestep), three items in chunks of two, prepared against unprepared and a timestep
    /// left out of the preparation.
    #[test]
    fn prepared_timesteps_predict_the_same_x0() {
        use burn::module::{Module, ModuleMapper, Param};
        use burn::tensor::Distribution;
        struct Jitter;
        impl ModuleMapper for Jitter {
            fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
                p.map(|t| {
                    let noise =
                        Tensor::random(t.shape(), Distribution::Normal(0.0, 0.1), &t.device());
                    t + noise
                })
            }
        }
        let dev = Device::flex();
        let model = crate::config::UNetConfig::paper(5)
            .with_width(32)
            .init(&dev)
            .unwrap()
            .map(&mut Jitter);
        let (n, c, f) = (3, 5, 24);
        let data: Vec<f32> = (0..n * c * f).map(|k| (k as f32 * 0.37).sin()).collect();
        let x = FeatureBatch::new(n, c, f, data).unwrap();
        let cold = NetworkDenoiser::new(&model, &dev, 2);
        let warm = NetworkDenoiser::new(&model, &dev, 2);
        warm.prepare(&[999, 640, 3, 640]).unwrap();
        let mut spread = 0f32;
        for t in [999, 640, 3, 17] {
            let want = cold.predict_x0(&x, t).unwrap();
            let got = warm.predict_x0(&x, t).unwrap();
            let worst = want
                .data()
                .iter()
                .zip(got.data())
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(
                worst < 1e-5,
                "t = {t}: prepared and unprepared differ by {worst}"
            );
            spread = spread.max(want.data().iter().map(|v| v.abs()).fold(0f32, f32::max));
        }
        // The outputs are not trivially zero, and they depend on the timestep.
        assert!(spread > 1e-2, "largest output {spread}");
        let (a, b) = (
            cold.predict_x0(&x, 999).unwrap(),
            cold.predict_x0(&x, 3).unwrap(),
        );
        assert!(
            a.data()
                .iter()
                .zip(b.data())
                .any(|(p, q)| (p - q).abs() > 1e-4)
        );
    }

    #[test]
    fn full_keep_mask_returns_the_reference_exactly() {
        let d = fixed(2, 6);
        let y = Features::new(2, 6, (0..12).map(|k| k as f32 - 4.5).collect()).unwrap();
        let k = Features::new(2, 6, vec![1.0; 12]).unwrap();
        let hooks = SampleHooks {
            keep: Some(KeepMask::new(k, y.clone()).unwrap()),
            ilvr: None,
            ..SampleHooks::default()
        };
        for kind in [SamplerKind::Ddpm, SamplerKind::Ddim { steps: 20 }] {
            let opts = SampleOptions::new(3, 6, 1)
                .with_sampler(kind)
                .with_hooks(hooks.clone());
            let out = sample_with(&d, &Schedule::paper(), &opts, &mut |_, _| {}).unwrap();
            for i in 0..3 {
                assert_eq!(out.item_data(i), y.data(), "{kind:?}");
            }
        }
    }

    /// Echoes its input as x̂0, so the noise stays visible in the result.
    struct Echo;

    impl Denoiser for Echo {
        fn channels(&self) -> usize {
            2
        }
        fn predict_x0(&self, x: &FeatureBatch, _t: usize) -> Result<FeatureBatch> {
            Ok(x.clone())
        }
    }

    #[test]
    fn seeds_reproduce_and_differ() {
        let s = Schedule::paper();
        let opts = SampleOptions::new(2, 4, 3).with_sampler(SamplerKind::RespacedDdpm { steps: 5 });
        let a = sample_with(&Echo, &s, &opts, &mut |_, _| {}).unwrap();
        let b = sample_with(&Echo, &s, &opts, &mut |_, _| {}).unwrap();
        assert_eq!(a, b);
        let other = SampleOptions { seed: 4, ..opts };
        let c = sample_with(&Echo, &s, &other, &mut |_, _| {}).unwrap();
        assert_ne!(a, c);
    }

    #[test]
    fn channel_bounds_hold_the_sample_and_leave_other_channels_alone() {
        let s = Schedule::paper();
        let plain =
            SampleOptions::new(3, 16, 2).with_sampler(SamplerKind::RespacedDdpm { steps: 10 });
        let free = sample_with(&Echo, &s, &plain, &mut |_, _| {}).unwrap();
        // The echoed noise leaves [0, 1] on channel 0 without the bounds.
        assert!(
            free.item_data(0)[..16]
                .iter()
                .any(|v| !(0.0..=1.0).contains(v))
        );
        let bounds =
            ChannelBounds::new(vec![0.0, f32::NEG_INFINITY], vec![1.0, f32::INFINITY]).unwrap();
        let hooks = SampleHooks {
            bounds: Some(bounds),
            ..SampleHooks::default()
        };
        let out = sample_with(&Echo, &s, &plain.clone().with_hooks(hooks), &mut |_, _| {}).unwrap();
        for i in 0..3 {
            let (item, free) = (out.item_data(i), free.item_data(i));
            assert!(
                item[..16].iter().all(|v| (0.0..=1.0).contains(v)),
                "{:?}",
                &item[..16]
            );
            // Echo is elementwise, so the unbounded channel sees exactly the free run.
            assert_eq!(&item[16..], &free[16..]);
        }
        let wrong = SampleHooks {
            bounds: Some(ChannelBounds::new(vec![0.0], vec![1.0]).unwrap()),
            ..SampleHooks::default()
        };
        let e = sample_with(&Echo, &s, &plain.with_hooks(wrong), &mut |_, _| {}).unwrap_err();
        assert!(e.to_string().contains("cover 1 channels"), "{e}");
        assert!(ChannelBounds::new(vec![1.0], vec![0.0]).is_err());
        assert!(ChannelBounds::new(vec![f32::NAN], vec![0.0]).is_err());
        assert!(ChannelBounds::new(vec![0.0], vec![]).is_err());
    }

    #[test]
    fn ilvr_guides_only_above_step_20_and_checks_shapes() {
        let d = fixed(2, 8);
        let y = Features::new(2, 8, vec![0.5; 16]).unwrap();
        let hooks = SampleHooks {
            keep: None,
            ilvr: Some(Ilvr::new(y).unwrap()),
            ..SampleHooks::default()
        };
        let opts = SampleOptions::new(1, 8, 5)
            .with_sampler(SamplerKind::RespacedDdpm { steps: 50 })
            .with_hooks(hooks.clone());
        // The last step returns x̂0 (ILVR is off there), whatever happened before.
        let out = sample_with(&d, &Schedule::paper(), &opts, &mut |_, _| {}).unwrap();
        assert_eq!(out.item_data(0), d.x0.data());
        let bad = SampleOptions::new(1, 6, 5).with_hooks(hooks);
        assert!(sample_with(&d, &Schedule::paper(), &bad, &mut |_, _| {}).is_err());
    }
}
