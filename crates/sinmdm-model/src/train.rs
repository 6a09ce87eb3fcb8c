//! Training (MODEL.md §4): the whole clip repeated to a batch of B copies, one augmentation
//! factor r ~ U(0.75, 1.25) per step (bicubic temporal resize to `w = 4·⌊round(F·r)/4⌋`),
//! independent t_b ~ U{0…999} and ε_b per item, loss `mean((x0 − f_θ(x_t, t))²)`, AdamW
//! (β = (0.9, 0.999), eps 1e-8, weight decay 0), learning rate `lr·γ^s` at step s (ExponentialLR
//! stepped after every optimizer step).
//!
//! Reproducibility: every random draw of a step comes from one ChaCha8 stream, in this order: r
//! (if augmenting), the crops' starts (if cropping), the B timesteps, a 64-bit seed for the
//! B·C·w noise values (drawn in parallel chunks, each chunk its own ChaCha8 stream of that
//! seed), then a 64-bit seed for the backend RNG that drives dropout. A checkpoint stores
//! weights, optimizer moments, step and that stream's state, so a resumed run continues with the
//! same losses as an uninterrupted one. The backend
//! RNG is process-global on CPU: concurrent users of it in the same process break that guarantee.
//!
//! Checkpoints use the model-file format with kind `checkpoint` (see [`crate::model_file`]).

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::adamw::AdamW;
use crate::config::UNetConfig;
use crate::ema::Ema;
use crate::error::{Error, Result};
use crate::features::Features;
use crate::model_file::{
    EMA_TENSOR, FileKind, Header, ModelFile, ModelSource, OPTIMIZER_TENSOR, RawFile, write_file,
};
use crate::resize::{augment_width, resize_bicubic};
use crate::schedule::{DIFFUSION_STEPS, Schedule};
use crate::unet::UNet;

/// One row of the `fast` preset's field table ([`TrainConfig::fast_for_clip`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FastField {
    /// The shortest clip (frames at the training rate) the row is for: the field is at most
    /// 45 % of it (the first row, 0, takes every shorter clip whatever its length).
    pub min_frames: usize,
    /// ResBlock dilations (see [`UNetConfig::dilations`]).
    pub dilations: [usize; 3],
    /// Crop length in frames, about 1.5× the field (and at least 96).
    pub crop: usize,
    /// Crops per batch: about the same frames a step in every row (1,024–1,056), so about the
    /// same cost (the dance's 7,000 steps took 462 s at field 85, 408 s at field 51).
    pub batch: usize,
    /// Dropout: a wider field composes the clip's own frames more readily, so it needs more
    /// (on the dance at field 85: nearest-frame distance 0.476 at 0.3, 0.447 at 0.4, 0.423 at
    /// 0.5, two training seeds each).
    pub dropout: f64,
}

/// The `fast` preset's fields, narrowest first. Both rows were measured on the bench clips
/// (walk, horse: the first; the dance: the second); clips between them in length get the
/// first, since no middle row was measured.
pub const FAST_FIELDS: [FastField; 2] = [
    FastField {
        min_frames: 0,
        dilations: [2, 5, 10],
        crop: 96,
        batch: 11,
        dropout: 0.3,
    },
    FastField {
        min_frames: 189,
        dilations: [4, 10, 20],
        crop: 128,
        batch: 8,
        dropout: 0.5,
    },
];

/// Range of the per-step augmentation factor r.
pub const AUGMENT_RANGE: std::ops::Range<f64> = 0.75..1.25;

