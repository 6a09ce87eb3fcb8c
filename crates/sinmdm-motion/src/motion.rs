//! Motion data in two forms.
//!
//! * [`Motion`] is a clip as its file says it: skeleton, the raw channel values of every frame
//!   (file units, degrees, file axes) and the frame time. It is what BVH reading and writing deal
//!   in, and keeps everything needed to write the same file back.
//! * [`Clip`] is a clip in the working convention: per frame and joint a local rotation
//!   ([`DQuat`]) and a local translation (**metres, Y-up**), on a skeleton whose offsets are in
//!   metres, Y-up. FK, contacts, the representation and glTF export work on it.
//!   [`crate::units`] converts between the two.

use crate::skeleton::Skeleton;
use glam::{DQuat, DVec3};

/// Raw channel values, row-major `[frame][channel]`, in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct Frames {
    channels: usize,
    values: Vec<f64>,
}

impl Frames {
    /// Frames from row-major values; `values.len()` must be a multiple of `channels`
    /// (any length when `channels` is 0, which then holds `frames` empty rows).
    pub fn new(channels: usize, frames: usize, values: Vec<f64>) -> Option<Frames> {
        if values.len() != channels * frames {
            return None;
        }
        let _ = frames;
        Some(Frames { channels, values })
    }

    /// Number of frames. A skeleton with no channels at all still has its frames counted by the
    /// caller; see [`Motion::frame_count`].
    pub fn len(&self) -> usize {
        self.values.len().checked_div(self.channels).unwrap_or(0)
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Values per frame.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Frame `f`'s values.
    pub fn row(&self, f: usize) -> &[f64] {
        &self.values[f * self.channels..(f + 1) * self.channels]
    }

    /// Frame `f`'s values, mutable.
    pub fn row_mut(&mut self, f: usize) -> &mut [f64] {
        &mut self.values[f * self.channels..(f + 1) * self.channels]
    }

    /// All values, row-major.
    pub fn values(&self) -> &[f64] {
        &self.values
    }
}

/// A clip as stored in a BVH file (file units, degrees, file axes).
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// The hierarchy, offsets in file units.
    pub skeleton: Skeleton,
    /// The raw channel values.
    pub frames: Frames,
    /// Number of frames (kept separately because a skeleton may have zero channels).
    pub frame_count: usize,
    /// Seconds per frame, as in the file.
    pub frame_time: f64,
}

impl Motion {
    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.frame_count
    }
}

/// One frame of local transforms, one entry per joint in skeleton order.
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    /// Local rotation of each joint (identity for joints without rotation channels).
    pub rotations: Vec<DQuat>,
    /// Local translation of each joint in metres, Y-up (the rest offset when not animated).
    pub translations: Vec<DVec3>,
}

/// A clip in the working convention: metres, Y-up, quaternions.
#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    /// The hierarchy with offsets in metres, Y-up (channel lists as in the source file).
    pub skeleton: Skeleton,
    /// One pose per frame.
    pub poses: Vec<Pose>,
    /// Seconds per frame.
    pub frame_time: f64,
}

impl Clip {
    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.poses.len()
    }

    /// Frames per second (`1 / frame_time`).
    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time
    }
}
