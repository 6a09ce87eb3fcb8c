//! Criterion groups, one file per subject.

pub mod unet_step;
