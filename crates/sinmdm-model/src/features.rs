//! Host-side feature arrays: one motion `[C, F]` ([`Features`]) and a batch `[N, C, F]`
//! ([`FeatureBatch`]), f32, row-major, channels first and time last (MODEL.md §1). These are the
//! values that cross the boundary between this crate and its callers; tensors stay inside.

use burn::prelude::*;

use crate::error::{Error, Result};

/// One motion in the model representation: `channels × frames` f32, channel-major
/// (`data[c * frames + f]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    channels: usize,
    frames: usize,
    data: Vec<f32>,
}

impl Features {
    /// Wraps `data` (length `channels * frames`, channel-major).
    pub fn new(channels: usize, frames: usize, data: Vec<f32>) -> Result<Self> {
        if channels == 0 || frames == 0 {
            return Err(Error::Invalid(format!(
                "features must have at least one channel and one frame, got {channels}×{frames}"
            )));
        }
        if data.len() != channels * frames {
            return Err(Error::Invalid(format!(
                "features {channels}×{frames} need {} values, got {}",
                channels * frames,
                data.len()
            )));
        }
        Ok(Self {
            channels,
            frames,
            data,
        })
    }

    /// An all-zero array.
    pub fn zeros(channels: usize, frames: usize) -> Result<Self> {
        Self::new(channels, frames, vec![0.0; channels * frames])
    }

    /// Number of channels C.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of frames F.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The values, channel-major.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// The values, channel-major, mutable.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// Channel `c` as a time series of `frames` values.
    pub fn channel(&self, c: usize) -> &[f32] {
        &self.data[c * self.frames..(c + 1) * self.frames]
    }

    /// Consumes the array, returning its values.
    pub fn into_data(self) -> Vec<f32> {
        self.data
    }

    /// `true` if both arrays have the same `[C, F]` shape.
    pub fn same_shape(&self, other: &Features) -> bool {
        self.channels == other.channels && self.frames == other.frames
    }
}

/// A batch of motions `[N, C, F]`, f32, row-major (`data[(n * C + c) * F + f]`).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureBatch {
    n: usize,
    channels: usize,
    frames: usize,
    data: Vec<f32>,
}

impl FeatureBatch {
    /// Wraps `data` (length `n * channels * frames`).
    pub fn new(n: usize, channels: usize, frames: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != n * channels * frames {
            return Err(Error::Invalid(format!(
                "batch {n}×{channels}×{frames} needs {} values, got {}",
                n * channels * frames,
                data.len()
            )));
        }
        Ok(Self {
            n,
            channels,
            frames,
            data,
        })
    }

    /// Number of items N.
    pub fn len(&self) -> usize {
        self.n
    }

    /// `true` if the batch holds no items.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Number of channels C.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of frames F.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The values, row-major `[N, C, F]`.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// Item `i` as a `[C, F]` slice.
    pub fn item_data(&self, i: usize) -> &[f32] {
        let len = self.channels * self.frames;
        &self.data[i * len..(i + 1) * len]
    }

    /// Item `i` as an owned [`Features`].
    pub fn item(&self, i: usize) -> Features {
        Features {
            channels: self.channels,
            frames: self.frames,
            data: self.item_data(i).to_vec(),
        }
    }

    /// Splits the batch into its items.
    pub fn into_items(self) -> Vec<Features> {
        (0..self.n).map(|i| self.item(i)).collect()
    }

    /// Consumes the batch, returning its values.
    pub fn into_data(self) -> Vec<f32> {
        self.data
    }

    /// Uploads the batch as a `[N, C, F]` tensor.
    pub fn to_tensor(&self, device: &Device) -> Tensor<3> {
        Tensor::from_data(
            TensorData::new(self.data.clone(), [self.n, self.channels, self.frames]),
            device,
        )
    }

    /// Downloads a `[N, C, F]` tensor.
    pub fn from_tensor(t: Tensor<3>) -> Result<Self> {
        let [n, c, f] = t.dims();
        let data = t
            .into_data()
            .try_into_vec_as::<f32>()
            .map_err(|e| Error::Invalid(format!("cannot read tensor back: {e:?}")))?;
        Self::new(n, c, f, data)
    }
}
