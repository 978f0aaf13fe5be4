//! mvtap in the browser: the library compiled to `wasm32-unknown-unknown`
//! (no threads, memory maps or files) behind plain `extern "C"` exports,
//! and `web/js/mvtap.js`, the ES module a page imports (`init`,
//! `Tracker.fromBytes`, `Tracker.klt`, `tracker.track`, `tracker.free`).
//!
//! * [`api`]: safe Rust over the library — every size and option checked
//!   before the library is called, every failure a message;
//! * `exports`: the wasm boundary — a handle table of arrays, trackers and
//!   results, a progress import and a panic hook.
//!
//! wasm32-unknown-unknown aborts on panic (no `catch_unwind`), so nothing
//! here relies on unwinding: inputs are checked first and library errors
//! come back as messages. Should a panic happen all the same, the hook
//! hands its message to `mvtap.js`, which throws it as an `Error`.

// `unsafe` only at the wasm boundary (`#[no_mangle]` exports, the host
// imports), never in the safe layer over the library.
#![deny(unsafe_code)]

pub mod api;
#[allow(unsafe_code)]
mod exports;
