//! Subcommands of the `mvtap` binary. Each returns `Err(message)` with the
//! context a user needs; `main` prints it as one line and exits non-zero.

pub mod bench;
pub mod checkpoint;
pub mod demo;
pub mod eval;
pub mod lift;
mod progress;
pub mod quality;
pub mod synth;
pub mod track;