/// A training recipe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The network to train.
    pub unet: UNetConfig,
    /// Optimizer steps.
    pub steps: usize,
    /// Copies of the clip per batch.
    pub batch: usize,
    /// Initial learning rate.
    pub lr: f64,
    /// ExponentialLR factor per step (`None` = constant lr).
    pub lr_gamma: Option<f64>,
    /// Random temporal resize per step.
    pub augment: bool,
    /// Seed of the training RNG (and of the network initialisation).
    pub seed: u64,
    /// Write a checkpoint every this many steps (0 = only at the end or when stopped).
    pub checkpoint_every: usize,
    /// Weight of the smoothness loss (MODEL.md §4.3); only 0 is supported so far.
    pub smooth_weight: f64,
    /// Train on random crops of this many frames (each batch item its own crop) instead of the
    /// whole clip; `None` is the reference (whole clip). The receptive field is 23 frames, so
    /// crops of a few times that see every motif while costing a fraction of the clip.
    #[serde(default)]
    pub crop: Option<usize>,
    /// Decay of an exponential moving average of the weights, used for sampling and the saved
    /// model (see [`crate::ema`]); `None` (the reference) samples the raw weights.
    #[serde(default)]
    pub ema: Option<f64>,
    /// Loss weighting over t: `Some(γ)` weights each item's x0 loss by `min(SNR(t), γ)` (the
    /// Min-SNR-γ strategy of Hang et al. 2023, written for x0 prediction), normalised so that
    /// the weights average 1 over t; `None` (the reference) weights every t alike.
    #[serde(default)]
    pub min_snr: Option<f64>,
}

impl TrainConfig {
    /// The paper's recipe (MODEL.md §4.1): width 256, batch 64, 60,000 steps, lr 1e-4 with
    /// γ = 0.99998, dropout 0.5, augmentation on, seed 10.
    pub fn paper(channels: usize) -> Self {
        Self {
            unet: UNetConfig::paper(channels),
            steps: 60_000,
            batch: 64,
            lr: 1e-4,
            lr_gamma: Some(0.99998),
            augment: true,
            seed: 10,
            checkpoint_every: 5_000,
            smooth_weight: 0.0,
            crop: None,
            ema: None,
            min_snr: None,
        }
    }

    /// A tiny recipe that learns a short clip in seconds (tests, smoke runs): width 64 (one
    /// 64-wide head), no dropout, batch 4, 500 steps, lr 2e-3 constant.
    pub fn tiny(channels: usize) -> Self {
        let mut unet = UNetConfig::paper(channels).with_width(64);
        unet.dropout = 0.0;
        Self {
            unet,
            steps: 500,
            batch: 4,
            lr: 2e-3,
            lr_gamma: None,
            augment: true,
            seed: 10,
            checkpoint_every: 0,
            smooth_weight: 0.0,
            crop: None,
            ema: None,
            min_snr: None,
        }
    }

    /// The CPU recipe, the CLI default: width 128, batch 11 random 96-frame crops (a crop
    /// sees whole motifs at a fraction of the cost of the whole clip), 7,000 steps, lr 4e-4
    /// constant, sampling from an exponential average of the weights (decay 0.999), and four
    /// changes from the reference found by the ablation in `bench/results/fast_preset.md`:
    /// dropout 0.3 (0.5, the paper's, under-fitted an earlier CPU recipe; 0 and 0.1 compose the
    /// seen crops worse on large skeletons), no tempo augmentation, Min-SNR-5 loss weighting
    /// over t, and ResBlock dilations 2, 5, 10 (receptive field 51 frames instead of 23, same
    /// parameters: the paper's 23 frames are shorter than a gait cycle, and the rhythm was lost
    /// beyond the field; 59 frames kept the rhythm no better and the poses less close). On the
    /// CMU walk, sampled with the default sampler (three seeds): nearest-frame distance 0.143,
    /// periodicity 0.830, range ratio 1.002 (GenMM 0.191 / 0.733 / 0.980); 7,000 steps of 1,056
    /// frames fit 10 minutes on a 2-core CPU. This is the first row of [`FAST_FIELDS`], the
    /// recipe for clips shorter than 189 frames: the CLI and the bench use
    /// [`TrainConfig::fast_for_clip`], which widens the field for longer ones.
    pub fn fast(channels: usize) -> Self {
        let mut cfg = Self {
            unet: UNetConfig::paper(channels).with_width(128),
            steps: 7_000,
            batch: 1, // set by the field's row below, with the crop, dilations and dropout
            lr: 4e-4,
            lr_gamma: None,
            augment: false,
            seed: 10,
            checkpoint_every: 500,
            smooth_weight: 0.0,
            crop: None,
            ema: Some(0.999),
            min_snr: Some(5.0),
        };
        cfg.set_field(&FAST_FIELDS[0]);
        cfg
    }

