//! Fused CPU operations for the QnA-UNet on channels-last tensors
//! (`[batch, frames, channels]`), each with a hand-written backward pass for Burn's autodiff.
//!
//! Every public op takes and returns ordinary Burn `Tensor`s. On Flex (plain or autodiff) it runs
//! the fast path; on any other backend it falls back to a formulation in generic Burn ops (also
//! public, as `*_reference`, and used as the oracle of the tests), so model code never needs to
//! know which backend it runs on.

#[cfg(feature = "flex")]
pub(crate) mod bridge;
#[cfg(feature = "flex")]
mod fast_math;
#[cfg(feature = "flex")]
mod flex_buf;
#[cfg(feature = "flex")]
mod gemm;
#[cfg(feature = "flex")]
mod panel_gemm;
#[cfg(all(test, feature = "flex"))]
mod test_util;
#[cfg(feature = "flex")]
mod unwritten;
#[cfg(feature = "flex")]
mod winograd;

pub mod concat;
pub mod conv_k3;
pub mod dropout;
pub mod group_norm_act;
pub mod linear;
pub mod mse;
pub mod residual;
pub mod window_attention;

pub use concat::{concat_channels, concat_channels_reference};
pub use conv_k3::{conv_k3, conv_k3_dilated, conv_k3_dilated_reference, conv_k3_reference};
pub use dropout::{dropout, dropout_reference};
pub use group_norm_act::{Activation, GroupNormSpec, group_norm_act, group_norm_act_reference};
pub use linear::{linear, linear_reference};
pub use mse::{mse_per_item, mse_per_item_reference};
pub use residual::{residual_add, residual_add_reference};
pub use window_attention::{window_attention, window_attention_reference};
