//! Integration tests of the root package: one binary, one module per topic.

// Shared helpers: the sinmdm binary, scratch folders, clip loading, the glTF validator.
mod util;
// `sinmdm train` (interrupt, resume) and `sinmdm generate` end to end.
mod cli;
// The applications end to end: in-betweening, expansion, composition, harmonization, crowd.
mod apps;
mod render;
mod stream;
// `sinmdm eval` with feature arrays, BVH samples and a model; `sinmdm bench run --quick`.
mod bench;
mod eval;
