//! [`Features`]: the per-frame feature matrix that every feature-based metric reads.
//!
//! Layout: `[frames, dim]`, row-major, `f32` (the reference evaluates in float32; samples come
//! out of the model as f32). Row `t` is frame `t`. For the benchmark, the features are the
//! training representation minus its last 6 channels ([`Features::without_last_channels`]).

use std::ops::Range;

use super::{MetricsError, Result};

/// A motion as a `[frames, dim]` row-major f32 matrix, one row per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    data: Vec<f32>,
    frames: usize,
    dim: usize,
}

impl Features {
    /// Wraps a row-major `[frames, dim]` buffer. Errors if `data.len() != frames·dim` or if
    /// `frames` or `dim` is 0.
    pub fn new(data: Vec<f32>, frames: usize, dim: usize) -> Result<Self> {
        if frames == 0 {
            return Err(MetricsError::Empty {
                what: "features (frames)",
            });
        }
        if dim == 0 {
            return Err(MetricsError::Empty {
                what: "features (channels)",
            });
        }
        let expected = frames
            .checked_mul(dim)
            .ok_or(MetricsError::LengthMismatch {
                what: "features",
                expected: usize::MAX,
                found: data.len(),
            })?;
        if data.len() != expected {
            return Err(MetricsError::LengthMismatch {
                what: "features",
                expected,
                found: data.len(),
            });
        }
        Ok(Self { data, frames, dim })
    }

    /// Converts a row-major f64 `[frames, dim]` buffer to f32 features.
    pub fn from_f64(data: &[f64], frames: usize, dim: usize) -> Result<Self> {
        Self::new(data.iter().map(|&v| v as f32).collect(), frames, dim)
    }

    /// Builds features from rows that must all have the same length.
    pub fn from_rows<R: AsRef<[f32]>>(rows: &[R]) -> Result<Self> {
        let first = rows.first().ok_or(MetricsError::Empty {
            what: "features (frames)",
        })?;
        let dim = first.as_ref().len();
        let mut data = Vec::with_capacity(rows.len() * dim);
        for row in rows {
            let row = row.as_ref();
            if row.len() != dim {
                return Err(MetricsError::DimMismatch {
                    what: "feature row",
                    expected: dim,
                    found: row.len(),
                });
            }
            data.extend_from_slice(row);
        }
        Self::new(data, rows.len(), dim)
    }

    /// Builds `[frames, dim]` features with `value(t, c)` at frame t, channel c.
    pub fn from_fn(
        frames: usize,
        dim: usize,
        mut value: impl FnMut(usize, usize) -> f32,
    ) -> Result<Self> {
        let mut data = Vec::with_capacity(frames * dim);
        for t in 0..frames {
            for c in 0..dim {
                data.push(value(t, c));
            }
        }
        Self::new(data, frames, dim)
    }

    /// Number of frames (rows).
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Number of channels per frame (columns).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Frame `t` as a slice of `dim` values. Panics if `t >= frames` (an indexing bug).
    pub fn row(&self, t: usize) -> &[f32] {
        &self.data[t * self.dim..(t + 1) * self.dim]
    }

    /// The value at frame `t`, channel `c`.
    pub fn get(&self, t: usize, c: usize) -> f32 {
        self.data[t * self.dim + c]
    }

    /// The whole row-major buffer.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// Consumes the features and returns the row-major buffer.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    /// Iterates over the frames.
    pub fn rows(&self) -> impl ExactSizeIterator<Item = &[f32]> {
        self.data.chunks_exact(self.dim)
    }

    /// The time series of channel `c`, widened to f64.
    pub fn channel(&self, c: usize) -> Vec<f64> {
        (0..self.frames)
            .map(|t| f64::from(self.get(t, c)))
            .collect()
    }

