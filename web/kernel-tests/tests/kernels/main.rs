//! The kernels' tests against their scalar references, compiled for the
//! target this crate is built for (`web/kernel-tests/run.sh`: wasm32-wasip1
//! with simd128, then with simd128 + relaxed SIMD, run in node): the files
//! of `kernels/tests/` that use no dev-dependency and no x86-only unit
//! (not `bf16.rs`, `properties.rs`, `shared.rs`), included as they are,
//! and `isa.rs`, the portable `Isa`'s methods that relaxed SIMD replaces,
//! lane by lane.

// Each test file is its own crate in `kernels/tests/` and declares its own
// `mod common` (the shared helpers): included together, they load it once
// per file, as `cargo test -p mvtap-kernels` does.
#![allow(clippy::duplicate_mod)]

#[path = "../../../../kernels/tests/against_scalar.rs"]
mod against_scalar;
#[path = "../../../../kernels/tests/common/mod.rs"]
mod common;
#[path = "../../../../kernels/tests/every_level.rs"]
mod every_level;
#[path = "../../../../kernels/tests/small_shapes.rs"]
mod small_shapes;
#[path = "../../../../kernels/tests/tile_edges.rs"]
mod tile_edges;

mod isa;