    /// The `fast` recipe fitted to a clip of `frames` frames (at the training rate): the
    /// widest receptive field of [`FAST_FIELDS`] that spans at most 45 % of the clip, with
    /// that row's crop, batch and dropout. Clips shorter than 189 frames get
    /// [`TrainConfig::fast`] unchanged (field 51); longer ones field 85 on 128-frame crops,
    /// batch 8, dropout 0.5. Why: a field well short of the clip loses its long-range order —
    /// on the 194-frame dance, whose rhythm spans its whole length, field 51 gave periodicity
    /// 0.785 and range ratio 0.935 (two training seeds) where field 85 gives 0.862 and 1.001
    /// with a closer nearest-frame distance (0.420 against 0.437, three training seeds), and on
    /// the 266-frame AV walk periodicity 0.53 → 0.68 — while on the 131-frame walk field 59
    /// already composed poses less closely than 51 (`bench/results/fast_preset.md`, seventh
    /// session).
    ///
    /// ```
    /// use sinmdm_model::train::TrainConfig;
    /// assert_eq!(TrainConfig::fast_for_clip(12, 131), TrainConfig::fast(12));
    /// assert_eq!(TrainConfig::fast_for_clip(12, 194).unet.receptive_field(), 85);
    /// ```
    pub fn fast_for_clip(channels: usize, frames: usize) -> Self {
        let mut cfg = Self::fast(channels);
        // The first row starts at 0 frames, so some row always matches.
        let row = FAST_FIELDS.iter().rfind(|r| frames >= r.min_frames);
        cfg.set_field(row.unwrap_or(&FAST_FIELDS[0]));
        cfg
    }

    /// Takes the dilations, dropout, crop and batch of one row of the field table.
    fn set_field(&mut self, row: &FastField) {
        self.unet.dilations = row.dilations;
        self.unet.dropout = row.dropout;
        self.crop = Some(row.crop);
        self.batch = row.batch;
    }

    /// Checks the recipe.
    pub fn validate(&self) -> Result<()> {
        self.unet.validate()?;
        if self.batch == 0 {
            return Err(Error::Config("batch must be at least 1".into()));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(Error::Config(format!(
                "lr must be positive, got {}",
                self.lr
            )));
        }
        if let Some(g) = self.lr_gamma
            && !(g.is_finite() && g > 0.0 && g <= 1.0)
        {
            return Err(Error::Config(format!(
                "lr_gamma must lie in (0, 1], got {g}"
            )));
        }
        if !self.smooth_weight.is_finite() || self.smooth_weight < 0.0 {
            return Err(Error::Config(format!(
                "smooth_weight must be ≥ 0, got {}",
                self.smooth_weight
            )));
        }
        if let Some(d) = self.ema
            && !(d.is_finite() && d > 0.0 && d < 1.0)
        {
            return Err(Error::Config(format!(
                "ema (the weight-average decay) must lie in (0, 1), got {d}"
            )));
        }
        if let Some(g) = self.min_snr
            && !(g.is_finite() && g > 0.0)
        {
            return Err(Error::Config(format!(
                "min_snr (the loss weighting's γ) must be positive, got {g}"
            )));
        }
        if let Some(c) = self.crop
            && c < 8
        {
            return Err(Error::Config(format!(
                "crop must be at least 8 frames, got {c}"
            )));
        }
        if self.smooth_weight > 0.0 {
            return Err(Error::Unsupported(
                "the smoothness loss (smooth_weight > 0, MODEL.md §4.3) is not implemented; \
                 use smooth_weight = 0"
                    .into(),
            ));
        }
        Ok(())
    }

    /// The learning rate used by optimizer step `step` (0-based): `lr·γ^step`.
    pub fn lr_at(&self, step: usize) -> f64 {
        match self.lr_gamma {
            Some(g) => self.lr * g.powf(step as f64),
            None => self.lr,
        }
    }
}

/// Forces the lazy initialisation of every parameter (so the weights are drawn right after the
/// backend RNG was seeded, not at the first forward).
struct Materialize;

impl ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// Per-item loss `mean_{c,f} (x0 − pred)²`, `[B]` (the reference's `mean_flat`).
pub fn loss_per_item(x0: Tensor<3>, pred: Tensor<3>) -> Tensor<1> {
    crate::kernels::mse_per_item(x0, pred)
}

