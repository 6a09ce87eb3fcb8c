//! The embedding API's cost per generated second of motion: a [`MotionStream`] at its default
//! options (120-frame chunks, 32-frame inpainted overlap, DDIM 50 steps) on a fast-preset-sized
//! network (width 128) for the shipped CMU walk's skeleton, and one-shot generation of 10 s
//! (300 frames at 30 fps) for comparison. The weights are untrained: the cost does not depend on
//! them.
//!
//! The reported time is per second of motion: each measured chunk's time is divided by the
//! seconds of motion it hands out (`iter_custom`), so "time" reads as "seconds of compute per
//! second of motion" (below 1.0 s is faster than real time).

use criterion::{Criterion, criterion_group};
use sinmdm::model::device::{DeviceKind, device};
use sinmdm::model::train::{TrainConfig, Trainer};
use sinmdm::{
    GenerateOptions, Generator, MotionStream, PrepareOptions, StreamOptions, prepare_bvh,
};
use std::path::Path;
use std::time::{Duration, Instant};

fn walk_generator() -> Generator {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/cmu_12_01_walk.bvh");
    let data = prepare_bvh(&path, &PrepareOptions::default()).expect("the shipped clip encodes");
    let dev = device(DeviceKind::Flex).expect("the flex backend is compiled in");
    let config = TrainConfig::fast(data.features.channels());
    let trainer = Trainer::new(config, data.source(None), &dev).expect("valid recipe");
    Generator::from_parts(
        trainer.model_file(),
        trainer.inference_model(),
        &dev,
        Path::new("<bench>"),
    )
    .expect("consistent model")
}

fn stream(c: &mut Criterion) {
    let generator = walk_generator();
    let fps = generator.fps();
    let mut g = c.benchmark_group("stream/cmu_walk_fast_width");
    g.sample_size(10).measurement_time(Duration::from_secs(30));

    let mut stream = MotionStream::new(&generator, StreamOptions::default()).expect("stream");
    // The first chunk has no overlap to inpaint; measure the steady state.
    stream.next_chunk().expect("chunk");
    let seconds_per_chunk = stream.frames_per_chunk() as f64 / fps;
    g.bench_function("per_generated_second_ddim50", |b| {
        b.iter_custom(|iters| {
            let start = Instant::now();
            for _ in 0..iters {
                std::hint::black_box(stream.next_chunk().expect("chunk"));
            }
            start.elapsed().div_f64(seconds_per_chunk)
        })
    });

    let frames = (10.0 * fps).round() as usize;
    let opts = GenerateOptions::new(frames, 1, 7);
    g.bench_function("generate_10s_ddim50_per_second", |b| {
        b.iter_custom(|iters| {
            let start = Instant::now();
            for _ in 0..iters {
                std::hint::black_box(generator.generate(&opts).expect("generate"));
            }
            start.elapsed().div_f64(frames as f64 / fps)
        })
    });
    g.finish();
}

criterion_group!(group, stream);
