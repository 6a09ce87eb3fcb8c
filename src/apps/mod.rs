//! The applications of a trained model (MODEL.md §5), inference only: in-betweening
//! ([`inbetween`]), expansion ([`expand`]), spatial composition ([`compose`]), harmonization and
//! style transfer ([`harmonize`]) and crowds ([`crowd`]).
//!
//! Every application but the crowd starts from a [`Reference`]: a clip on the model's skeleton
//! (any clip, also one the model never saw), resampled to the model frame rate and encoded with
//! the **model's** channel map. The applications build a keep-mask K (`[C, F]`, 1 = take from the
//! reference, [`keep`]) or an ILVR reference in that representation and hand them to the sampler's
//! hooks; the kept parts come back bit for bit (the last sampling step returns the blended x̂0).
//!
//! Conventions: frame ranges here are half-open ranges of **model** frames (the reference after
//! resampling); [`Reference::model_ranges`] turns user ranges in the reference's own frame rate
//! into them. Outputs are decoded so that their root starts where the reference's does
//! ([`decode_anchored`]).

pub mod compose;
pub mod crowd;
pub mod expand;
pub mod harmonize;
pub mod inbetween;
pub mod keep;
pub mod reference;

pub use reference::{Reference, check_skeleton, encode_with_meta};

use crate::pipeline::{Error, GenerateOptions, Generator, Result, features_from_model};
use sinmdm_model::features::Features as ModelFeatures;
use sinmdm_model::sampler::{SampleHooks, SamplerKind};
use sinmdm_motion::Clip;
use sinmdm_motion::representation::{self, GroundPoint, SlotKind};

/// How an application samples: how many results, the seed and the reverse process.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sampling {
    /// Number of results (one batch; the sampler chunks it).
    pub count: usize,
    /// Seed of the noise.
    pub seed: u64,
    /// The reverse process.
    pub sampler: SamplerKind,
}

impl Sampling {
    /// `count` results with `seed` and the default fast sampler ([`SamplerKind::FAST`]).
    pub fn new(count: usize, seed: u64) -> Sampling {
        Sampling {
            count,
            seed,
            sampler: SamplerKind::FAST,
        }
    }
}

/// What an application produced.
#[derive(Clone, Debug)]
pub struct AppOutput {
    /// The sampled motions, model features `[C, F]`.
    pub features: Vec<ModelFeatures>,
    /// The same motions decoded (metres, Y-up, the model's skeleton, model frame rate).
    pub clips: Vec<Clip>,
    /// The keep-mask K used (`[C, F]`, 1 = from the reference), if any.
    pub keep: Option<ModelFeatures>,
    /// The reference the hooks saw (`[C, F]`): the encoded reference, the padded one for
    /// expansion, the composed `y0` for partial harmonization.
    pub reference: ModelFeatures,
}

/// A progress callback `(steps done, total steps)`.
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize);

/// Samples `sampling.count` motions of `frames` frames with `hooks`.
pub(crate) fn sample(
    generator: &Generator,
    frames: usize,
    sampling: &Sampling,
    hooks: SampleHooks,
    progress: Progress,
) -> Result<Vec<ModelFeatures>> {
    let opts = GenerateOptions {
        frames,
        count: sampling.count,
        seed: sampling.seed,
        sampler: sampling.sampler,
        hooks,
    };
    Ok(generator.sample_features(&opts, progress)?.into_items())
}

/// The first channel of the root slot `[v_x, y, v_z, 0, 0, 0]` of a model's channel map.
pub(crate) fn root_slot_offset(generator: &Generator) -> Result<usize> {
    generator
        .meta()
        .representation
        .layout
        .slots
        .iter()
        .find(|s| s.kind == SlotKind::Root)
        .map(|s| s.offset)
        .ok_or_else(|| Error::Invalid("the model's channel map has no root slot".into()))
}

/// Decodes one sampled motion so that its root passes through `anchor` (ground x, z, metres) at
/// frame `anchor_frame`: the start position becomes `anchor − Σ_{t=1..anchor_frame} v[t]`
/// (MOTION.md §7.4 decoding integrates `v` from the start).
pub fn decode_anchored(
    generator: &Generator,
    features: &ModelFeatures,
    anchor_frame: usize,
    anchor: GroundPoint,
) -> Result<Clip> {
    let root = root_slot_offset(generator)?;
    let frames = features.frames();
    if anchor_frame >= frames {
        return Err(Error::Invalid(format!(
            "anchor frame {anchor_frame} is outside a motion of {frames} frames"
        )));
    }
    let vx = features.channel(root);
    let vz = features.channel(root + 2);
    let (mut dx, mut dz) = (0.0f64, 0.0f64);
    for t in 1..=anchor_frame {
        dx += f64::from(vx[t]);
        dz += f64::from(vz[t]);
    }
    let mut meta = generator.meta().representation.clone();
    meta.begin = GroundPoint {
        x: anchor.x - dx,
        z: anchor.z - dz,
    };
    let (clip, _report) = representation::decode(&features_from_model(features)?, &meta)?;
    Ok(clip)
}

/// Blends `base ⊙ (1 − K) + y ⊙ K`: what hook (A) does to x̂0, used to compose references.
pub(crate) fn blend(
    base: &ModelFeatures,
    y: &ModelFeatures,
    k: &ModelFeatures,
) -> Result<ModelFeatures> {
    if !base.same_shape(y) || !base.same_shape(k) {
        return Err(Error::Invalid(format!(
            "cannot blend motions of {}×{}, {}×{} and a mask of {}×{}",
            base.channels(),
            base.frames(),
            y.channels(),
            y.frames(),
            k.channels(),
            k.frames()
        )));
    }
    let data = base
        .data()
        .iter()
        .zip(y.data())
        .zip(k.data())
        .map(|((&b, &y), &k)| b * (1.0 - k) + y * k)
        .collect();
    Ok(ModelFeatures::new(base.channels(), base.frames(), data)?)
}

/// The first `frames` frames of `[C, F]` features.
pub(crate) fn truncate(f: &ModelFeatures, frames: usize) -> Result<ModelFeatures> {
    let (c, n) = (f.channels(), f.frames());
    let frames = frames.min(n);
    let mut data = Vec::with_capacity(c * frames);
    for ch in 0..c {
        data.extend_from_slice(&f.channel(ch)[..frames]);
    }
    Ok(ModelFeatures::new(c, frames, data)?)
}
