//! The one bench entry point: `cargo bench --bench main [-- FILTER]`. Each group lives in
//! `benchmarks/<name>.rs`.

mod benchmarks;

criterion::criterion_main!(
    benchmarks::unet_step::group,
    benchmarks::conv_k3::group,
    benchmarks::metrics::group,
    benchmarks::stream::group
);
