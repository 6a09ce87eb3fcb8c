//! sinmdm: Single Motion Diffusion in Rust — the embedding API.
//!
//! This crate joins [`sinmdm_motion`] (clips, files, representation) and [`sinmdm_model`]
//! (network, training, sampling): it turns a clip into training data ([`prepare`]), and a trained
//! model file back into motion ([`Generator`]). The `sinmdm` CLI and game engines use the same
//! calls; nothing in the sampling path touches the file system once a [`Generator`] is loaded.
//!
//! ```no_run
//! use sinmdm::{Generator, GenerateOptions};
//! let device = sinmdm::model::device::device(sinmdm::model::device::DeviceKind::Flex)?;
//! let generator = Generator::load("walk.model".as_ref(), &device)?;
//! let clips = generator.generate(&GenerateOptions::new(300, 1, 7))?;
//! // Per-frame local joint rotations (glam quaternions) and the root translation, metres, Y-up:
//! let pose = &clips[0].poses[0];
//! println!("{:?} {:?}", pose.rotations[0], pose.translations[0]);
//! # Ok::<(), sinmdm::Error>(())
//! ```

pub mod apps;
mod pipeline;
pub mod stream;

pub use pipeline::{
    BvhTemplate, Error, GenerateOptions, Generator, MotionMeta, PrepareOptions, Result,
    TrainingData, features_from_model, features_to_model, prepare, prepare_bvh, source_hash,
};
pub use sinmdm_model as model;
pub use sinmdm_motion as motion;
pub use stream::{MotionStream, StreamFrame, StreamOptions};

// The README's Rust snippets compile as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