/// The Min-SNR-γ weight of each timestep for an x0 loss, `min(SNR(t), γ)` with
/// `SNR = ᾱ/(1 − ᾱ)`, scaled so that the weights average 1 over all timesteps (so the learning
/// rate keeps its meaning).
pub fn min_snr_weights(schedule: &Schedule, gamma: f64) -> Vec<f64> {
    let w: Vec<f64> = schedule
        .alphas_cumprod
        .iter()
        .map(|&a| (a / (1.0 - a)).min(gamma))
        .collect();
    let mean = w.iter().sum::<f64>() / w.len() as f64;
    w.into_iter().map(|v| v / mean).collect()
}

/// The recipe's per-timestep loss weights over the paper schedule (None: uniform).
fn loss_weights(config: &TrainConfig) -> Option<Vec<f64>> {
    config
        .min_snr
        .map(|gamma| min_snr_weights(&Schedule::paper(), gamma))
}

/// The trainer state of a checkpoint (besides weights and optimizer).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct CheckpointState {
    step: usize,
    rng: ChaCha8Rng,
}

/// Progress of a running [`Trainer::run`], reported after every step.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainProgress {
    /// Steps done so far (over the whole training, resumed runs included).
    pub step: usize,
    /// Total steps of the recipe.
    pub total: usize,
    /// This step's loss.
    pub loss: f32,
    /// The learning rate this step used.
    pub lr: f64,
    /// Steps per second since this `run` call started.
    pub steps_per_sec: f64,
    /// Estimated time to finish at that rate (or to the deadline, if that comes first).
    pub eta: Duration,
    /// Whether a checkpoint was written after this step.
    pub checkpointed: bool,
}

/// How [`Trainer::run`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunOutcome {
    /// All steps of the recipe are done.
    Finished,
    /// The stop flag was raised; the state was checkpointed if a path was given.
    Stopped,
    /// The deadline of [`Trainer::run_until`] left no time for another step; the state was
    /// checkpointed if a path was given, and the weights so far are a usable model.
    OutOfTime,
}

/// Owns the network on an autodiff device, the optimizer, the step counter and the RNG.
pub struct Trainer {
    config: TrainConfig,
    source: ModelSource,
    model: UNet,
    optim: AdamW,
    step: usize,
    rng: ChaCha8Rng,
    device: Device,
    schedule: Schedule,
    ema: Option<Ema>,
    /// The per-timestep loss weights of `config.min_snr`, computed once.
    loss_weights: Option<Vec<f64>>,
    /// Whether the device is the CPU backend (Flex): its steps keep the other workers hot.
    on_cpu: bool,
}

/// Whether `device` is the CPU backend, whose steps run with [`crate::hot_workers`].
fn on_cpu(device: &Device) -> bool {
    #[cfg(feature = "flex")]
    return crate::kernels::bridge::on_flex(device);
    #[cfg(not(feature = "flex"))]
    {
        let _ = device;
        false
    }
}

/// Values per chunk of a step's noise.
const NOISE_CHUNK: usize = 1 << 15;

/// `n` standard normals from `seed`, drawn in parallel: chunk i of [`NOISE_CHUNK`] values is
/// ChaCha8 stream i of that seed, so the values depend on neither the thread count nor the
/// order the chunks run in. (Drawn in one stream, the paper step's 1.4 M values took about
/// 7 ms on one thread while the other waited.)
fn normals(seed: u64, n: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; n];
    out.par_chunks_mut(NOISE_CHUNK)
        .enumerate()
        .for_each(|(i, chunk)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(i as u64);
            for v in chunk {
                *v = StandardNormal.sample(&mut rng);
            }
        });
    out
}

impl Trainer {
    /// A fresh trainer: the network is initialised on `device` (made autodiff) with the backend
    /// RNG seeded from `config.seed`. `source` describes the training data for the files written.
    pub fn new(config: TrainConfig, source: ModelSource, device: &Device) -> Result<Self> {
        config.validate()?;
        let device = if device.is_autodiff() {
            device.clone()
        } else {
            device.clone().autodiff()
        };
        device.seed(config.seed);
        let model = config.unet.init(&device)?;
        model.visit(&mut Materialize);
        let ema = config.ema.map(|d| Ema::new(d, &model));
        Ok(Self {
            ema,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            loss_weights: loss_weights(&config),
            on_cpu: on_cpu(&device),
            config,
            source,
            model,
            optim: AdamW::reference(),
            step: 0,
            device,
            schedule: Schedule::paper(),
        })
    }

