//! `queries`: see `fuzz/readers.rs` (the same code the stable replay test
//! `tests/fuzz_regressions.rs` runs on every kept input).
#![no_main]

#[path = "../readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| readers::run("queries", data));
