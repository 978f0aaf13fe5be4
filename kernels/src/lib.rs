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

// Every `unsafe` operation sits in its own block with a `// SAFETY:` line,
// also inside `unsafe fn`s.
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]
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

/// The kernels' tile and block sizes, for tests that derive their shapes
/// from them (0, 1, X - 1, X, X + 1, 2X + 1 for each X), so a changed
/// constant moves its tests' edges along with it. Not a stable interface.
#[doc(hidden)]
pub mod consts {
    /// Rows per GEMM register tile.
    pub const MR: usize = crate::gemm::MR;
    /// Rows per GEMM task (the unit of threading).
    pub const MC: usize = crate::gemm::MC;
    /// Depth of one GEMM K block.
    pub const KC: usize = crate::gemm::KC;
    /// Columns per packed B panel.
    pub const PANEL: usize = crate::gemm::PANEL;
    /// Columns per GEMM column group (whole panels run through every K
    /// block before the next group).
    pub const NC: usize = crate::gemm::NC;
    /// Columns per bf16 panel.
    pub const BF16_PANEL: usize = crate::gemm::bf16::BF16_PANEL;
    /// Depth per bf16 block.
    pub const BF16_DEPTH: usize = crate::gemm::bf16::BF16_DEPTH;
    /// Rows per bf16 register block (the x86_64 bf16 units).
    #[cfg(target_arch = "x86_64")]
    pub const BF16_BLOCK_ROWS: usize = crate::gemm::BF16_BLOCK_ROWS;
    /// Tiles per Winograd group (transformed and multiplied together).
    pub const WINOGRAD_GROUP: usize = crate::winograd::TILES;
    /// Tiles per Winograd group in the fast mode (the bf16 row block).
    pub const WINOGRAD_FAST_GROUP: usize = crate::winograd::FAST_TILES;
    /// Queries per attention register block.
    pub const ATTENTION_QUERY_BLOCK: usize = crate::attention::QUERY_BLOCK;
    /// Key (and channel) vectors per attention strip, at most.
    pub const ATTENTION_STRIP: usize = crate::attention::MAX_STRIP;
    /// The most keys attention runs by per-key dot products.
    pub const ATTENTION_FEW_KEYS: usize = crate::attention::FEW_KEYS;
    /// The most lanes of any SIMD level (AVX-512: 16 f32).
    pub const MAX_LANES: usize = crate::simd::MAX_LANES;

    /// The sizes around a tile or block size `x`: 0, 1, x - 1, x, x + 1 and
    /// 2x + 1 (sorted, without repeats).
    pub fn edges(x: usize) -> Vec<usize> {
        let mut v = vec![0, 1, x.saturating_sub(1), x, x + 1, 2 * x + 1];
        v.sort_unstable();
        v.dedup();
        v
    }
}
