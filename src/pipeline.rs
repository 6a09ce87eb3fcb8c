//! The clip ↔ model pipeline: preparing a clip for training and turning samples back into clips
//! and files. Everything a model needs at sampling time is stored in its file ([`MotionMeta`]),
//! so generation never re-reads the training BVH.

use serde::{Deserialize, Serialize};
use sinmdm_model::features::{FeatureBatch, Features as ModelFeatures};
use sinmdm_model::model_file::{ModelFile, ModelSource};
use sinmdm_model::sampler::{
    self, ChannelBounds, Rot6Projection, SampleHooks, SampleOptions, SamplerKind,
};
use sinmdm_model::schedule::Schedule;
use sinmdm_model::unet::UNet;
use sinmdm_motion::metrics::Features as MotionFeatures;
use sinmdm_motion::representation::{
    self, EncodeOptions, LayoutKind, RepresentationMeta, SlotKind,
};
use sinmdm_motion::resample::{self, ResampleReport};
use sinmdm_motion::units::{self, Conversion};
use sinmdm_motion::{Clip, Frames, Motion, Skeleton};
use std::path::{Path, PathBuf};

/// Errors of the pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// From the motion crate.
    #[error(transparent)]
    Motion(#[from] sinmdm_motion::Error),
    /// From the model crate.
    #[error(transparent)]
    Model(#[from] sinmdm_model::Error),
    /// From the metrics.
    #[error(transparent)]
    Metrics(#[from] sinmdm_motion::metrics::MetricsError),
    /// A model file whose motion description cannot be read.
    #[error(
        "{path}: the model's motion description is unreadable ({reason}); was it written by sinmdm?"
    )]
    Meta {
        /// the model file
        path: PathBuf,
        /// what failed
        reason: String,
    },
    /// An invalid request.
    #[error("{0}")]
    Invalid(String),
}

/// Result alias of the pipeline.
pub type Result<T> = std::result::Result<T, Error>;

/// What a BVH writer needs from the source file: its skeleton in file units (channel lists,
/// Euler orders, End Sites, names) and its first frame (the start of Euler continuity).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BvhTemplate {
    /// The file's skeleton, file units and axes.
    pub skeleton: Skeleton,
    /// The file's first (kept) frame row.
    pub first_frame: Vec<f64>,
    /// The file's frame time, seconds.
    pub frame_time: f64,
}

impl BvhTemplate {
    /// The template of a file, starting at frame `first` (after a trim).
    pub fn of(motion: &Motion, first: usize) -> BvhTemplate {
        let row = if motion.frame_count() > first && motion.skeleton.channel_count() > 0 {
            motion.frames.row(first).to_vec()
        } else {
            vec![0.0; motion.skeleton.channel_count()]
        };
        BvhTemplate {
            skeleton: motion.skeleton.clone(),
            first_frame: row,
            frame_time: motion.frame_time,
        }
    }

    /// A one-frame [`Motion`] to pass as the writer's template.
    pub fn motion(&self) -> Motion {
        let n = self.skeleton.channel_count();
        Motion {
            skeleton: self.skeleton.clone(),
            frames: Frames::new(n, 1, self.first_frame.clone())
                .unwrap_or_else(|| Frames::new(0, 0, vec![]).expect("empty frames are valid")),
            frame_count: 1,
            frame_time: self.frame_time,
        }
    }
}

/// The motion description stored in a model file (MOTION.md §7.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionMeta {
    /// Channel map, skeleton in metres/Y-up, contacts, begin position.
    pub representation: RepresentationMeta,
    /// Units, axes, trim and translation mode of the source file.
    pub conversion: Conversion,
    /// How the source was brought to the model frame rate.
    pub resample: ResampleReport,
    /// The source file's layout, for writing BVH back.
    pub template: BvhTemplate,
    /// Frames of the training clip at the model frame rate.
    pub frames: usize,
    /// The source file's name (informational).
    pub source_name: String,
}

impl MotionMeta {
    /// Model frames per second.
    pub fn fps(&self) -> f64 {
        1.0 / self.representation.frame_time
    }
}

/// How to prepare a clip for training.
#[derive(Clone, Debug, PartialEq)]
pub struct PrepareOptions {
    /// Model frame rate; `None` keeps the clip's own.
    pub fps: Option<f64>,
    /// Contact joints (indices); `None` detects them.
    pub contact_joints: Option<Vec<usize>>,
    /// Contact speed threshold, m/s.
    pub contact_speed_mps: f64,
    /// Feature layout.
    pub layout: LayoutKind,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        PrepareOptions {
            fps: Some(30.0),
            contact_joints: None,
            contact_speed_mps: EncodeOptions::default().contact_speed_mps,
            layout: LayoutKind::Generic,
        }
    }
}

