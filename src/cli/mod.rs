//! Subcommands of the `mvtap` binary. Each returns `Err(message)` with the
//! context a user needs; `main` prints it as one line and exits non-zero.

pub mod bench;
mod bench_online;
mod bench_soak;
mod bench_stream;
pub mod checkpoint;
pub mod demo;
pub mod eval;
pub mod input_cameras;
pub mod input_video;
pub mod interrupt;
pub mod lift;
pub mod manifest;
mod online;
pub mod output;
pub mod overlay;
mod progress;
pub mod quality;
pub mod synth;
pub mod track;

/// Says once on stderr when `--precision fast` has no bf16 unit to run on
/// (the run is then exact).
pub fn note_precision(precision: mvtap::Precision) {
    if precision == mvtap::Precision::Fast && mvtap::fast_unit().is_none() {
        eprintln!(
            "note: --precision fast: this CPU has no bf16 unit (AMX or AVX512-BF16) at the active SIMD level; running exact (f32)"
        );
    }
}
