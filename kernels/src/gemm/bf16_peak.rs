//! A short probe of this CPU's bf16 product throughput, per [`FastUnit`]:
//! the ceiling the fast mode's figures are reported against, as
//! [`crate::simd::peak`] is the exact mode's. A product and its add count
//! as two FLOPs, as in the GEMM figures.

use std::arch::asm;
use std::arch::x86_64::*;

use super::bf16::to_bf16;
use super::bf16_x86::{FastUnit, TileConfig};
use crate::simd::peak::{best_gflops, on_threads};

/// Independent `vdpbf16ps` accumulators: enough to cover its latency,
/// few enough to stay in the 32 zmm registers beside the two operands.
const DP_CHAINS: usize = 24;

/// FLOPs of one [`dpbf16_loop`] iteration: 16 lanes x 2 products each.
const DP_FLOPS: f64 = (DP_CHAINS * 16 * 2 * 2) as f64;

/// FLOPs of one [`amx_loop`] iteration: four 16x16 tiles of 32-deep dot
/// products.
const AMX_FLOPS: f64 = (4 * 16 * 16 * 32 * 2) as f64;

/// Measured bf16 GFLOP/s of `unit` with `threads` threads running the probe
/// at once (the best of five rounds of about 20 ms each).
///
/// # Panics
/// When `unit` is not [`FastUnit::available`].
pub fn peak_gflops(unit: FastUnit, threads: usize) -> f64 {
    assert!(
        unit.available(),
        "bf16 probe on {}, which this CPU lacks",
        unit.name()
    );
    match unit {
        FastUnit::Avx512Bf16 => on_threads(threads, dpbf16_gflops),
        FastUnit::Amx => on_threads(threads, amx_gflops),
    }
}

fn dpbf16_gflops() -> f64 {
    best_gflops(DP_FLOPS, |iters| {
        // SAFETY: `peak_gflops` checked that the CPU has AVX512-BF16 and
        // AVX-512F.
        std::hint::black_box(unsafe { dpbf16_loop(iters) });
    })
}

fn amx_gflops() -> f64 {
    best_gflops(AMX_FLOPS, |iters| {
        // SAFETY: `peak_gflops` checked that the CPU has AMX-BF16 and that
        // this process holds the tile permission.
        unsafe { amx_loop(iters) };
    })
}

/// `DP_CHAINS` chains of `iters` dependent `vdpbf16ps` each.
///
/// # Safety
/// The CPU has AVX512-BF16 and AVX-512F.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn dpbf16_loop(iters: u64) -> f32 {
    // Products small enough that no chain overflows or goes subnormal in
    // 2^32 steps.
    let pair = |x: f32| {
        let b = u32::from(to_bf16(x));
        let v = _mm512_set1_epi32((b << 16 | b) as i32);
        // SAFETY: a zmm of 32 bf16 has __m512bh's size and layout.
        unsafe { std::mem::transmute::<__m512i, __m512bh>(v) }
    };
    let (a, b) = (pair(0.5), pair(1e-9));
    let mut acc = [_mm512_setzero_ps(); DP_CHAINS];
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = _mm512_dpbf16_ps(*x, a, b);
        }
    }
    let sum = acc
        .iter()
        .fold(_mm512_setzero_ps(), |s, &x| _mm512_add_ps(s, x));
    _mm512_reduce_add_ps(sum)
}

/// A 64-byte aligned 16x64-byte tile's worth of bf16 operands.
#[repr(C, align(64))]
struct Tile([u16; 16 * 32]);

/// `iters` rounds of four `tdpbf16ps`, each into its own accumulator tile.
///
/// # Safety
/// The CPU has AMX-BF16 and the process holds the tile permission
/// ([`FastUnit::available`]).
unsafe fn amx_loop(iters: u64) {
    let config = TileConfig::all_16x64();
    let operands = Tile([to_bf16(1e-9); 16 * 32]);
    // SAFETY: a valid palette-1 configuration, 64-byte aligned; the four
    // operand loads read 16 rows of 64 bytes from `operands` (stride 64);
    // `tilerelease` leaves the tiles as they were found.
    unsafe {
        asm!(
            "ldtilecfg [{cfg}]",
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            "tileloadd tmm4, [{src} + {stride}*1]",
            "tileloadd tmm5, [{src} + {stride}*1]",
            "tileloadd tmm6, [{src} + {stride}*1]",
            "tileloadd tmm7, [{src} + {stride}*1]",
            "test {n}, {n}",
            "jz 3f",
            "2:",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            "dec {n}",
            "jnz 2b",
            "3:",
            "tilerelease",
            cfg = in(reg) config.0.as_ptr(),
            src = in(reg) operands.0.as_ptr(),
            stride = in(reg) 64usize,
            n = inout(reg) iters => _,
            options(nostack, readonly),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_available_unit_reads_a_positive_finite_rate() {
        for unit in [FastUnit::Avx512Bf16, FastUnit::Amx] {
            if unit.available() {
                let r = peak_gflops(unit, 1);
                assert!(r.is_finite() && r > 0.0, "{}: {r}", unit.name());
            }
        }
    }

    #[test]
    fn the_dot_product_loop_computes_its_chains() {
        if !FastUnit::Avx512Bf16.available() {
            return;
        }
        // Each step adds 2 * bf16(0.5) * bf16(1e-9) per lane.
        let step = 2.0 * 0.5 * crate::gemm::bf16::bf16_to_f32(to_bf16(1e-9)) as f64;
        // SAFETY: the unit is available.
        let got = unsafe { dpbf16_loop(100) } as f64;
        let want = step * 100.0 * (16 * DP_CHAINS) as f64;
        assert!((got - want).abs() <= 1e-4 * want, "{got} vs {want}");
    }
}