    /// The recipe.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The training data's description.
    pub fn source(&self) -> &ModelSource {
        &self.source
    }

    /// Optimizer steps done.
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// The network being trained (autodiff device, training mode).
    pub fn model(&self) -> &UNet {
        &self.model
    }

    /// A copy of the network for inference (no autodiff, dropout off; the weight average when
    /// the recipe keeps one).
    pub fn inference_model(&self) -> UNet {
        let model = self.model.valid();
        match &self.ema {
            Some(ema) => ema.apply(model),
            None => model,
        }
    }

    /// The description of the current weights.
    pub fn model_file(&self) -> ModelFile {
        ModelFile {
            unet: self.config.unet.clone(),
            train: Some(self.config.clone()),
            steps_trained: self.step,
            source: self.source.clone(),
        }
    }

    /// One optimizer step on the clip `data` `[C, F]`. Returns the step's loss.
    pub fn step(&mut self, data: &Features) -> Result<f32> {
        // In the pool; on the CPU, with the other workers kept looking for the step's tasks.
        let hot = self.on_cpu;
        rayon::scope(|_| {
            if hot {
                crate::hot_workers::run(|| self.step_in_pool(data))
            } else {
                self.step_in_pool(data)
            }
        })
    }

    fn step_in_pool(&mut self, data: &Features) -> Result<f32> {
        let c = self.config.unet.in_channels;
        if data.channels() != c {
            return Err(Error::Invalid(format!(
                "the clip has {} channels, the network {c}",
                data.channels()
            )));
        }
        let x0 = if self.config.augment {
            let r = self.rng.random_range(AUGMENT_RANGE);
            let w = augment_width(data.frames(), r);
            resize_bicubic(data, w)?
        } else {
            data.clone()
        };
        let b = self.config.batch;
        // With a crop, every item gets its own window (an even length, so no pad frame).
        let crop = self
            .config
            .crop
            .map(|n| n.min(x0.frames()) & !1)
            .filter(|&n| n >= 2 && n < x0.frames());
        let w = crop.unwrap_or(x0.frames());
        let x0_host = match crop {
            None => x0.into_data(),
            Some(n) => {
                let (f, src) = (x0.frames(), x0.data());
                let mut out = Vec::with_capacity(b * c * n);
                for _ in 0..b {
                    let start = self.rng.random_range(0..=f - n);
                    for ch in 0..c {
                        out.extend_from_slice(&src[ch * f + start..ch * f + start + n]);
                    }
                }
                out
            }
        };
        let steps: Vec<usize> = (0..b)
            .map(|_| self.rng.random_range(0..DIFFUSION_STEPS))
            .collect();
        let noise = normals(self.rng.random(), b * c * w);
        let backend_seed: u64 = self.rng.random();
        self.device.seed(backend_seed);

        // The batch and its noised copy are made here, in parallel: Flex would repeat the clip
        // and run q_sample's three element-wise ops on one thread.
        let x0_host = if crop.is_some() {
            x0_host
        } else {
            let mut batch = vec![0.0f32; b * x0_host.len()];
            batch
                .par_chunks_mut(x0_host.len())
                .for_each(|item| item.copy_from_slice(&x0_host));
            batch
        };
        let x_t = self.schedule.q_sample_host(&x0_host, &steps, &noise)?;
        let x0 = Tensor::<3>::from_data(TensorData::new(x0_host, [b, c, w]), &self.device);
        let x_t = Tensor::<3>::from_data(TensorData::new(x_t, [b, c, w]), &self.device);
        let t = Tensor::<1, Int>::from_data(
            TensorData::new(steps.iter().map(|&s| s as i64).collect::<Vec<_>>(), [b]),
            &self.device,
        );
        let pred = self.model.forward(x_t, t);
        let per_item = loss_per_item(x0, pred);
        let loss = match &self.loss_weights {
            None => per_item.mean(),
            Some(table) => {
                let w: Vec<f32> = steps.iter().map(|&s| table[s] as f32).collect();
                (per_item * Tensor::<1>::from_data(TensorData::new(w, [b]), &self.device)).mean()
            }
        };
        let value = loss.clone().into_scalar::<f32>();
        if !value.is_finite() {
            return Err(Error::Invalid(format!(
                "the training loss diverged at step {} ({value})",
                self.step
            )));
        }
        let grads = GradientsParams::from_grads(loss.backward(), &self.model);
        let lr = self.config.lr_at(self.step);
        // The weight average blended tensor by tensor inside the optimizer's update (the
        // decay of the step this completes).
        let average = self
            .ema
            .as_mut()
            .map(|ema| ema.blend_targets(self.step + 1));
        self.model = self
            .optim
            .step_averaged(lr, self.model.clone(), grads, average);
        self.step += 1;
        Ok(value)
    }

