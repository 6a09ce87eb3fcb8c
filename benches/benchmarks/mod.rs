//! Criterion groups, one file per subject.

pub mod conv_k3;
pub mod metrics;
pub mod stream;
pub mod unet_step;
