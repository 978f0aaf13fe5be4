//! Element-wise activations, in place, SIMD through [`crate::simd`], each
//! with a scalar reference.

use crate::simd::{dispatch, map_in_place, math, Isa, Lanewise, SimdOp};

/// Which activation a kernel applies (also used by GEMM epilogues).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// Identity.
    None,
    /// max(x, 0).
    Relu,
    /// GELU, exact (erf) form.
    GeluErf,
    /// GELU, tanh form.
    GeluTanh,
}

impl Lanewise for Activation {
    #[inline(always)]
    fn apply<S: Isa>(self, s: S, v: S::F) -> S::F {
        match self {
            Activation::None => v,
            Activation::Relu => s.max(v, s.zero()),
            Activation::GeluErf => math::gelu_erf(s, v),
            Activation::GeluTanh => math::gelu_tanh(s, v),
        }
    }
}

impl Activation {
    /// Scalar reference (f64 arithmetic where a transcendental is involved).
    pub fn apply_scalar(self, v: f32) -> f32 {
        match self {
            Activation::None => v,
            Activation::Relu => v.max(0.0),
            // Both GELUs in forms free of the cancellation of 1 + erf / 1 + tanh
            // for negative x (the same functions, f64).
            Activation::GeluErf => {
                let x = v as f64;
                (0.5 * x * libm::erfc(-x * std::f64::consts::FRAC_1_SQRT_2)) as f32
            }
            Activation::GeluTanh => {
                let x = v as f64;
                let u = 0.797_884_560_802_865_4 * (x + 0.044715 * x * x * x);
                (x / (1.0 + (-2.0 * u).exp())) as f32
            }
        }
    }
}

struct Apply<'a>(&'a mut [f32], Activation);

impl SimdOp for Apply<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let act = self.1;
        map_in_place(s, self.0, act);
    }
}

/// Applies `act` to every element of `x`.
pub fn activate(x: &mut [f32], act: Activation) {
    if act != Activation::None {
        dispatch(Apply(x, act));
    }
}

/// Scalar reference for [`activate`].
pub fn activate_scalar(x: &mut [f32], act: Activation) {
    for v in x {
        *v = act.apply_scalar(*v);
    }
}

/// GELU, exact form: x/2 * (1 + erf(x / sqrt 2)) (PyTorch `approximate="none"`).
pub fn gelu_erf(x: &mut [f32]) {
    activate(x, Activation::GeluErf);
}

/// GELU, tanh form: x/2 * (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3))).
pub fn gelu_tanh(x: &mut [f32]) {
    activate(x, Activation::GeluTanh);
}

/// Logistic sigmoid of one value.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}
