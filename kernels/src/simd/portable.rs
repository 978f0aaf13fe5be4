//! The portable [`Isa`]: `wide::f32x8`, whose backend is chosen at compile
//! time (SSE2 on a baseline x86_64 build, simd128 on wasm32 with
//! `-C target-feature=+simd128`, scalar elsewhere).
//!
//! A wasm32 build that also enables `relaxed-simd` (`web/build.sh`'s second
//! module) takes relaxed instructions for `fma` (`f32x4.relaxed_madd`:
//! one fused instruction where the host has FMA, instead of a multiply and
//! an add), `pow2i` (`i32x4.relaxed_trunc_f32x4`: one conversion instead of
//! the saturating sequence; the inputs are integers in range, where both
//! agree) and `select_lt` (`i32x4.relaxed_laneselect`, exact for comparison
//! masks). Min and max keep `f32x4.pmin`/`pmax`: already one instruction,
//! and defined for NaN and signed zeros where the relaxed ones are not.

use wide::f32x8;
#[cfg(not(all(target_arch = "wasm32", target_feature = "relaxed-simd")))]
use wide::i32x8;

use super::{Isa, Level};

/// Always available.
#[derive(Clone, Copy, Debug, Default)]
pub struct Portable(());

impl Portable {
    /// The token (every CPU has it).
    pub fn new() -> Self {
        Self(())
    }
}

// SAFETY: `Portable` uses only `wide` and, in a relaxed-simd wasm build,
// the wasm32 intrinsics of the features that build enables: baseline
// features of the build (a wasm module using an instruction its host lacks
// does not validate, so it never runs), so every CPU the build runs on
// supports them; `f32x8` is exactly 8 f32 and `loadu`/`storeu` move
// exactly 8.
unsafe impl Isa for Portable {
    type F = f32x8;
    const LANES: usize = 8;
    const LEVEL: Level = Level::Portable;

    #[inline(always)]
    fn splat(self, v: f32) -> f32x8 {
        f32x8::splat(v)
    }
    #[inline(always)]
    unsafe fn loadu(self, p: *const f32) -> f32x8 {
        // SAFETY: the caller guarantees 8 readable f32; read_unaligned has
        // no alignment requirement.
        f32x8::from(unsafe { (p as *const [f32; 8]).read_unaligned() })
    }
    #[inline(always)]
    unsafe fn storeu(self, p: *mut f32, v: f32x8) {
        // SAFETY: the caller guarantees 8 writable f32.
        unsafe { (p as *mut [f32; 8]).write_unaligned(v.to_array()) }
    }
    #[inline(always)]
    fn add(self, a: f32x8, b: f32x8) -> f32x8 {
        a + b
    }
    #[inline(always)]
    fn sub(self, a: f32x8, b: f32x8) -> f32x8 {
        a - b
    }
    #[inline(always)]
    fn mul(self, a: f32x8, b: f32x8) -> f32x8 {
        a * b
    }
    #[inline(always)]
    fn div(self, a: f32x8, b: f32x8) -> f32x8 {
        a / b
    }
    #[cfg(not(all(target_arch = "wasm32", target_feature = "relaxed-simd")))]
    #[inline(always)]
    fn fma(self, a: f32x8, b: f32x8, c: f32x8) -> f32x8 {
        a.mul_add(b, c)
    }
    #[cfg(all(target_arch = "wasm32", target_feature = "relaxed-simd"))]
    #[inline(always)]
    fn fma(self, a: f32x8, b: f32x8, c: f32x8) -> f32x8 {
        relaxed::madd(a, b, c)
    }
    #[inline(always)]
    fn max(self, a: f32x8, b: f32x8) -> f32x8 {
        a.fast_max(b)
    }
    #[inline(always)]
    fn min(self, a: f32x8, b: f32x8) -> f32x8 {
        a.fast_min(b)
    }
    #[inline(always)]
    fn abs(self, a: f32x8) -> f32x8 {
        a.abs()
    }
    #[inline(always)]
    fn sqrt(self, a: f32x8) -> f32x8 {
        a.sqrt()
    }
    #[inline(always)]
    fn round(self, a: f32x8) -> f32x8 {
        a.round()
    }
    #[cfg(not(all(target_arch = "wasm32", target_feature = "relaxed-simd")))]
    #[inline(always)]
    fn pow2i(self, n: f32x8) -> f32x8 {
        let e: i32x8 = (n.round_int() + i32x8::splat(127)) << 23;
        bytemuck::cast(e)
    }
    #[cfg(all(target_arch = "wasm32", target_feature = "relaxed-simd"))]
    #[inline(always)]
    fn pow2i(self, n: f32x8) -> f32x8 {
        relaxed::pow2i(n)
    }
    #[cfg(not(all(target_arch = "wasm32", target_feature = "relaxed-simd")))]
    #[inline(always)]
    fn select_lt(self, a: f32x8, b: f32x8, x: f32x8, y: f32x8) -> f32x8 {
        a.simd_lt(b).bitselect(x, y)
    }
    #[cfg(all(target_arch = "wasm32", target_feature = "relaxed-simd"))]
    #[inline(always)]
    fn select_lt(self, a: f32x8, b: f32x8, x: f32x8, y: f32x8) -> f32x8 {
        relaxed::select_lt(a, b, x, y)
    }
    #[inline(always)]
    fn copysign(self, mag: f32x8, sign: f32x8) -> f32x8 {
        let s = f32x8::splat(-0.0);
        (mag & !s) | (sign & s)
    }
    #[inline(always)]
    fn reduce_add(self, a: f32x8) -> f32 {
        a.reduce_add()
    }
    #[inline(always)]
    fn reduce_max(self, a: f32x8) -> f32 {
        let v = a.to_array();
        v.iter().copied().fold(f32::NEG_INFINITY, f32::max)
    }
}

