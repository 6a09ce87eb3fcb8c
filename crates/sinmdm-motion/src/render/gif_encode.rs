//! Animated GIF encoding of rendered frames with the `gif` crate: a fixed global palette built
//! from the renderer's colours and their anti-aliasing blends, frames written as the changed
//! rectangle only (unchanged pixels transparent, disposal "keep"), identical frames merged
//! into one longer delay, and delays in 1/100 s accumulated so that the average frame rate is
//! exact (frame k ends at `round(100·(k+1)·dt)` centiseconds).

use super::draw::{INKS, PAPERS, Rgb};
use crate::error::{Error, Result};
use std::collections::HashMap;

/// Palette index left transparent in delta frames.
const TRANSPARENT: u8 = 255;
/// The longest frame time a GIF shows as one frame: 65,535 centiseconds.
pub const MAX_FRAME_TIME: f64 = 655.35;
/// Blend levels between each paper and ink colour (exclusive of both ends).
const LEVELS: usize = 7;

fn invalid(message: impl Into<String>) -> Error {
    Error::Invalid {
        field: "GIF".into(),
        message: message.into(),
    }
}

/// The fixed palette: papers, inks and `LEVELS` blends of every (paper, ink) pair.
fn palette() -> Vec<Rgb> {
    let mut colors: Vec<Rgb> = Vec::new();
    let push = |c: Rgb, colors: &mut Vec<Rgb>| {
        if !colors.contains(&c) {
            colors.push(c);
        }
    };
    for c in PAPERS.iter().chain(INKS.iter()) {
        push(*c, &mut colors);
    }
    for paper in PAPERS {
        for ink in INKS {
            for k in 1..=LEVELS {
                let a = k as f64 / (LEVELS + 1) as f64;
                let mix: Rgb = std::array::from_fn(|i| {
                    (f64::from(paper[i]) * (1.0 - a) + f64::from(ink[i]) * a).round() as u8
                });
                push(mix, &mut colors);
            }
        }
    }
    colors.truncate(usize::from(TRANSPARENT));
    colors
}

/// Maps RGB pixels to the nearest palette entry, remembering each colour seen.
struct Quantizer {
    colors: Vec<Rgb>,
    cache: HashMap<Rgb, u8>,
}

impl Quantizer {
    fn new() -> Quantizer {
        Quantizer {
            colors: palette(),
            cache: HashMap::new(),
        }
    }

    fn index(&mut self, c: Rgb) -> u8 {
        if let Some(&i) = self.cache.get(&c) {
            return i;
        }
        let d = |p: &Rgb| -> i32 {
            (0..3)
                .map(|k| (i32::from(p[k]) - i32::from(c[k])).pow(2))
                .sum()
        };
        let best = self
            .colors
            .iter()
            .enumerate()
            .min_by_key(|(_, p)| d(p))
            .map_or(0, |(i, _)| i as u8);
        self.cache.insert(c, best);
        best
    }

    /// The GIF global colour table: 256 RGB triples.
    fn table(&self) -> Vec<u8> {
        let mut t: Vec<u8> = self.colors.iter().flatten().copied().collect();
        t.resize(256 * 3, 0);
        t
    }
}

/// A frame waiting for its delay to be known (identical successors extend it).
struct Pending {
    left: u16,
    top: u16,
    width: u16,
    height: u16,
    buffer: Vec<u8>,
    transparent: bool,
    delay_cs: u32,
}

/// Streams frames into an animated GIF held in memory.
pub struct GifEncoder {
    encoder: gif::Encoder<Vec<u8>>,
    quantizer: Quantizer,
    width: u16,
    height: u16,
    /// The canvas as a viewer shows it after the frames given so far (palette indices).
    shown: Option<Vec<u8>>,
    pending: Option<Pending>,
    frame_time: f64,
    frames: u64,
}

