//! sinmdm-model owns the SinMDM network (the paper's shallow QnA-UNet), the DDPM schedule,
//! training and sampling on Burn. It works on `[batch, channels, frames]` feature tensors and
//! knows nothing of BVH text, skeletons or files other than its own model file.
//!
//! The backend is chosen at run time through a Burn `Device` (see [`device`]); Flex (pure-Rust
//! CPU) is the default, wgpu and cuda are opt-in cargo features.

pub mod adamw;
pub mod allocator;
mod channels_last;
pub mod config;
pub mod device;
pub mod ema;
pub mod embedding;
pub mod error;
pub mod features;
pub mod hot_workers;
pub mod import;
pub mod kernels;
pub mod model_file;
pub mod qna;
pub mod resblock;
pub mod resize;
pub mod sampler;
pub mod schedule;
pub mod train;
pub mod unet;

pub use config::UNetConfig;
pub use device::DeviceKind;
pub use error::{Error, Result};
pub use unet::UNet;
