//! Transcendental functions on vectors, written once over [`Isa`].
//!
//! Accuracy against f64 references (measured at every level by the unit
//! tests in `math_tests.rs`, which print the figures): `exp` 1 ulp on
//! [-87, 88], and 0 below -87.34 where the true value is subnormal;
//! `gelu_tanh` and `gelu_erf` at most 8 ulp on [-2, 12], 1e-5 relative on
//! [-5, -2] and 1e-10 absolute further left, where any f32 evaluation of
//! e^(c x^2) inherits |c x^2| ulp from its argument.

use super::Isa;

const LOG2E: f32 = std::f32::consts::LOG2_E;
// ln 2 split so that n * LN2_HI is exact for |n| <= 2^8.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// Below this, exp(x) is subnormal in f32: we return 0 (flush to zero keeps
/// later products out of the slow subnormal path).
pub const EXP_MIN: f32 = -87.336_55;
const EXP_MAX: f32 = 88.722_83;

/// e^x, lane-wise.
#[inline(always)]
pub fn exp<S: Isa>(s: S, x: S::F) -> S::F {
    let xc = s.min(s.max(x, s.splat(EXP_MIN)), s.splat(EXP_MAX));
    let n = s.round(s.mul(xc, s.splat(LOG2E)));
    let r = s.fma(n, s.splat(-LN2_HI), xc);
    let r = s.fma(n, s.splat(-LN2_LO), r);
    // Minimax polynomial for e^r - 1 - r on [-ln2/2, ln2/2] (Cephes expf).
    let mut p = s.splat(1.987_569_1e-4);
    p = s.fma(p, r, s.splat(1.398_2e-3));
    p = s.fma(p, r, s.splat(8.333_452e-3));
    p = s.fma(p, r, s.splat(4.166_579_6e-2));
    p = s.fma(p, r, s.splat(1.666_666_5e-1));
    p = s.fma(p, r, s.splat(0.5));
    let r2 = s.mul(r, r);
    let e = s.add(s.fma(p, r2, r), s.splat(1.0));
    let y = s.mul(e, s.pow2i(n));
    s.select_lt(x, s.splat(EXP_MIN), s.zero(), y)
}

/// GELU, tanh form: x/2 (1 + tanh(u)), u = sqrt(2/pi) (x + 0.044715 x^3),
/// computed as x / (1 + e^(-2u)), which is the same function without the
/// cancellation of 1 + tanh(u) for negative x.
#[inline(always)]
pub fn gelu_tanh<S: Isa>(s: S, x: S::F) -> S::F {
    const C2: f32 = -2.0 * 0.797_884_6; // -2 sqrt(2/pi)
    let x3 = s.mul(s.mul(x, x), x);
    let u = s.fma(s.splat(0.044715), x3, x);
    let e = exp(s, s.mul(s.splat(C2), u));
    s.div(x, s.add(s.splat(1.0), e))
}

/// erfc(z) for z >= 0 with relative error < 1.2e-7 (the Chebyshev fit of
/// Press et al., Numerical Recipes 6.2), lane-wise.
#[inline(always)]
pub fn erfc_nonneg<S: Isa>(s: S, z: S::F) -> S::F {
    let one = s.splat(1.0);
    let t = s.div(one, s.fma(s.splat(0.5), z, one));
    let mut p = s.splat(0.170_872_77);
    for c in [
        -0.822_152_23,
        1.488_515_9,
        -1.135_204,
        0.278_868_07,
        -0.186_288_06,
        0.096_784_18,
        0.374_091_96,
        1.000_023_7,
        -1.265_512_2,
    ] {
        p = s.fma(p, t, s.splat(c));
    }
    let arg = s.sub(p, s.mul(z, z));
    s.mul(t, exp(s, arg))
}

/// GELU, exact form: x/2 (1 + erf(x / sqrt 2)), through erfc so that
/// negative x keeps its relative accuracy: x/2 erfc(|x|/sqrt 2) for x < 0,
/// x - x/2 erfc(x/sqrt 2) otherwise.
#[inline(always)]
pub fn gelu_erf<S: Isa>(s: S, x: S::F) -> S::F {
    let z = s.mul(s.abs(x), s.splat(std::f32::consts::FRAC_1_SQRT_2));
    let half_x_erfc = s.mul(s.mul(s.splat(0.5), x), erfc_nonneg(s, z));
    s.select_lt(x, s.zero(), half_x_erfc, s.sub(x, half_x_erfc))
}

#[cfg(test)]
#[path = "math_tests.rs"]
mod tests;