/// The relaxed-SIMD forms of [`Portable`]'s `fma`, `pow2i` and `select_lt`,
/// on the two 128-bit halves of an `f32x8` (lanes 0-3 and 4-7).
#[cfg(all(target_arch = "wasm32", target_feature = "relaxed-simd"))]
mod relaxed {
    use core::arch::wasm32::{
        f32x4_lt, f32x4_nearest, f32x4_relaxed_madd, i32x4_add, i32x4_relaxed_laneselect,
        i32x4_relaxed_trunc_f32x4, i32x4_shl, i32x4_splat, v128,
    };
    use wide::{f32x4, f32x8};

    #[inline(always)]
    fn halves(v: f32x8) -> [v128; 2] {
        let [lo, hi]: [f32x4; 2] = bytemuck::cast(v);
        [lo.into(), hi.into()]
    }

    #[inline(always)]
    fn join(lo: v128, hi: v128) -> f32x8 {
        bytemuck::cast([f32x4::from(lo), f32x4::from(hi)])
    }

    /// `a * b + c`: fused or not, as the host decides (one rounding on a
    /// CPU with FMA, two without); either is within the kernels' error
    /// bounds, and one host always gives the same.
    #[inline(always)]
    pub(super) fn madd(a: f32x8, b: f32x8, c: f32x8) -> f32x8 {
        let ([a0, a1], [b0, b1], [c0, c1]) = (halves(a), halves(b), halves(c));
        join(
            f32x4_relaxed_madd(a0, b0, c0),
            f32x4_relaxed_madd(a1, b1, c1),
        )
    }

    /// `2^n` for integer-valued `n` in [-126, 127] (the `Isa::pow2i`
    /// contract): the relaxed conversion differs from the saturating one
    /// only for NaN and values outside the i32 range.
    #[inline(always)]
    pub(super) fn pow2i(n: f32x8) -> f32x8 {
        let bits = |h: v128| {
            i32x4_shl(
                i32x4_add(
                    i32x4_relaxed_trunc_f32x4(f32x4_nearest(h)),
                    i32x4_splat(127),
                ),
                23,
            )
        };
        let [n0, n1] = halves(n);
        join(bits(n0), bits(n1))
    }

    /// `if a < b { x } else { y }` lane-wise: the mask of a comparison is
    /// all ones or all zeros in every lane, where the relaxed lane select
    /// is exact.
    #[inline(always)]
    pub(super) fn select_lt(a: f32x8, b: f32x8, x: f32x8, y: f32x8) -> f32x8 {
        let ([a0, a1], [b0, b1], [x0, x1], [y0, y1]) = (halves(a), halves(b), halves(x), halves(y));
        join(
            i32x4_relaxed_laneselect(x0, y0, f32x4_lt(a0, b0)),
            i32x4_relaxed_laneselect(x1, y1, f32x4_lt(a1, b1)),
        )
    }
}
