//! sinmdm-motion owns motion data and motion files: BVH read/write, skeletons, rotations,
//! forward kinematics, units and axes, foot contacts, the SinMDM feature representation, glTF
//! export and the motion metrics. It knows nothing of Burn or of neural networks: the bridge to
//! the model is [`representation`], which turns a clip into a `[frames, channels]` matrix and
//! back.

pub mod atomic;
pub mod bvh;
pub mod contacts;
pub mod error;
pub mod fk;
pub mod gltf;
pub mod gltf_import;
pub mod mask;
pub mod metrics;
pub mod motion;
pub mod render;
pub mod representation;
pub mod resample;
pub mod rotation;
pub mod skeleton;
pub mod units;

pub use error::{Error, Result};
pub use motion::{Clip, Frames, Motion, Pose};
pub use rotation::Rot6;
pub use skeleton::{Axis, Channel, Joint, Skeleton, TranslationMode};
