//! Matrix products.
//!
//! - [`gemm`]: the model's GEMM. `out[m][n] = act(A[m][k] B[k][n] + bias[n])`
//!   (+ the old `out` when accumulating), with B pre-packed once
//!   ([`PackedB`]: weights at load) and A packed on the fly from any
//!   [`ASource`] (a row-major matrix, or an implicit im2col). Register-tiled
//!   microkernels generic over the ISA ([`crate::simd`]), rows split across
//!   threads in fixed blocks, so the result is bit-identical for any thread
//!   count.
//!   [`Precision::Fast`] runs the same product with bf16 operands and f32
//!   accumulation on the CPU's matrix units ([`fast_unit`]), and exactly
//!   where it has none.
//! - [`linear_scalar`], [`bf16::gemm_bf16_scalar`]: naive f64 references for
//!   tests.

pub mod bf16;
#[cfg(target_arch = "x86_64")]
mod bf16_peak;
#[cfg(target_arch = "x86_64")]
mod bf16_x86;
mod micro;
mod packed;
mod shared;

pub use micro::{gemm, gemm_seq, ASource, Epilogue, RowMajor, MC, MR};
// For `crate::consts` (the tests' sizes).
#[cfg(target_arch = "x86_64")]
pub(crate) use bf16_x86::BLOCK_ROWS as BF16_BLOCK_ROWS;
#[cfg(target_arch = "x86_64")]
pub(crate) use bf16_x86::{first_lanes, round_slice_avx512};
pub(crate) use micro::{KC, NC};
pub use packed::{PackedB, PANEL};
pub use shared::{ByteOwner, LayoutError, SharedBytes};

/// Version of the packed layouts ([`PackedB`]'s [`PANEL`]-column f32 panels,
/// [`bf16::PackedBf16`]'s tiles, the Winograd filters' order): a prepacked
/// weight file records it, and one with another version is refused. Bump it
/// whenever any of those layouts changes.
pub const LAYOUT_VERSION: u32 = 1;

#[cfg(target_arch = "x86_64")]
pub use bf16_x86::FastUnit;

/// The bf16 units of a CPU without any (every target but x86_64).
#[cfg(not(target_arch = "x86_64"))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FastUnit {}

#[cfg(not(target_arch = "x86_64"))]
impl FastUnit {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {}
    }
    /// Never: there are none.
    pub fn available(self) -> bool {
        match self {}
    }
}

/// How a GEMM multiplies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum Precision {
    /// f32 operands, f32 accumulation: the reference arithmetic.
    #[default]
    Exact,
    /// Operands rounded to bf16 (nearest even), f32 accumulation, on bf16
    /// matrix units ([`fast_unit`]); the same as [`Precision::Exact`] on a
    /// CPU without them.
    Fast,
}

impl Precision {
    /// Lower-case name (`exact`, `fast`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::Exact => "exact",
            Precision::Fast => "fast",
        }
    }
}

impl std::str::FromStr for Precision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "exact" => Ok(Precision::Exact),
            "fast" => Ok(Precision::Fast),
            _ => Err(format!("precision `{s}` is not exact or fast")),
        }
    }
}

/// The bf16 unit [`Precision::Fast`] runs on here: AMX where the CPU has
/// it, else AVX512-BF16; `None` when this CPU (or the dispatch level chosen
/// with `MVTAP_SIMD`, which must be `avx512`) has neither, and the fast mode
/// computes exactly.
pub fn fast_unit_kind() -> Option<FastUnit> {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::active() == crate::simd::Level::Avx512 {
        return [FastUnit::Amx, FastUnit::Avx512Bf16]
            .into_iter()
            .find(|u| u.available());
    }
    None
}

/// [`fast_unit_kind`]'s name (`"amx"`, `"avx512bf16"`), or `None`.
pub fn fast_unit() -> Option<&'static str> {
    fast_unit_kind().map(FastUnit::name)
}

/// Measured bf16 GFLOP/s of `unit` (a product and its add are two FLOPs)
/// with `threads` threads running a short probe at once: the fast mode's
/// ceiling, as [`crate::simd::peak::peak_gflops`] is the exact mode's.
///
/// # Panics
/// When `unit` is not [`FastUnit::available`].
pub fn bf16_peak_gflops(unit: FastUnit, threads: usize) -> f64 {
    #[cfg(target_arch = "x86_64")]
    return bf16_peak::peak_gflops(unit, threads);
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = threads;
        match unit {}
    }
}

/// [`gemm`] with bf16 operands on a chosen unit (tests and benchmarks
/// compare the units; the model uses [`gemm`] with [`Precision::Fast`]).
///
/// # Panics
/// When `unit` is not [`FastUnit::available`] or the shapes disagree as
/// [`gemm`] documents.
pub fn gemm_on(
    unit: FastUnit,
    a: &impl ASource,
    b: &PackedB,
    out: &mut [f32],
    ldc: usize,
    epi: Epilogue,
) {
    if !micro::check(a, b, out, ldc, epi) {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        assert!(unit.available(), "gemm_on: this CPU has no {}", unit.name());
        if a.depth() == 0 {
            // Nothing to round: the sum is empty.
            return micro::gemm_f32(a, b, out, ldc, epi, micro::Split::Threads);
        }
        bf16_x86::gemm(unit, a, b.bf16(), out, ldc, epi, micro::Split::Threads)
    }
    #[cfg(not(target_arch = "x86_64"))]
    match unit {}
}

/// Naive linear layer, `out[m][n] = x[m][k] w[n][k]^T + bias[n]` with `w`
/// in PyTorch's `[out][in]` layout (f64 accumulation): the reference the
/// tests hold [`gemm`] against.
pub fn linear_scalar(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    out: &mut [f32],
    m: usize,
    k: usize,
    n: usize,
) {
    for i in 0..m {
        for j in 0..n {
            let mut s = bias.map_or(0.0, |b| b[j] as f64);
            for p in 0..k {
                s += x[i * k + p] as f64 * w[j * k + p] as f64;
            }
            out[i * n + j] = s as f32;
        }
    }
}
