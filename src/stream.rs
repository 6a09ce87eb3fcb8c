//! Endless motion for game loops: a [`MotionStream`] samples the model chunk by chunk and hands
//! out frames of local joint rotations and root positions, with no file I/O once its
//! [`Generator`] is loaded.
//!
//! Seams: every chunk after the first is inpainted against the end of the previous one. Chunk
//! k samples `chunk_frames` frames; its first `overlap` frames are the last `overlap` feature
//! frames of chunk k−1, kept with a soft mask K (hook A, MODEL.md §3): K = 1 on the first
//! `overlap − ramp` frames, then a half-cosine down to 0 at frame `overlap`, 0 after. Long
//! ramps blend best (the cross-fade's acceleration falls with the square of its length), so
//! the default holds only 2 frames exactly and ramps over the remaining 30.
//! Of each chunk only the first `stride = chunk_frames − overlap` frames are handed out; the
//! held-back tail is what the next chunk starts from. The first frames of chunk k therefore
//! *are* the frames that would have followed in chunk k−1 (K = 1 returns the reference exactly),
//! and the new motion takes over inside the ramp, where the network blends it in.
//!
//! Root path: features carry ground velocity, so each decoded chunk starts at the model's begin
//! point; chunk k is shifted on the ground plane so that its frame 0 lands where chunk k−1's
//! frame `stride` was (the frame it replaces). Heading and height are absolute in the features
//! and continue by themselves.
//!
//! Conventions: metres, Y-up, right-handed (glTF/Bevy-style); rotations are local (relative to
//! the parent joint) unit quaternions in skeleton order; frames are at [`MotionStream::fps`].
//! Chunk k is sampled with seed `seed + k`, so a stream is reproducible from its options.

use crate::pipeline::{Error, Generator, Result};
use glam::{DQuat, DVec3, Quat, Vec3};
use sinmdm_model::features::Features as ModelFeatures;
use sinmdm_model::sampler::{KeepMask, SampleHooks, SamplerKind};
use sinmdm_motion::{Pose, Skeleton};
use std::borrow::Borrow;
use std::collections::VecDeque;

/// How a [`MotionStream`] samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamOptions {
    /// Frames sampled per chunk (at the model frame rate).
    pub chunk_frames: usize,
    /// Frames of each chunk inpainted from the previous one (0: independent chunks, which
    /// jump at the seams — for comparison only).
    pub overlap: usize,
    /// Frames at the end of the overlap over which the keep-mask falls from 1 to 0
    /// (`ramp < overlap`; 0 is a hard mask).
    pub ramp: usize,
    /// The reverse process of every chunk.
    pub sampler: SamplerKind,
    /// Seed of chunk 0; chunk k uses `seed + k`.
    pub seed: u64,
}

impl Default for StreamOptions {
    /// 120-frame chunks (4 s at 30 fps) with a 32-frame overlap ramped over its last 30,
    /// [`SamplerKind::FAST`], seed 0.
    fn default() -> Self {
        StreamOptions {
            chunk_frames: 120,
            overlap: 32,
            ramp: 30,
            sampler: SamplerKind::FAST,
            seed: 0,
        }
    }
}

/// One frame of streamed motion.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamFrame {
    /// Local rotation of every joint (skeleton order), relative to its parent.
    pub rotations: Vec<Quat>,
    /// Root joint position, metres, Y-up (the same value as `translations[0]`).
    pub root: Vec3,
    /// Local translation of every joint (skeleton order): the root position for joint 0, the
    /// rest offset (or the animated translation, where the model has one) for the others.
    pub translations: Vec<Vec3>,
}

impl StreamFrame {
    /// The frame as an f64 [`Pose`] (for [`sinmdm_motion::fk`] and the motion crate).
    pub fn to_pose(&self) -> Pose {
        Pose {
            rotations: self.rotations.iter().map(|q| q.as_dquat()).collect(),
            translations: self.translations.iter().map(|t| t.as_dvec3()).collect(),
        }
    }
}