    /// Trains until the recipe's step count or until `stop` is raised (checked before each step).
    /// With a `checkpoint` path, a checkpoint is written every `checkpoint_every` steps, at the
    /// end and when stopped.
    pub fn run(
        &mut self,
        data: &Features,
        checkpoint: Option<&Path>,
        stop: &AtomicBool,
        progress: &mut dyn FnMut(&TrainProgress),
    ) -> Result<RunOutcome> {
        self.run_until(data, checkpoint, stop, None, progress)
    }

    /// [`Trainer::run`] with a time budget: no step is started that would end past `deadline`
    /// at this run's mean step time (a time budget, not a step count, is what a laptop user
    /// has, and the same steps take up to 1.4× longer at a busy hour). The learning rate does
    /// not depend on the step count, so a run cut short is the same run stopped early, and
    /// [`Trainer::resume`] from its checkpoint continues it to the recipe's steps.
    pub fn run_until(
        &mut self,
        data: &Features,
        checkpoint: Option<&Path>,
        stop: &AtomicBool,
        deadline: Option<Instant>,
        progress: &mut dyn FnMut(&TrainProgress),
    ) -> Result<RunOutcome> {
        let start = Instant::now();
        let first = self.step;
        while self.step < self.config.steps {
            // A step is not started past the deadline at this run's mean step time.
            let out_of_time = deadline.is_some_and(|d| {
                let done = self.step - first;
                let per_step = if done > 0 {
                    start.elapsed().div_f64(done as f64)
                } else {
                    Duration::ZERO
                };
                Instant::now() + per_step > d
            });
            let ended = if stop.load(Ordering::Relaxed) {
                Some(RunOutcome::Stopped)
            } else {
                out_of_time.then_some(RunOutcome::OutOfTime)
            };
            if let Some(outcome) = ended {
                if let Some(p) = checkpoint {
                    self.save_checkpoint(p)?;
                }
                return Ok(outcome);
            }
            let lr = self.config.lr_at(self.step);
            let loss = self.step(data)?;
            let every = self.config.checkpoint_every;
            let due =
                self.step == self.config.steps || (every > 0 && self.step.is_multiple_of(every));
            let checkpointed = match checkpoint {
                Some(p) if due => {
                    self.save_checkpoint(p)?;
                    true
                }
                _ => false,
            };
            let elapsed = start.elapsed().as_secs_f64().max(1e-9);
            let rate = (self.step - first) as f64 / elapsed;
            let left = (self.config.steps - self.step) as f64;
            let mut eta = if rate > 0.0 { left / rate } else { 0.0 };
            if let Some(d) = deadline {
                eta = eta.min(d.saturating_duration_since(Instant::now()).as_secs_f64());
            }
            progress(&TrainProgress {
                step: self.step,
                total: self.config.steps,
                loss,
                lr,
                steps_per_sec: rate,
                eta: Duration::from_secs_f64(eta),
                checkpointed,
            });
        }
        Ok(RunOutcome::Finished)
    }

    /// Writes the current weights as a model file (atomically).
    pub fn save_model(&self, path: &Path) -> Result<()> {
        self.model_file().save(&self.inference_model(), path)
    }