    /// True when every value is finite.
    pub fn is_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }

    /// The channels in `range`, for every frame.
    pub fn channels(&self, range: Range<usize>) -> Result<Self> {
        if range.end > self.dim || range.start >= range.end {
            return Err(MetricsError::IndexOutOfRange {
                what: "channel",
                index: range.end.max(range.start),
                len: self.dim,
            });
        }
        let mut data = Vec::with_capacity(self.frames * range.len());
        for row in self.rows() {
            data.extend_from_slice(&row[range.clone()]);
        }
        Self::new(data, self.frames, range.len())
    }

    /// Drops the last `n` channels: with `n = 6` this is the benchmark's evaluation slice
    /// (the root x-velocity, root height, root z-velocity and 3 zero pads are not compared).
    pub fn without_last_channels(&self, n: usize) -> Result<Self> {
        if n >= self.dim {
            return Err(MetricsError::Empty {
                what: "features after dropping channels",
            });
        }
        self.channels(0..self.dim - n)
    }

    /// The frames in `range`.
    pub fn frame_range(&self, range: Range<usize>) -> Result<Self> {
        if range.end > self.frames || range.start >= range.end {
            return Err(MetricsError::OffsetOutOfRange {
                offset: range.start,
                window: range.end.saturating_sub(range.start),
                frames: self.frames,
            });
        }
        Self::new(
            self.data[range.start * self.dim..range.end * self.dim].to_vec(),
            range.len(),
            self.dim,
        )
    }

    /// The motion played backwards.
    pub fn reversed(&self) -> Self {
        let mut data = Vec::with_capacity(self.data.len());
        for row in self.data.chunks_exact(self.dim).rev() {
            data.extend_from_slice(row);
        }
        Self {
            data,
            frames: self.frames,
            dim: self.dim,
        }
    }

    /// The motions one after the other in time; all must have the same `dim`.
    pub fn concat(parts: &[&Features]) -> Result<Self> {
        let first = parts.first().ok_or(MetricsError::Empty {
            what: "concat parts",
        })?;
        let mut data = Vec::new();
        let mut frames = 0;
        for part in parts {
            if part.dim != first.dim {
                return Err(MetricsError::DimMismatch {
                    what: "concat",
                    expected: first.dim,
                    found: part.dim,
                });
            }
            data.extend_from_slice(&part.data);
            frames += part.frames;
        }
        Self::new(data, frames, first.dim)
    }

    /// The per-channel mean over frames, as one frame.
    pub fn mean_frame(&self) -> Vec<f64> {
        let mut mean = vec![0.0f64; self.dim];
        for row in self.rows() {
            for (m, &v) in mean.iter_mut().zip(row) {
                *m += f64::from(v);
            }
        }
        let n = self.frames as f64;
        mean.iter_mut().for_each(|m| *m /= n);
        mean
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_errors_and_accessors() {
        assert!(matches!(
            Features::new(vec![0.0; 5], 2, 3),
            Err(MetricsError::LengthMismatch {
                expected: 6,
                found: 5,
                ..
            })
        ));
        assert!(matches!(
            Features::new(vec![], 0, 3),
            Err(MetricsError::Empty { .. })
        ));
        let f = Features::from_fn(4, 3, |t, c| (10 * t + c) as f32).unwrap();
        assert_eq!((f.frames(), f.dim()), (4, 3));
        assert_eq!(f.row(2), &[20.0, 21.0, 22.0]);
        assert_eq!(f.get(3, 1), 31.0);
        assert_eq!(f.channel(2), vec![2.0, 12.0, 22.0, 32.0]);
        let r = f.reversed();
        assert_eq!(r.row(0), f.row(3));
        let s = f.without_last_channels(1).unwrap();
        assert_eq!(s.row(1), &[10.0, 11.0]);
        assert!(f.without_last_channels(3).is_err());
        let c = Features::concat(&[&f, &f.frame_range(1..3).unwrap()]).unwrap();
        assert_eq!(c.frames(), 6);
        assert_eq!(c.row(5), f.row(2));
        assert_eq!(f.mean_frame(), vec![15.0, 16.0, 17.0]);
        let bad = Features::from_rows(&[vec![1.0f32, 2.0], vec![3.0]]);
        assert!(matches!(
            bad,
            Err(MetricsError::DimMismatch {
                expected: 2,
                found: 1,
                ..
            })
        ));
    }
}
