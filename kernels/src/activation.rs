//! Element-wise activations, in place.

/// max(x, 0).
pub fn relu(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

/// GELU, exact form: x/2 * (1 + erf(x / sqrt 2)) (PyTorch `approximate="none"`).
pub fn gelu_erf(x: &mut [f32]) {
    for v in x {
        let xv = *v as f64;
        *v = (0.5 * xv * (1.0 + libm::erf(xv * std::f64::consts::FRAC_1_SQRT_2))) as f32;
    }
}

/// GELU, tanh form: x/2 * (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3))).
pub fn gelu_tanh(x: &mut [f32]) {
    const C: f32 = 0.797_884_6; // sqrt(2 / pi)
    for v in x {
        let xv = *v;
        *v = 0.5 * xv * (1.0 + (C * (xv + 0.044715 * xv * xv * xv)).tanh());
    }
}

/// Logistic sigmoid of one value.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}
