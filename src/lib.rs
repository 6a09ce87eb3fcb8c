//! sinmdm: Single Motion Diffusion in Rust.
pub use sinmdm_model;
pub use sinmdm_motion;