/// A clip ready to train on.
#[derive(Clone, Debug)]
pub struct TrainingData {
    /// The features `[C, F]`.
    pub features: ModelFeatures,
    /// What the model file must remember.
    pub meta: MotionMeta,
}

impl TrainingData {
    /// The model-file source description (hash, fps, motion metadata).
    pub fn source(&self, hash: Option<String>) -> ModelSource {
        ModelSource {
            hash,
            fps: Some(self.meta.fps()),
            motion: serde_json::to_value(&self.meta).unwrap_or(serde_json::Value::Null),
        }
    }
}

/// A short, stable hash of a file's bytes (SHA-256, hex).
pub fn source_hash(bytes: &[u8]) -> String {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// `[F, C]` motion features → `[C, F]` model features.
pub fn features_to_model(f: &MotionFeatures) -> Result<ModelFeatures> {
    let (frames, c) = (f.frames(), f.dim());
    let mut data = vec![0f32; frames * c];
    for t in 0..frames {
        for (ch, v) in f.row(t).iter().enumerate() {
            data[ch * frames + t] = *v;
        }
    }
    Ok(ModelFeatures::new(c, frames, data)?)
}

/// `[C, F]` model features → `[F, C]` motion features.
pub fn features_from_model(f: &ModelFeatures) -> Result<MotionFeatures> {
    let (c, frames) = (f.channels(), f.frames());
    let src = f.data();
    let mut data = vec![0f32; frames * c];
    for ch in 0..c {
        for t in 0..frames {
            data[t * c + ch] = src[ch * frames + t];
        }
    }
    Ok(MotionFeatures::new(data, frames, c)?)
}

/// Reads a BVH file with the default conversion (detected units, up axis and T-pose trim) and
/// prepares it for training, named after the file stem: the whole path from a file to
/// [`TrainingData`] in one call, for engines that train in-process.
///
/// ```no_run
/// let data = sinmdm::prepare_bvh("walk.bvh".as_ref(), &Default::default())?;
/// println!("{} channels × {} frames", data.features.channels(), data.features.frames());
/// # Ok::<(), sinmdm::Error>(())
/// ```
pub fn prepare_bvh(path: &Path, opts: &PrepareOptions) -> Result<TrainingData> {
    let (motion, _) = sinmdm_motion::bvh::read_file(path, &Default::default())?;
    let (clip, conversion, _) = units::to_clip(&motion, &Default::default())?;
    let name = path
        .file_stem()
        .map_or_else(|| "clip".to_string(), |s| s.to_string_lossy().into_owned());
    prepare(&motion, &clip, &conversion, &name, opts)
}

/// Resamples and encodes a clip (already in metres, Y-up) for training.
pub fn prepare(
    motion: &Motion,
    clip: &Clip,
    conversion: &Conversion,
    source_name: &str,
    opts: &PrepareOptions,
) -> Result<TrainingData> {
    let (clip, report) = match opts.fps {
        Some(fps) => resample::resample(clip, fps)?,
        None => {
            let fps = resample::nominal_fps(clip.frame_time);
            resample::resample(clip, fps)?
        }
    };
    let enc = EncodeOptions {
        layout: opts.layout,
        contact_joints: opts.contact_joints.clone(),
        contact_speed_mps: opts.contact_speed_mps,
        ..EncodeOptions::default()
    };
    let (features, representation) = representation::encode(&clip, &enc)?;
    let frames = features.frames();
    Ok(TrainingData {
        features: features_to_model(&features)?,
        meta: MotionMeta {
            representation,
            conversion: conversion.clone(),
            resample: report,
            template: BvhTemplate::of(motion, conversion.trimmed_frames),
            frames,
            source_name: source_name.to_string(),
        },
    })
}

/// How to sample.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerateOptions {
    /// Frames per motion at the model frame rate.
    pub frames: usize,
    /// Number of motions.
    pub count: usize,
    /// Seed of the noise.
    pub seed: u64,
    /// The reverse process (default: [`SamplerKind::FAST`]).
    pub sampler: SamplerKind,
    /// Application hooks (inpainting, ILVR).
    pub hooks: SampleHooks,
}

impl GenerateOptions {
    /// `count` motions of `frames` frames with the default fast sampler.
    pub fn new(frames: usize, count: usize, seed: u64) -> GenerateOptions {
        GenerateOptions {
            frames,
            count,
            seed,
            sampler: SamplerKind::FAST,
            hooks: SampleHooks::default(),
        }
    }
}

