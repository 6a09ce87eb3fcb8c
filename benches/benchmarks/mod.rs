//! Criterion groups, one file per subject.

pub mod metrics;
pub mod unet_step;
