//! The one bench entry point: `cargo bench --bench main [-- FILTER]`. Each group lives in
//! `benchmarks/<name>.rs`.

mod benchmarks;

// criterion_main!, with the allocator set as the `sinmdm` binary sets it (allocator.rs), so
// the benches time what users run.
fn main() {
    sinmdm::model::allocator::keep_freed_memory();
    benchmarks::unet_step::group();
    benchmarks::conv_k3::group();
    benchmarks::metrics::group();
    benchmarks::stream::group();
    criterion::Criterion::default()
        .configure_from_args()
        .final_summary();
}