impl GifEncoder {
    /// A looping GIF of `width × height` showing a frame every `frame_time` seconds.
    pub fn new(width: u32, height: u32, frame_time: f64) -> Result<GifEncoder> {
        let (w, h) = (
            u16::try_from(width).map_err(|_| invalid(format!("width {width} exceeds 65535")))?,
            u16::try_from(height).map_err(|_| invalid(format!("height {height} exceeds 65535")))?,
        );
        if !(frame_time.is_finite() && frame_time > 0.0) {
            return Err(invalid(format!(
                "frame time {frame_time} is not a positive number"
            )));
        }
        // One GIF frame shows for at most 655.35 s; longer frames would be split into ever
        // more copies (a frame time of 1e9 s, billions).
        if frame_time > MAX_FRAME_TIME {
            return Err(invalid(format!(
                "frame time {frame_time} s is longer than a GIF frame can show ({MAX_FRAME_TIME} s)"
            )));
        }
        let quantizer = Quantizer::new();
        let mut encoder = gif::Encoder::new(Vec::new(), w, h, &quantizer.table())
            .map_err(|e| invalid(e.to_string()))?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(|e| invalid(e.to_string()))?;
        Ok(GifEncoder {
            encoder,
            quantizer,
            width: w,
            height: h,
            shown: None,
            pending: None,
            frame_time,
            frames: 0,
        })
    }

    /// The delay of frame `k` in centiseconds, accumulated: `round(100·(k+1)·dt) − round(100·k·dt)`.
    pub fn delay_cs(frame_time: f64, k: u64) -> u32 {
        let end = |k: u64| (100.0 * k as f64 * frame_time).round() as u64;
        (end(k + 1) - end(k)) as u32
    }

