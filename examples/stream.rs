//! A game-loop consumer of the embedding API: endless motion from a model, pulled frame by frame
//! by a 60 Hz loop that interpolates between motion frames, the way an engine would drive a
//! skeleton.
//!
//! ```text
//! cargo run --release --example stream -- walk.model     # a model file from `sinmdm train`
//! cargo run --release --example stream                   # trains a tiny model first (seconds)
//! ```
//!
//! The loop runs on simulated time (no sleeping) for 20 s of motion and prints, once a second,
//! where the root is and how much of the frame budget sampling took. Conventions: metres, Y-up,
//! local joint rotations as glam `Quat`s in skeleton order.

use sinmdm::model::device::{DeviceKind, device};
use sinmdm::model::sampler::SamplerKind;
use sinmdm::model::train::{TrainConfig, Trainer};
use sinmdm::{Generator, MotionStream, PrepareOptions, StreamFrame, StreamOptions, prepare_bvh};
use std::path::Path;
use std::time::{Duration, Instant};

/// Render ticks per second of the pretend engine.
const TICK_HZ: f64 = 60.0;
/// Seconds of motion to play.
const SECONDS: f64 = 20.0;

/// Trains a tiny model on the shipped Quaternius walk loop, in memory.
fn tiny_model(device: &burn::prelude::Device) -> Result<Generator, Box<dyn std::error::Error>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/quaternius_human-Walk_Loop.bvh");
    let data = prepare_bvh(&path, &PrepareOptions::default())?;
    let mut config = TrainConfig::tiny(data.features.channels());
    config.steps = 300;
    eprintln!(
        "training a tiny model on {} ({} steps)…",
        path.display(),
        config.steps
    );
    let mut trainer = Trainer::new(config, data.source(None), device)?;
    for _ in 0..trainer.config().steps {
        trainer.step(&data.features)?;
    }
    Ok(Generator::from_parts(
        trainer.model_file(),
        trainer.inference_model(),
        device,
        Path::new("<memory>"),
    )?)
}

/// What an engine would do between two motion frames: slerp rotations, lerp the root.
fn blend(a: &StreamFrame, b: &StreamFrame, t: f32) -> StreamFrame {
    let translations: Vec<_> = a
        .translations
        .iter()
        .zip(&b.translations)
        .map(|(x, y)| x.lerp(*y, t))
        .collect();
    StreamFrame {
        rotations: a
            .rotations
            .iter()
            .zip(&b.rotations)
            .map(|(x, y)| x.slerp(*y, t))
            .collect(),
        root: a.root.lerp(b.root, t),
        translations,
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let device = device(DeviceKind::Flex)?;
    let generator = match std::env::args().nth(1) {
        Some(p) => Generator::load(Path::new(&p), &device)?,
        None => tiny_model(&device)?,
    };
    let opts = StreamOptions {
        sampler: SamplerKind::Ddim { steps: 20 },
        ..StreamOptions::default()
    };
    let mut stream = MotionStream::new(&generator, opts)?;
    let fps = stream.fps();
    let names: Vec<&str> = stream
        .skeleton()
        .joints()
        .iter()
        .map(|j| j.name.as_str())
        .collect();
    println!(
        "streaming {} joints at {fps} fps in chunks of {} new frames (root joint '{}')",
        names.len(),
        stream.frames_per_chunk(),
        names[0]
    );

    let mut sampling = Duration::ZERO;
    let mut pull = |stream: &mut MotionStream<&Generator>| -> Result<StreamFrame, sinmdm::Error> {
        let t = Instant::now();
        let f = stream.next_frame();
        sampling += t.elapsed();
        f
    };
    let (mut prev, mut next) = (pull(&mut stream)?, pull(&mut stream)?);
    // Motion time of `next`; `prev` is one motion frame earlier.
    let mut next_time = 1.0 / fps;
    let ticks = (SECONDS * TICK_HZ) as u64;
    for tick in 1..=ticks {
        let now = tick as f64 / TICK_HZ;
        while now > next_time {
            prev = std::mem::replace(&mut next, pull(&mut stream)?);
            next_time += 1.0 / fps;
        }
        let alpha = (1.0 - (next_time - now) * fps) as f32;
        let pose = blend(&prev, &next, alpha.clamp(0.0, 1.0));
        // An engine would now write `pose.rotations[j]` into joint j's local transform and
        // `pose.root` into the root's translation.
        if tick % TICK_HZ as u64 == 0 {
            let (axis, angle) = pose.rotations[0].to_axis_angle();
            println!(
                "t = {now:5.1} s  root ({:+.2}, {:.2}, {:+.2}) m  root turn {:5.1}° about ({:+.2}, {:+.2}, {:+.2})  chunks {}",
                pose.root.x,
                pose.root.y,
                pose.root.z,
                angle.to_degrees(),
                axis.x,
                axis.y,
                axis.z,
                stream.chunks_sampled()
            );
        }
    }
    let per_second = sampling.as_secs_f64() / SECONDS;
    println!(
        "sampling took {:.2} s for {SECONDS} s of motion: {:.3} s per second of motion ({})",
        sampling.as_secs_f64(),
        per_second,
        if per_second < 1.0 {
            "faster than real time"
        } else {
            "slower than real time"
        }
    );
    Ok(())
}
