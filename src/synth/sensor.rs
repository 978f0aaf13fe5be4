//! What the camera does to the rendered light: a per-camera response
//! ([`SynthParams::camera_response`](super::SynthParams): gain, white
//! balance, vignetting, tone curve, per-frame exposure) and sensor noise
//! ([`SynthParams::noise`](super::SynthParams)).

use super::rng::Rng;

/// One camera's colour response at strength `s` (1: a cheap rig whose
/// cameras were never matched; 0: the identity).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CameraResponse {
    /// Gain per colour channel (overall gain times white balance).
    gain: [f64; 3],
    /// Brightness lost at the image corners (`1 - vignetting * r^2`, `r`
    /// the distance from the centre over the half diagonal).
    vignetting: f64,
    /// Exponent of the tone curve `255 (x / 255)^gamma`.
    gamma: f64,
    /// Largest relative change of the exposure from frame to frame.
    exposure_jitter: f64,
}

impl CameraResponse {
    /// A random response of strength `s` in [0, 1].
    pub fn random(s: f64, rng: &mut Rng) -> Self {
        let gain = 1.0 + 0.25 * s * rng.range(-1.0, 1.0);
        let white: [f64; 3] = std::array::from_fn(|_| 1.0 + 0.1 * s * rng.range(-1.0, 1.0));
        Self {
            gain: white.map(|w| gain * w),
            vignetting: 0.4 * s * rng.range(0.5, 1.0),
            gamma: 1.0 + 0.2 * s * rng.range(-1.0, 1.0),
            exposure_jitter: 0.06 * s,
        }
    }

    /// Applies the response to a `width` x `height` RGB image in place, with
    /// this frame's exposure drawn from `rng`.
    pub fn apply(&self, image: &mut [u8], width: usize, height: usize, rng: &mut Rng) {
        let exposure = 1.0 + self.exposure_jitter * rng.range(-1.0, 1.0);
        let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
        let r2_max = (cx * cx + cy * cy).max(1e-12);
        for (i, px) in image.chunks_exact_mut(3).enumerate() {
            let (x, y) = ((i % width) as f64 - cx, (i / width) as f64 - cy);
            let light = exposure * (1.0 - self.vignetting * (x * x + y * y) / r2_max);
            for (c, value) in px.iter_mut().enumerate() {
                let linear = (*value as f64 / 255.0 * light * self.gain[c]).clamp(0.0, 1.0);
                *value = libm::round(255.0 * libm::pow(linear, self.gamma)) as u8;
            }
        }
    }
}

/// Adds sensor noise of `noise` grey levels at mid-grey to an RGB image in
/// place: level `l` gets Gaussian noise of standard deviation `noise *
/// sqrt((16 + l) / 144)` (read plus shot noise), rounded and clipped.
pub(crate) fn add_sensor_noise(image: &mut [u8], noise: f64, rng: &mut Rng) {
    for px in image {
        // Box-Muller: 1 - u is in (0, 1], so the logarithm is finite.
        let (u, w) = (1.0 - rng.f64(), rng.f64());
        let g = libm::sqrt(-2.0 * libm::log(u)) * libm::cos(std::f64::consts::TAU * w);
        let level = *px as f64;
        let sd = noise * libm::sqrt((16.0 + level) / 144.0);
        *px = libm::round(level + sd * g).clamp(0.0, 255.0) as u8;
    }
}
