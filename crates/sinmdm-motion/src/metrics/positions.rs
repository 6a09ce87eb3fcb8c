//! [`JointPositions`]: global joint positions `[frames, joints, 3]` as the FK-based metrics
//! (smoothness, foot skate) read them.
//!
//! Conventions: f64, row-major (frame, then joint, then x/y/z); Y-up, metres, one frame per
//! 1/fps seconds. Forward kinematics lives elsewhere; callers convert its output into this.

use super::{MetricsError, Result};

/// Global joint positions, `[frames, joints]` points in metres (Y up).
#[derive(Debug, Clone, PartialEq)]
pub struct JointPositions {
    points: Vec<[f64; 3]>,
    frames: usize,
    joints: usize,
}

impl JointPositions {
    /// Wraps `frames × joints` points (frame-major). Errors on a length mismatch or zero joints.
    pub fn new(points: Vec<[f64; 3]>, frames: usize, joints: usize) -> Result<Self> {
        if joints == 0 {
            return Err(MetricsError::Empty {
                what: "positions (joints)",
            });
        }
        if points.len() != frames * joints {
            return Err(MetricsError::LengthMismatch {
                what: "joint positions",
                expected: frames * joints,
                found: points.len(),
            });
        }
        Ok(Self {
            points,
            frames,
            joints,
        })
    }

    /// From a flat `[frames, joints, 3]` f32 buffer.
    pub fn from_flat_f32(flat: &[f32], frames: usize, joints: usize) -> Result<Self> {
        if flat.len() != frames * joints * 3 {
            return Err(MetricsError::LengthMismatch {
                what: "joint positions (flat)",
                expected: frames * joints * 3,
                found: flat.len(),
            });
        }
        let points = flat
            .chunks_exact(3)
            .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
            .collect();
        Self::new(points, frames, joints)
    }

    /// From a flat `[frames, joints, 3]` f64 buffer.
    pub fn from_flat_f64(flat: &[f64], frames: usize, joints: usize) -> Result<Self> {
        if flat.len() != frames * joints * 3 {
            return Err(MetricsError::LengthMismatch {
                what: "joint positions (flat)",
                expected: frames * joints * 3,
                found: flat.len(),
            });
        }
        Self::new(
            flat.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
            frames,
            joints,
        )
    }

    /// Number of frames N.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Number of joints J.
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// Position of joint `j` at frame `n`.
    pub fn get(&self, n: usize, j: usize) -> [f64; 3] {
        self.points[n * self.joints + j]
    }

    /// All joints of frame `n`.
    pub fn frame(&self, n: usize) -> &[[f64; 3]] {
        &self.points[n * self.joints..(n + 1) * self.joints]
    }
}