/// The soft keep-mask weights per frame of a chunk: 1 on `[0, overlap − ramp)`, a half-cosine
/// to 0 at `overlap`, 0 after (see the module header).
pub fn keep_weights(chunk_frames: usize, overlap: usize, ramp: usize) -> Vec<f32> {
    let ramp = ramp.min(overlap.saturating_sub(1));
    let hard = overlap - ramp;
    (0..chunk_frames)
        .map(|f| {
            if f < hard {
                1.0
            } else if f < overlap {
                let x = (f - hard + 1) as f64 / (ramp + 1) as f64;
                (0.5 * (1.0 + (std::f64::consts::PI * x).cos())) as f32
            } else {
                0.0
            }
        })
        .collect()
}

/// An endless motion, chunk by chunk. `G` is the [`Generator`] or a reference to it
/// (`MotionStream<&Generator>`, `MotionStream<Arc<Generator>>`, …).
pub struct MotionStream<G: Borrow<Generator>> {
    generator: G,
    opts: StreamOptions,
    /// The keep-mask `[C, chunk_frames]` (the same for every chunk after the first).
    mask: Option<ModelFeatures>,
    /// The last `overlap` feature frames of the previous chunk `[C, overlap]`.
    tail: Option<ModelFeatures>,
    /// Where the next chunk's frame 0 goes on the ground (x, z; y unused).
    anchor: Option<DVec3>,
    ready: VecDeque<StreamFrame>,
    chunks: u64,
    emitted: u64,
}

impl<G: Borrow<Generator>> MotionStream<G> {
    /// A stream from a loaded generator. Nothing is sampled until the first frame is asked for.
    pub fn new(generator: G, opts: StreamOptions) -> Result<Self> {
        if opts.chunk_frames == 0 || opts.overlap >= opts.chunk_frames {
            return Err(Error::Invalid(format!(
                "a stream needs 0 ≤ overlap < chunk frames, found overlap {} with {} frames per chunk",
                opts.overlap, opts.chunk_frames
            )));
        }
        if opts.overlap > 0 && opts.ramp >= opts.overlap {
            return Err(Error::Invalid(format!(
                "the keep-mask ramp ({} frames) must be shorter than the overlap ({})",
                opts.ramp, opts.overlap
            )));
        }
        let c = generator.borrow().meta().representation.channels();
        let mask = if opts.overlap > 0 {
            let w = keep_weights(opts.chunk_frames, opts.overlap, opts.ramp);
            let data: Vec<f32> = (0..c).flat_map(|_| w.iter().copied()).collect();
            Some(ModelFeatures::new(c, opts.chunk_frames, data)?)
        } else {
            None
        };
        Ok(MotionStream {
            generator,
            opts,
            mask,
            tail: None,
            anchor: None,
            ready: VecDeque::new(),
            chunks: 0,
            emitted: 0,
        })
    }

    /// The generator.
    pub fn generator(&self) -> &Generator {
        self.generator.borrow()
    }

    /// The options.
    pub fn options(&self) -> &StreamOptions {
        &self.opts
    }

    /// Frames per second of the stream (the model's).
    pub fn fps(&self) -> f64 {
        self.generator().fps()
    }

    /// The skeleton the frames animate (metres, Y-up; names and hierarchy of the source clip).
    pub fn skeleton(&self) -> &Skeleton {
        &self.generator().meta().representation.skeleton
    }

    /// New frames each chunk contributes: `chunk_frames − overlap`.
    pub fn frames_per_chunk(&self) -> usize {
        self.opts.chunk_frames - self.opts.overlap
    }

    /// Chunks sampled so far.
    pub fn chunks_sampled(&self) -> u64 {
        self.chunks
    }

    /// Frames handed out so far.
    pub fn frames_emitted(&self) -> u64 {
        self.emitted
    }

