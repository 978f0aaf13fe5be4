//! Subcommands of the `mvtap` binary. Each returns `Err(message)` with the
//! context a user needs; `main` prints it as one line and exits non-zero.

pub mod checkpoint;
