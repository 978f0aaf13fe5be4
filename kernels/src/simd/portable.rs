//! The portable [`Isa`]: `wide::f32x8`, whose backend is chosen at compile
//! time (SSE2 on a baseline x86_64 build, simd128 on wasm32 with
//! `-C target-feature=+simd128`, scalar elsewhere).

use wide::{f32x8, i32x8};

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

// SAFETY: `Portable` uses only `wide` (baseline features of the build), so
// every CPU the build runs on supports it; `f32x8` is exactly 8 f32 and
// `loadu`/`storeu` move exactly 8.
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
    #[inline(always)]
    fn fma(self, a: f32x8, b: f32x8, c: f32x8) -> f32x8 {
        a.mul_add(b, c)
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
    #[inline(always)]
    fn pow2i(self, n: f32x8) -> f32x8 {
        let e: i32x8 = (n.round_int() + i32x8::splat(127)) << 23;
        bytemuck::cast(e)
    }
    #[inline(always)]
    fn select_lt(self, a: f32x8, b: f32x8, x: f32x8, y: f32x8) -> f32x8 {
        a.simd_lt(b).bitselect(x, y)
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
