//! Numeric primitives for mvtap. Nothing here knows about the model.
//!
//! Layouts (all buffers are contiguous row-major f32):
//! - images, conv activations and feature maps: HWC (a pixel's C values
//!   contiguous), one frame at a time, so a convolution is a GEMM over
//!   pixels and a bilinear sample reads four contiguous vectors;
//! - matrices: row-major `[rows][cols]`; linear-layer weights `[out][in]` as
//!   PyTorch stores them, packed once into [`gemm::PackedB`] panels.
//!
//! SIMD goes through one dispatch point, [`simd::dispatch`] (AVX-512,
//! AVX2+FMA or portable, chosen at run time). Every SIMD kernel has a scalar
//! reference (`*_scalar`) that the tests compare against at every level the
//! CPU has. Threading goes through [`par`], which is sequential when the
//! `threads` feature is off (wasm32).

// Kernels take explicit dimensions and index by position on purpose.
#![allow(clippy::too_many_arguments, clippy::needless_range_loop)]

pub mod activation;
pub mod attention;
pub mod conv;
pub mod gemm;
pub mod lk;
pub mod norm;
pub mod par;
pub mod pool;
pub mod resize;
pub mod sample;
pub mod simd;
pub mod vec;
pub mod winograd;
