//! Nothing here: the crate is its tests (`tests/kernels.rs`, run by
//! `web/kernel-tests/run.sh` under wasm32-wasip1 in node).