    /// Adds one frame of premultiplied-opaque RGBA pixels (`4·width·height` bytes).
    pub fn push(&mut self, rgba: &[u8]) -> Result<()> {
        let (w, h) = (usize::from(self.width), usize::from(self.height));
        if rgba.len() != 4 * w * h {
            return Err(invalid(format!(
                "a frame of {} bytes, expected {}",
                rgba.len(),
                4 * w * h
            )));
        }
        let indexed: Vec<u8> = rgba
            .chunks_exact(4)
            .map(|p| self.quantizer.index([p[0], p[1], p[2]]))
            .collect();
        let delay = Self::delay_cs(self.frame_time, self.frames);
        self.frames += 1;
        let Some(shown) = &mut self.shown else {
            self.pending = Some(Pending {
                left: 0,
                top: 0,
                width: self.width,
                height: self.height,
                buffer: indexed.clone(),
                transparent: false,
                delay_cs: delay,
            });
            self.shown = Some(indexed);
            return Ok(());
        };
        // The rectangle of changed pixels.
        let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
        for y in 0..h {
            let row = &indexed[y * w..(y + 1) * w];
            let old = &shown[y * w..(y + 1) * w];
            if row == old {
                continue;
            }
            let first = row.iter().zip(old).position(|(a, b)| a != b).unwrap_or(0);
            let last = w
                - 1
                - row
                    .iter()
                    .rev()
                    .zip(old.iter().rev())
                    .position(|(a, b)| a != b)
                    .unwrap_or(0);
            x0 = x0.min(first);
            x1 = x1.max(last);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if x0 > x1 {
            // Nothing changed: show the previous frame longer.
            if let Some(p) = &mut self.pending {
                p.delay_cs += delay;
            }
            return Ok(());
        }
        let (rw, rh) = (x1 - x0 + 1, y1 - y0 + 1);
        let mut buffer = Vec::with_capacity(rw * rh);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let i = y * w + x;
                buffer.push(if indexed[i] == shown[i] {
                    TRANSPARENT
                } else {
                    indexed[i]
                });
            }
        }
        *shown = indexed;
        self.flush()?;
        self.pending = Some(Pending {
            left: x0 as u16,
            top: y0 as u16,
            width: rw as u16,
            height: rh as u16,
            buffer,
            transparent: true,
            delay_cs: delay,
        });
        Ok(())
    }

    /// Writes the pending frame.
    fn flush(&mut self) -> Result<()> {
        let Some(p) = self.pending.take() else {
            return Ok(());
        };
        // GIF delays are 16-bit; a longer still is split into several frames.
        let mut left = p.delay_cs;
        let mut first = true;
        loop {
            let d = left.min(u32::from(u16::MAX));
            left -= d;
            let frame = gif::Frame {
                delay: d as u16,
                dispose: gif::DisposalMethod::Keep,
                transparent: (p.transparent || !first).then_some(TRANSPARENT),
                left: p.left,
                top: p.top,
                width: p.width,
                height: p.height,
                buffer: if first {
                    std::borrow::Cow::Borrowed(&p.buffer[..])
                } else {
                    std::borrow::Cow::Owned(vec![TRANSPARENT; p.buffer.len()])
                },
                ..gif::Frame::default()
            };
            self.encoder
                .write_frame(&frame)
                .map_err(|e| invalid(e.to_string()))?;
            first = false;
            if left == 0 {
                return Ok(());
            }
        }
    }

    /// Finishes the file and returns its bytes.
    pub fn finish(mut self) -> Result<Vec<u8>> {
        if self.shown.is_none() {
            return Err(invalid("no frames to encode"));
        }
        self.flush()?;
        self.encoder
            .into_inner()
            .map_err(|e| invalid(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_accumulate_to_the_exact_rate() {
        // 30 fps: 3.33 cs per frame → 3, 4, 3, 3, 4, 3, … summing to 100 cs per 30 frames.
        let total: u32 = (0..30).map(|k| GifEncoder::delay_cs(1.0 / 30.0, k)).sum();
        assert_eq!(total, 100);
        let d: Vec<u32> = (0..6)
            .map(|k| GifEncoder::delay_cs(1.0 / 30.0, k))
            .collect();
        assert!(d.iter().all(|&v| v == 3 || v == 4), "{d:?}");
        let total: u32 = (0..240).map(|k| GifEncoder::delay_cs(1.0 / 24.0, k)).sum();
        assert_eq!(total, 1000);
    }

    #[test]
    fn frame_times_past_one_gif_delay_are_refused() {
        assert!(GifEncoder::new(8, 8, MAX_FRAME_TIME).is_ok());
        let err = GifEncoder::new(8, 8, 1e9)
            .err()
            .expect("refused")
            .to_string();
        assert!(err.contains("655.35"), "{err}");
    }

    #[test]
    fn palette_fits_and_contains_the_pure_colours() {
        let p = palette();
        assert!(p.len() <= 255, "{}", p.len());
        for c in PAPERS.iter().chain(INKS.iter()) {
            assert!(p.contains(c));
        }
    }

    #[test]
    fn frames_round_trip_through_a_decoder() {
        let (w, h) = (8u32, 6u32);
        let frame = |x: usize| {
            let mut v = Vec::new();
            for i in 0..(w * h) as usize {
                let c = if i % w as usize == x {
                    super::super::draw::LEFT
                } else {
                    super::super::draw::BACKGROUND
                };
                v.extend([c[0], c[1], c[2], 255]);
            }
            v
        };
        let mut enc = GifEncoder::new(w, h, 0.04).unwrap();
        enc.push(&frame(1)).unwrap();
        enc.push(&frame(1)).unwrap(); // merged into the first frame's delay
        enc.push(&frame(5)).unwrap();
        let bytes = enc.finish().unwrap();
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::Indexed);
        let mut dec = opts.read_info(&bytes[..]).unwrap();
        let mut delays = vec![];
        let mut sizes = vec![];
        while let Some(f) = dec.read_next_frame().unwrap() {
            delays.push(f.delay);
            sizes.push((f.left, f.width));
        }
        assert_eq!(delays, vec![8, 4]);
        // The second frame covers only columns 1..=5, where pixels changed.
        assert_eq!(sizes, vec![(0, 8), (1, 5)]);
    }
}
