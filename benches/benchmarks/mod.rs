//! Criterion groups, one file per subject.

pub mod metrics;
pub mod stream;
pub mod unet_step;
