//! Row softmax and element-wise exp.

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

/// Softmax of each `cols`-wide row of `x`, in place (max-subtracted).
pub fn softmax_rows(x: &mut [f32], cols: usize) {
    if cols == 0 {
        return;
    }
    for row in x.chunks_exact_mut(cols) {
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        for v in row.iter_mut() {
            *v -= max;
        }
        exp_in_place(row);
        let inv = 1.0 / row.iter().sum::<f32>();
        for v in row.iter_mut() {
            *v *= inv;
        }
    }
}
