//! Accuracy of the vector transcendentals against f64 references at every
//! SIMD level; prints the measured maxima (`--nocapture`).
//!
//! Where GELU's output is small (x < -2) both forms evaluate e^(c x^2) or
//! e^(c x^3), and the f32 argument alone carries |arg| * 2^-24 relative
//! error, so accuracy is stated in ulp on [-2, 12], relatively on [-5, -2]
//! and absolutely further left.

use crate::activation::{activate, activate_scalar, Activation};
use crate::simd::{available, dispatch, map_in_place, with_level, Isa, Lanewise, SimdOp};

/// Distance in units in the last place of the f32 result.
fn ulps(a: f32, b: f32) -> u32 {
    if a == b {
        return 0;
    }
    let (x, y) = (a.to_bits() as i64, b.to_bits() as i64);
    let key = |v: i64| if v < 0x8000_0000 { v } else { 0x8000_0000 - v };
    (key(x) - key(y)).unsigned_abs() as u32
}

fn grid(lo: f32, hi: f32, n: usize) -> Vec<f32> {
    (0..=n)
        .map(|i| lo + (hi - lo) * i as f32 / n as f32)
        .collect()
}

fn run(act: Activation, xs: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let mut a = xs.to_vec();
    let mut b = xs.to_vec();
    activate(&mut a, act);
    activate_scalar(&mut b, act);
    (a, b)
}

#[test]
fn gelu_accuracy() {
    for level in available() {
        with_level(level, || {
            for act in [Activation::GeluTanh, Activation::GeluErf] {
                let (a, b) = run(act, &grid(-2.0, 12.0, 200_000));
                let ulp = a
                    .iter()
                    .zip(&b)
                    .map(|(p, q)| ulps(*p, *q))
                    .max()
                    .unwrap_or(0);
                let (a, b) = run(act, &grid(-5.0, -2.0, 50_000));
                let rel = a
                    .iter()
                    .zip(&b)
                    .map(|(p, q)| ((p - q) / q).abs())
                    .fold(0f32, f32::max);
                let (a, b) = run(act, &grid(-30.0, -5.0, 20_000));
                let abs = a
                    .iter()
                    .zip(&b)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0f32, f32::max);
                println!(
                    "{}: {act:?} {ulp} ulp on [-2, 12], relative {rel:.1e} on [-5, -2], absolute {abs:.1e} below -5",
                    level.name()
                );
                assert!(ulp <= 8, "{act:?} at {level:?}: {ulp} ulp");
                assert!(rel <= 1e-5, "{act:?} at {level:?}: relative {rel}");
                assert!(abs <= 1e-10, "{act:?} at {level:?}: absolute {abs}");
            }
        });
    }
}

#[derive(Clone, Copy)]
struct ExpFn;

impl Lanewise for ExpFn {
    #[inline(always)]
    fn apply<S: Isa>(self, s: S, v: S::F) -> S::F {
        super::exp(s, v)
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

#[test]
fn exp_accuracy() {
    for level in available() {
        with_level(level, || {
            let n = 200_000;
            let mut e: Vec<f32> = (0..=n)
                .map(|i| -87.0 + (88.0 - -87.0) * i as f32 / n as f32)
                .collect();
            let want: Vec<f32> = e.iter().map(|&v| (v as f64).exp() as f32).collect();
            dispatch(Exp(&mut e));
            let worst = e
                .iter()
                .zip(&want)
                .map(|(p, q)| ulps(*p, *q))
                .max()
                .unwrap_or(0);
            println!("{}: exp {worst} ulp on [-87, 88]", level.name());
            assert!(worst <= 2, "exp at {level:?}: {worst} ulp");
            let mut tiny = vec![-88.0f32, -100.0, -1e30, f32::NEG_INFINITY];
            dispatch(Exp(&mut tiny));
            assert!(
                tiny.iter().all(|&v| v == 0.0),
                "subnormal results flush to 0"
            );
        });
    }
}