    /// Writes a resumable checkpoint (weights, optimizer, step, RNG, recipe) atomically.
    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        let state = CheckpointState {
            step: self.step,
            rng: self.rng.clone(),
        };
        let mut header = Header::new(FileKind::Checkpoint, self.model_file());
        header.checkpoint = Some(
            serde_json::to_value(&state)
                .map_err(|e| Error::Invalid(format!("cannot serialize the trainer state: {e}")))?,
        );
        let mut blobs = vec![(OPTIMIZER_TENSOR.to_string(), self.optim.to_bytes())];
        if let Some(ema) = &self.ema {
            blobs.push((EMA_TENSOR.to_string(), ema.to_bytes()));
        }
        write_file(path, &header, &self.model, blobs)
    }

    /// Restores a trainer from a checkpoint written by [`Trainer::save_checkpoint`], on `device`.
    pub fn resume(path: &Path, device: &Device) -> Result<Self> {
        let raw = RawFile::read(path)?;
        let corrupt = |reason: &str| Error::Corrupt {
            path: path.to_path_buf(),
            reason: reason.into(),
        };
        if raw.header.kind != FileKind::Checkpoint {
            return Err(Error::Invalid(format!(
                "{} is a finished model file, not a training checkpoint",
                path.display()
            )));
        }
        let config = raw
            .header
            .model
            .train
            .clone()
            .ok_or_else(|| corrupt("the checkpoint has no training recipe"))?;
        config.validate()?;
        let state: CheckpointState = raw
            .header
            .checkpoint
            .clone()
            .ok_or_else(|| corrupt("the checkpoint has no trainer state"))
            .and_then(|v| {
                serde_json::from_value(v)
                    .map_err(|e| corrupt(&format!("malformed trainer state: {e}")))
            })?;
        let device = if device.is_autodiff() {
            device.clone()
        } else {
            device.clone().autodiff()
        };
        let model = raw.load_model(&device, true)?;
        let blob = raw
            .blob(OPTIMIZER_TENSOR)?
            .ok_or_else(|| corrupt("the optimizer state is missing"))?;
        let optim = AdamW::reference()
            .with_state(&blob)
            .map_err(|e| corrupt(&e.to_string()))?;
        let ema = raw.weight_average(&model)?;
        Ok(Self {
            ema,
            source: raw.header.model.source.clone(),
            loss_weights: loss_weights(&config),
            on_cpu: on_cpu(&device),
            config,
            model,
            optim,
            step: state.step,
            rng: state.rng,
            device,
            schedule: Schedule::paper(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The parallel noise draw gives the same values on one thread as on two, its chunks are
    /// different streams (not one stream repeated), and the values are standard normals.
    #[test]
    fn noise_is_the_same_on_any_thread_count() {
        let n = 3 * NOISE_CHUNK + 123;
        let draw = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| normals(42, n))
        };
        let one = draw(1);
        assert_eq!(one, draw(2));
        assert_eq!(one.len(), n);
        assert_ne!(one[..64], one[NOISE_CHUNK..NOISE_CHUNK + 64]);
        assert_ne!(one, normals(43, n));
        let mean = one.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64;
        let var = one
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / n as f64;
        // 98 427 values: the mean's standard error is 0.003, the variance's about 0.005.
        assert!(
            mean.abs() < 0.015 && (var - 1.0).abs() < 0.025,
            "{mean} {var}"
        );
    }

    #[test]
    fn presets_validate_and_lr_decays() {
        for cfg in [
            TrainConfig::paper(174),
            TrainConfig::tiny(12),
            TrainConfig::fast(12),
        ] {
            cfg.validate().unwrap();
        }
        let p = TrainConfig::paper(174);
        assert_eq!(p.unet.num_params(), 5_262_546);
        assert_eq!((p.batch, p.steps, p.unet.dropout), (64, 60_000, 0.5));
        assert!((p.lr_at(0) - 1e-4).abs() < 1e-18);
        // MODEL.md §4.1: lr(20k) = 6.70e-5, lr(60k) = 3.01e-5.
        assert!((p.lr_at(20_000) - 6.70e-5).abs() < 5e-8);
        assert!((p.lr_at(60_000) - 3.01e-5).abs() < 5e-8);
        assert_eq!(TrainConfig::tiny(3).lr_at(100), 2e-3);
        // The CPU preset of the ablation (bench/results/fast_preset.md, fifth session).
        let f = TrainConfig::fast(174);
        assert_eq!((f.unet.model_channels, f.batch, f.steps), (128, 11, 7_000));
        assert_eq!(
            (f.unet.dropout, f.augment, f.min_snr),
            (0.3, false, Some(5.0))
        );
        assert_eq!((f.crop, f.ema), (Some(96), Some(0.999)));
        assert_eq!(
            (f.unet.dilations, f.unet.receptive_field()),
            ([2, 5, 10], 51)
        );
    }

    #[test]
    fn the_fast_field_grows_with_the_clip() {
        for f in [8, 96, 131, 140, 188] {
            assert_eq!(
                TrainConfig::fast_for_clip(174, f),
                TrainConfig::fast(174),
                "{f}"
            );
        }
        for f in [189, 194, 455, 100_000] {
            let c = TrainConfig::fast_for_clip(174, f);
            c.validate().unwrap();
            assert_eq!(c.unet.receptive_field(), 85, "{f}");
            assert_eq!((c.crop, c.batch, c.unet.dropout), (Some(128), 8, 0.5));
            // Everything else is the preset's (width, heads, steps, lr, ...).
            let mut same = c;
            (same.unet.dilations, same.unet.dropout) = ([2, 5, 10], 0.3);
            (same.crop, same.batch) = (Some(96), 11);
            assert_eq!(same, TrainConfig::fast(174));
        }
        // `fast_for_clip` takes the last row a clip reaches: rows must rise in length and field.
        let widening = |w: &[FastField]| {
            let sum = |r: &FastField| r.dilations.iter().sum::<usize>();
            w[0].min_frames < w[1].min_frames && sum(&w[0]) < sum(&w[1])
        };
        assert!(FAST_FIELDS.windows(2).all(widening));
        for (i, row) in FAST_FIELDS.into_iter().enumerate() {
            let mut u = TrainConfig::fast(174).unet;
            u.dilations = row.dilations;
            // The rule the table states: the field is at most 45 % of the shortest clip of its
            // row (the first row is the floor), a crop 1.5× the field or 96, ~1,024 frames a step.
            let field = u.receptive_field();
            assert!(row.min_frames == 0 || field as f64 <= 0.45 * row.min_frames as f64);
            // ... and a row starts at the shortest clip that rule allows ("the widest field").
            if i > 0 {
                assert_eq!(
                    row.min_frames,
                    (field as f64 / 0.45).ceil() as usize,
                    "{row:?}"
                );
            }
            assert!(row.crop >= 96 && row.crop as f64 >= 1.45 * field as f64);
            assert!((1000..=1060).contains(&(row.crop * row.batch)), "{row:?}");
        }
    }

    #[test]
    fn smoothness_is_refused_clearly() {
        let mut cfg = TrainConfig::tiny(6);
        cfg.smooth_weight = 1.0;
        let e = cfg.validate().unwrap_err();
        assert!(matches!(e, Error::Unsupported(_)), "{e}");
        cfg.smooth_weight = -1.0;
        assert!(matches!(cfg.validate(), Err(Error::Config(_))));
    }

    #[test]
    fn min_snr_weights_cap_the_clean_end_and_average_one() {
        let schedule = Schedule::paper();
        let w = min_snr_weights(&schedule, 5.0);
        assert_eq!(w.len(), DIFFUSION_STEPS);
        let mean = w.iter().sum::<f64>() / w.len() as f64;
        assert!((mean - 1.0).abs() < 1e-12, "mean {mean}");
        // SNR falls with t, so the weights never rise; small t sit on the cap γ, large t → 0.
        assert!(w.windows(2).all(|p| p[1] <= p[0]));
        assert_eq!(w[0], w[100]);
        assert!(w[999] < 1e-3 * w[0], "w(999) = {}", w[999]);
        // The cap binds where ᾱ/(1 − ᾱ) > 5, i.e. ᾱ > 5/6: the first ~26 % of the cosine steps.
        let capped = w.iter().filter(|&&v| v == w[0]).count();
        assert!((200..320).contains(&capped), "{capped} capped steps");
        let mut cfg = TrainConfig::tiny(6);
        cfg.min_snr = Some(0.0);
        assert!(matches!(cfg.validate(), Err(Error::Config(_))));
    }

    #[test]
    fn loss_per_item_is_the_flat_mean() {
        let dev = Device::flex();
        let x0 = Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [2, 1, 2]),
            &dev,
        );
        let pred = Tensor::<3>::zeros([2, 1, 2], &dev);
        let l = loss_per_item(x0, pred)
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        assert_eq!(l, vec![2.5, 12.5]);
    }
}
