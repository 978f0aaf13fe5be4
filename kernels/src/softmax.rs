//! Element-wise exp (the softmax of attention is fused in `attention`).

use crate::simd::{dispatch, map_in_place, math, Isa, Lanewise, SimdOp};

#[derive(Clone, Copy)]
struct ExpFn;

impl Lanewise for ExpFn {
    #[inline(always)]
    fn apply<S: Isa>(self, s: S, v: S::F) -> S::F {
        math::exp(s, v)
    }
}

struct Exp<'a>(&'a mut [f32]);

impl SimdOp for Exp<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        map_in_place(s, self.0, ExpFn);
    }
}

/// e^x for every element, in place (0 where the result would be subnormal,
/// x < -87.34).
pub fn exp_in_place(x: &mut [f32]) {
    dispatch(Exp(x));
}