    /// Samples one chunk and queues its [`MotionStream::frames_per_chunk`] new frames.
    fn sample_chunk(&mut self) -> Result<()> {
        let gen_ref: &Generator = self.generator.borrow();
        let (frames, overlap) = (self.opts.chunk_frames, self.opts.overlap);
        let c = gen_ref.meta().representation.channels();
        let keep = match (&self.tail, &self.mask) {
            (Some(tail), Some(mask)) => {
                let mut reference = vec![0f32; c * frames];
                for ch in 0..c {
                    reference[ch * frames..ch * frames + overlap].copy_from_slice(tail.channel(ch));
                }
                Some(KeepMask::new(
                    mask.clone(),
                    ModelFeatures::new(c, frames, reference)?,
                )?)
            }
            _ => None,
        };
        let opts = crate::GenerateOptions {
            frames,
            count: 1,
            seed: self.opts.seed.wrapping_add(self.chunks),
            sampler: self.opts.sampler,
            hooks: SampleHooks {
                keep,
                ..SampleHooks::default()
            },
        };
        let batch = gen_ref.sample_features(&opts, &mut |_, _| {})?;
        let features = batch.item(0);
        let clip = gen_ref.decode(&features)?;
        let stride = frames - overlap;

        // Re-anchor the root on the ground plane.
        let root = |f: usize| clip.poses[f].translations[0];
        let shift = match self.anchor {
            Some(a) => DVec3::new(a.x - root(0).x, 0.0, a.z - root(0).z),
            None => DVec3::ZERO,
        };
        let next = if stride < frames {
            root(stride)
        } else if frames >= 2 {
            // No overlap: continue one step past the last frame at its velocity.
            root(frames - 1) * 2.0 - root(frames - 2)
        } else {
            root(0)
        };
        self.anchor = Some(next + shift);

        if overlap > 0 {
            let mut tail = Vec::with_capacity(c * overlap);
            for ch in 0..c {
                tail.extend_from_slice(&features.channel(ch)[stride..]);
            }
            self.tail = Some(ModelFeatures::new(c, overlap, tail)?);
        }
        for pose in &clip.poses[..stride] {
            let mut translations: Vec<Vec3> =
                pose.translations.iter().map(|t| t.as_vec3()).collect();
            translations[0] = (pose.translations[0] + shift).as_vec3();
            self.ready.push_back(StreamFrame {
                rotations: pose
                    .rotations
                    .iter()
                    .map(|q: &DQuat| q.as_quat().normalize())
                    .collect(),
                root: translations[0],
                translations,
            });
        }
        self.chunks += 1;
        Ok(())
    }

    /// The next frame; samples a new chunk when the queue is empty (the only expensive call).
    pub fn next_frame(&mut self) -> Result<StreamFrame> {
        if self.ready.is_empty() {
            self.sample_chunk()?;
        }
        let frame = self
            .ready
            .pop_front()
            .ok_or_else(|| Error::Invalid("a sampled chunk yielded no frames".into()))?;
        self.emitted += 1;
        Ok(frame)
    }

    /// The next [`MotionStream::frames_per_chunk`] frames (a chunk's worth; frames already
    /// queued by [`MotionStream::next_frame`] come first).
    pub fn next_chunk(&mut self) -> Result<Vec<StreamFrame>> {
        let n = self.frames_per_chunk();
        (0..n).map(|_| self.next_frame()).collect()
    }

    /// Frames queued and ready without sampling.
    pub fn buffered(&self) -> usize {
        self.ready.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keep_weights_hold_then_ramp_down() {
        let w = keep_weights(12, 6, 3);
        assert_eq!(&w[..3], &[1.0, 1.0, 1.0]);
        assert!(
            w[3] < 1.0 && w[3] > w[4] && w[4] > w[5] && w[5] > 0.0,
            "{w:?}"
        );
        assert!(w[6..].iter().all(|&v| v == 0.0));
        // The half-cosine is symmetric about 1/2.
        assert!((w[3] + w[5] - 1.0).abs() < 1e-6 && (w[4] - 0.5).abs() < 1e-6);
        assert_eq!(keep_weights(4, 1, 0), vec![1.0, 0.0, 0.0, 0.0]);
        assert_eq!(keep_weights(5, 3, 0), vec![1.0, 1.0, 1.0, 0.0, 0.0]);
        assert!(keep_weights(5, 0, 0).iter().all(|&v| v == 0.0));
    }
}