/// A loaded model, ready to sample. Holds no file handles.
///
/// Sampling projects the prediction x̂0 at every step onto values the representation can hold:
/// each row-6D group is replaced by the rotation it decodes to (Gram–Schmidt on rows), and every
/// channel is clamped to its range (contact labels in [0, 1], pads 0; see
/// [`representation::Layout::value_bounds`]). The last step returns x̂0, so a sample's features
/// are exactly what decoding reads: orthonormal rotations, valid contact labels. The reference
/// samples unprojected (`clip_denoised = False`), which [`Generator::set_project`]`(false)`
/// reproduces.
pub struct Generator {
    file: ModelFile,
    unet: UNet,
    meta: MotionMeta,
    device: burn::prelude::Device,
    schedule: Schedule,
    bounds: ChannelBounds,
    rot6: Rot6Projection,
    project: bool,
}

impl Generator {
    /// Loads a model file onto `device`.
    pub fn load(path: &Path, device: &burn::prelude::Device) -> Result<Generator> {
        let (file, unet) = ModelFile::load(path, device)?;
        Generator::from_parts(file, unet, device, path)
    }

    /// A generator from an in-memory model (e.g. straight after training).
    pub fn from_parts(
        file: ModelFile,
        unet: UNet,
        device: &burn::prelude::Device,
        path: &Path,
    ) -> Result<Generator> {
        let meta: MotionMeta =
            serde_json::from_value(file.source.motion.clone()).map_err(|e| Error::Meta {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })?;
        if meta.representation.channels() != file.unet.in_channels {
            return Err(Error::Meta {
                path: path.to_path_buf(),
                reason: format!(
                    "the layout has {} channels, the network {}",
                    meta.representation.channels(),
                    file.unet.in_channels
                ),
            });
        }
        let layout = &meta.representation.layout;
        let (lo, hi) = layout.value_bounds().into_iter().unzip();
        let rot6 = layout
            .slots
            .iter()
            .filter(|s| matches!(s.kind, SlotKind::Rotation { .. }))
            .map(|s| s.offset)
            .collect();
        Ok(Generator {
            bounds: ChannelBounds::new(lo, hi)?,
            rot6: Rot6Projection::new(rot6),
            project: true,
            file,
            unet,
            meta,
            device: device.clone(),
            schedule: Schedule::paper(),
        })
    }

    /// Whether sampling projects x̂0 onto the representation's valid values (on by default;
    /// off samples as the reference does). See [`Generator`].
    pub fn set_project(&mut self, on: bool) {
        self.project = on;
    }

    /// Whether sampling projects x̂0 (see [`Generator::set_project`]).
    pub fn projects(&self) -> bool {
        self.project
    }

    /// The model file's description.
    pub fn model_file(&self) -> &ModelFile {
        &self.file
    }

    /// The motion description.
    pub fn meta(&self) -> &MotionMeta {
        &self.meta
    }

    /// Model frames per second.
    pub fn fps(&self) -> f64 {
        self.meta.fps()
    }

    /// Samples raw features `[N, C, F]`.
    pub fn sample_features(
        &self,
        opts: &GenerateOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<FeatureBatch> {
        if opts.frames == 0 || opts.count == 0 {
            return Err(Error::Invalid(format!(
                "cannot generate {} motion(s) of {} frames",
                opts.count, opts.frames
            )));
        }
        let mut hooks = opts.hooks.clone();
        if self.project {
            hooks.bounds.get_or_insert_with(|| self.bounds.clone());
            hooks.rot6.get_or_insert_with(|| self.rot6.clone());
        }
        let so = SampleOptions::new(opts.count, opts.frames, opts.seed)
            .with_sampler(opts.sampler)
            .with_hooks(hooks);
        Ok(sampler::sample(
            &self.unet,
            &self.schedule,
            &so,
            &self.device,
            progress,
        )?)
    }

    /// Decodes one sampled motion `[C, F]` into a clip (metres, Y-up, the source skeleton).
    pub fn decode(&self, features: &ModelFeatures) -> Result<Clip> {
        let f = features_from_model(features)?;
        let (clip, _report) = representation::decode(&f, &self.meta.representation)?;
        Ok(clip)
    }

    /// Samples and decodes `count` motions.
    pub fn generate(&self, opts: &GenerateOptions) -> Result<Vec<Clip>> {
        self.generate_with_progress(opts, &mut |_, _| {})
    }

    /// [`Generator::generate`] with a progress callback `(step, total)`.
    pub fn generate_with_progress(
        &self,
        opts: &GenerateOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Clip>> {
        let batch = self.sample_features(opts, progress)?;
        batch.into_items().iter().map(|f| self.decode(f)).collect()
    }

    /// A clip in the source file's own form (units, axes, channel layout), for BVH writing.
    pub fn to_motion(&self, clip: &Clip) -> Result<Motion> {
        Ok(units::to_motion(
            clip,
            &self.meta.template.motion(),
            &self.meta.conversion,
        )?)
    }
}
