//! Accuracy of the vector GELUs against f64 references at every SIMD level;
//! prints the measured maxima (`--nocapture`). The vector `exp` is measured
//! by the unit test in `kernels/src/simd/math.rs`.
//!
//! Where GELU's output is small (x < -2) both forms evaluate e^(c x^2) or
//! e^(c x^3), and the f32 argument alone carries |arg| * 2^-24 relative
//! error, so accuracy is stated in ulp on [-2, 12], relatively on [-5, -2]
//! and absolutely further left.

use mvtap_kernels::activation::{activate, activate_scalar, Activation};
use mvtap_kernels::simd::{available, with_level};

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
