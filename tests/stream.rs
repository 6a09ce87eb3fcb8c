//! The embedding API's endless stream: 60 s of motion from a tiny model trained in-process on
//! the shipped Quaternius walk loop, in inpainted chunks. The seams must be as smooth as the
//! rest: per-frame joint acceleration (FK positions, second difference) in the frames where a
//! new chunk takes over stays within the range of the motion's own accelerations elsewhere.
//! A control stream of independent chunks (no overlap) shows that the measure does see seams.

use sinmdm::model::device::{DeviceKind, device};
use sinmdm::model::sampler::SamplerKind;
use sinmdm::model::train::{TrainConfig, Trainer};
use sinmdm::motion::{Clip, fk};
use sinmdm::{Generator, MotionStream, PrepareOptions, StreamOptions, prepare_bvh};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The shipped clip (in the repository, not in shared/).
fn walk_loop() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/quaternius_human-Walk_Loop.bvh")
}

/// A tiny model of the walk loop, trained for `steps` steps, and the training clip as the
/// model decodes it (at the model frame rate).
fn tiny_generator(steps: usize) -> (Generator, Clip) {
    let path = walk_loop();
    let data = prepare_bvh(&path, &PrepareOptions::default()).unwrap();
    let dev = device(DeviceKind::Flex).unwrap();
    let mut config = TrainConfig::tiny(data.features.channels());
    config.steps = steps;
    let mut trainer = Trainer::new(config, data.source(None), &dev).unwrap();
    for _ in 0..steps {
        trainer.step(&data.features).unwrap();
    }
    let generator = Generator::from_parts(
        trainer.model_file(),
        trainer.inference_model(),
        &dev,
        Path::new("<memory>"),
    )
    .unwrap();
    let training = generator.decode(&data.features).unwrap();
    (generator, training)
}

/// A stream's frames as a clip.
fn clip_of(generator: &Generator, frames: &[sinmdm::StreamFrame]) -> Clip {
    Clip {
        skeleton: generator.meta().representation.skeleton.clone(),
        poses: frames.iter().map(|f| f.to_pose()).collect(),
        frame_time: 1.0 / generator.fps(),
    }
}

/// Mean joint acceleration magnitude (m/frame²) of every frame (0 at both ends).
fn accelerations(clip: &Clip) -> Vec<f64> {
    let p = fk::world_positions(clip);
    let mut acc = vec![0.0; p.len()];
    for t in 1..p.len() - 1 {
        let n = p[t].len() as f64;
        acc[t] = (0..p[t].len())
            .map(|j| (p[t + 1][j] - 2.0 * p[t][j] + p[t - 1][j]).length())
            .sum::<f64>()
            / n;
    }
    acc
}

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

/// Frames where chunk k ≥ 1 takes over: from the last frame of chunk k−1 to the end of the ramp.
fn is_seam(t: usize, stride: usize, overlap: usize) -> bool {
    let last_before = (t + 1).is_multiple_of(stride);
    let taking_over = t >= stride && t % stride <= overlap;
    last_before || taking_over
}

#[test]
fn sixty_seconds_stream_with_invisible_seams() {
    let started = Instant::now();
    let (generator, training) = tiny_generator(150);
    let trained = started.elapsed().as_secs_f64();
    let fps = generator.fps();
    let total = (60.0 * fps).round() as usize;
    let opts = StreamOptions {
        chunk_frames: 64,
        overlap: 24,
        ramp: 22,
        sampler: SamplerKind::Ddim { steps: 10 },
        seed: 3,
    };
    let mut stream = MotionStream::new(&generator, opts).unwrap();
    let mut frames = Vec::with_capacity(total);
    while frames.len() < total {
        frames.extend(stream.next_chunk().unwrap());
    }
    frames.truncate(total);
    let streamed = started.elapsed().as_secs_f64() - trained;
    let joints = generator.meta().representation.skeleton.len();
    assert!(
        frames
            .iter()
            .all(|f| f.rotations.len() == joints && f.translations.len() == joints)
    );
    assert!(
        frames
            .iter()
            .all(|f| f.root == f.translations[0] && f.root.is_finite())
    );

    let stride = stream.frames_per_chunk();
    let acc = accelerations(&clip_of(&generator, &frames));
    let own = accelerations(&training);
    let own = &own[1..own.len() - 1];
    println!(
        "training clip: {} frames, acceleration p95 {:.5} p99 {:.5} max {:.5}",
        own.len() + 2,
        percentile(own, 0.95),
        percentile(own, 0.99),
        own.iter().copied().fold(0.0, f64::max)
    );
    let interior = 1..acc.len() - 1;
    let seam: Vec<f64> = interior
        .clone()
        .filter(|&t| is_seam(t, stride, opts.overlap))
        .map(|t| acc[t])
        .collect();
    let rest: Vec<f64> = interior
        .clone()
        .filter(|&t| !is_seam(t, stride, opts.overlap))
        .map(|t| acc[t])
        .collect();
    let max_rest = rest.iter().copied().fold(0.0, f64::max);
    let max_seam = seam.iter().copied().fold(0.0, f64::max);
    let (p99_rest, p95_seam) = (percentile(&rest, 0.99), percentile(&seam, 0.95));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;

    // Control: independent chunks (no inpainting) jump at their boundaries.
    let control_opts = StreamOptions {
        overlap: 0,
        ramp: 0,
        ..opts
    };
    let mut control = MotionStream::new(&generator, control_opts).unwrap();
    let mut cframes = Vec::new();
    for _ in 0..6 {
        cframes.extend(control.next_chunk().unwrap());
    }
    let cacc = accelerations(&clip_of(&generator, &cframes));
    let cstride = control.frames_per_chunk();
    let boundary_max = (1..6)
        .flat_map(|k| [k * cstride - 1, k * cstride])
        .map(|t| cacc[t])
        .fold(0.0, f64::max);

    println!(
        "trained 150 steps in {trained:.1} s; streamed {total} frames ({:.0} s at {fps} fps, {} chunks) in {streamed:.1} s",
        total as f64 / fps,
        stream.chunks_sampled()
    );
    println!(
        "joint acceleration (m/frame²): seams mean {:.5} p95 {p95_seam:.5} max {max_seam:.5}; rest mean {:.5} p99 {p99_rest:.5} max {max_rest:.5}",
        mean(&seam),
        mean(&rest)
    );
    // Mean acceleration by position in the chunk (mm/frame²): a seam would show as a bump.
    let mut profile = vec![0.0; stride];
    let chunks = ((acc.len() - 1 - stride) / stride) as f64;
    for t in stride..acc.len() - 1 {
        profile[t % stride] += 1000.0 * acc[t] / chunks;
    }
    println!(
        "by frame in chunk (mm/frame²): {:?}",
        profile.iter().map(|v| v.round() as i64).collect::<Vec<_>>()
    );
    println!("control without overlap: boundary max {boundary_max:.5}");

    assert!(
        max_seam <= max_rest,
        "a seam frame accelerates more ({max_seam}) than any other ({max_rest})"
    );
    assert!(
        p95_seam <= p99_rest,
        "seam p95 {p95_seam} above the rest's p99 {p99_rest}"
    );
    assert!(
        mean(&seam) <= 1.5 * mean(&rest),
        "seams are rougher on average"
    );
    assert!(
        boundary_max > 2.0 * p99_rest,
        "the control's seams ({boundary_max}) should stand out"
    );
}
