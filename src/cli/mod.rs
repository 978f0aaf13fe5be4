//! Subcommands of the `mvtap` binary. Each returns `Err(message)` with the
//! context a user needs; `main` prints it as one line and exits non-zero.

use std::path::Path;

use mvtap::Tracker;

pub mod bench;
pub mod checkpoint;
pub mod demo;
pub mod eval;
pub mod lift;
mod progress;
pub mod quality;
pub mod synth;
pub mod track;

/// Says once on stderr when `--precision fast` has no bf16 unit to run on
/// (the run is then exact).
pub fn note_precision(precision: mvtap::Precision) {
    if precision == mvtap::Precision::Fast && mvtap::fast_unit().is_none() {
        eprintln!(
            "note: --precision fast: this CPU has no bf16 matrix unit (AMX) at the active SIMD level; running exact (f32)"
        );
    }
}

/// Loads a tracker from a weights file, with the file named in errors.
pub fn load_tracker(path: &Path) -> Result<Tracker, String> {
    Tracker::from_file(path).map_err(|e| format!("loading weights {}: {e}", path.display()))
}
