//! Procedural solid textures: albedo as a function of a surface point's
//! position in its object's own frame, so the texture moves with the object
//! and a physical point has one colour whatever camera looks at it.
//!
//! Patterns mix multi-scale value noise (fBm, 4-5 octaves), 3D checkers,
//! warped stripes and marble veins with two or three random colours, giving
//! texture at every scale from the whole object down to about one pixel at
//! 256x256 — unless a texture is flattened ([`Texture::detail`] 0), which
//! leaves regions of smooth colour as in photographs.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::rng::{mix, Rng};

/// The family of a procedural texture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// Multi-scale value noise blending two colours, with a third in blotches.
    Noise,
    /// 3D checkerboard of two colours, modulated by fine noise.
    Checker,
    /// Sinusoidal stripes along a random direction, warped by noise.
    Stripes,
    /// Turbulent veins of one colour through another.
    Marble,
}

/// A procedural texture; see [`Texture::albedo`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Texture {
    /// The pattern family.
    pub pattern: Pattern,
    /// Base frequency in cycles per world unit (object-local units).
    pub frequency: f64,
    /// Linear RGB colours in [0, 1]; patterns use two or three of them.
    pub colours: [[f64; 3]; 3],
    /// Direction of stripes (unit vector, local frame).
    pub direction: [f64; 3],
    /// Strength of the noise modulation, in [0, 1].
    pub noise: f64,
    /// Lattice seed of the noise.
    pub seed: u64,
    /// Strength of the fine detail (the pixel-scale grain and the fine
    /// noise of the patterns), in [0, 1]: 1 for every texture of the
    /// default generator; 0 leaves regions of smooth or constant colour, as
    /// in photographs (sky, skin, painted walls).
    #[serde(default = "full_detail")]
    pub detail: f64,
}

fn full_detail() -> f64 {
    1.0
}

/// Exact floor to an integer without a libm call (|x| < 2^62).
#[inline]
pub(crate) fn floor_i(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x {
        i - 1
    } else {
        i
    }
}

fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

fn lattice(seed: u64, i: i64, j: i64, k: i64) -> f64 {
    let key = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (k as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    (mix(seed, key) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Trilinearly interpolated value noise in [0, 1] with smoothstep fade.
fn value_noise(seed: u64, p: DVec3) -> f64 {
    let (i, j, k) = (floor_i(p.x), floor_i(p.y), floor_i(p.z));
    let d = p - DVec3::new(i as f64, j as f64, k as f64);
    let (u, v, w) = (smooth(d.x), smooth(d.y), smooth(d.z));
    let c: [f64; 8] = std::array::from_fn(|n| {
        lattice(
            seed,
            i + (n & 1) as i64,
            j + ((n >> 1) & 1) as i64,
            k + (n >> 2) as i64,
        )
    });
    let x00 = c[0] + (c[1] - c[0]) * u;
    let x10 = c[2] + (c[3] - c[2]) * u;
    let x01 = c[4] + (c[5] - c[4]) * u;
    let x11 = c[6] + (c[7] - c[6]) * u;
    let y0 = x00 + (x10 - x00) * v;
    let y1 = x01 + (x11 - x01) * v;
    y0 + (y1 - y0) * w
}

/// Fractal sum of `octaves` noise layers, each twice the frequency and half
/// the amplitude of the last; result in [0, 1].
fn fbm(seed: u64, p: DVec3, octaves: u32) -> f64 {
    let (mut sum, mut amp, mut norm, mut q) = (0.0, 1.0, 0.0, p);
    for o in 0..octaves {
        sum += amp * value_noise(seed.wrapping_add(o as u64), q);
        norm += amp;
        amp *= 0.5;
        // An irrational-ish offset per octave hides the lattice alignment.
        q = q * 2.0 + DVec3::new(17.13, 31.71, 5.37);
    }
    sum / norm
}

fn lerp3(a: DVec3, b: DVec3, t: f64) -> DVec3 {
    a + (b - a) * t.clamp(0.0, 1.0)
}

/// A random saturated colour from hue, saturation and value ranges.
fn random_colour(rng: &mut Rng, sat: (f64, f64), val: (f64, f64)) -> [f64; 3] {
    let h = rng.range(0.0, 6.0);
    let s = rng.range(sat.0, sat.1);
    let v = rng.range(val.0, val.1);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let m = v - c;
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    [r + m, g + m, b + m]
}

impl Texture {
    /// A random texture whose features are about `1 / frequency` units large.
    pub(crate) fn random(rng: &mut Rng, frequency: (f64, f64)) -> Self {
        let pattern = match rng.below(4) {
            0 => Pattern::Noise,
            1 => Pattern::Checker,
            2 => Pattern::Stripes,
            _ => Pattern::Marble,
        };
        Self::with_pattern(rng, pattern, frequency, (0.45, 1.0), (0.35, 1.0))
    }

    /// A random texture of a given pattern and colour ranges.
    pub(crate) fn with_pattern(
        rng: &mut Rng,
        pattern: Pattern,
        frequency: (f64, f64),
        sat: (f64, f64),
        val: (f64, f64),
    ) -> Self {
        let frequency = rng.range(frequency.0, frequency.1);
        let colours = [
            random_colour(rng, sat, val),
            random_colour(rng, sat, val),
            random_colour(rng, sat, val),
        ];
        let direction = rng.unit_vector().to_array();
        let noise = rng.range(0.3, 0.8);
        let seed = rng.next_u64();
        Self {
            pattern,
            frequency,
            colours,
            direction,
            noise,
            seed,
            detail: 1.0,
        }
    }

    /// Makes this texture photograph-like: `frequency_factor` times its
    /// base frequency (below 1: larger regions) and no fine detail, so it
    /// has regions of smooth or constant colour where a tracking window
    /// sees little texture.
    pub(crate) fn flatten(&mut self, frequency_factor: f64) {
        self.frequency *= frequency_factor;
        self.detail = 0.0;
    }

    /// Albedo (linear RGB in [0, 1]) at local point `p`.
    pub fn albedo(&self, p: DVec3) -> DVec3 {
        let c0 = DVec3::from_array(self.colours[0]);
        let c1 = DVec3::from_array(self.colours[1]);
        let c2 = DVec3::from_array(self.colours[2]);
        let q = p * self.frequency;
        // Exactly the full-detail value at detail 1 (existing scenes stay
        // byte-identical), neutral (0.5) at detail 0; it also carries the
        // grain below, so `detail` scales both once.
        let fine = if self.detail == 1.0 {
            fbm(self.seed ^ 0xA5A5, q * 4.0, 2)
        } else if self.detail == 0.0 {
            0.5
        } else {
            0.5 + self.detail * (fbm(self.seed ^ 0xA5A5, q * 4.0, 2) - 0.5)
        };
        let base = match self.pattern {
            Pattern::Noise => {
                let n = fbm(self.seed, q, 4);
                let blend = lerp3(c0, c1, (n - 0.3) * 2.5);
                let blot = fbm(self.seed ^ 0x5A5A, q * 0.7, 2);
                lerp3(blend, c2, (blot - 0.55) * 6.0)
            }
            Pattern::Checker => {
                let f = q + DVec3::splat(0.5) * fbm(self.seed, q, 2) * self.noise;
                let parity = (floor_i(f.x) + floor_i(f.y) + floor_i(f.z)).rem_euclid(2);
                let c = if parity == 0 { c0 } else { c1 };
                lerp3(c, c2, (fbm(self.seed ^ 0x33, q * 2.0, 2) - 0.6) * 4.0)
            }
            Pattern::Stripes => {
                let d = DVec3::from_array(self.direction);
                let warp = fbm(self.seed, q * 0.8, 3) * 3.0 * self.noise;
                let s = libm::sin(std::f64::consts::TAU * (q.dot(d) * 1.5 + warp));
                let mid = lerp3(c0, c1, smooth(0.5 + 0.5 * s));
                lerp3(mid, c2, (fine - 0.6) * 5.0)
            }
            Pattern::Marble => {
                let t = fbm(self.seed, q, 4);
                let v = libm::sin((q.x + q.y * 0.7 + q.z * 0.3) * 2.0 + t * 12.0).abs();
                let vein = lerp3(c1, c0, smooth(v.sqrt()));
                lerp3(vein, c2, (t - 0.62) * 5.0)
            }
        };
        // Fine multiplicative grain so no region is flat at pixel scale.
        let grain = 1.0 + self.noise * 0.5 * (fine - 0.5);
        (base * grain).clamp(DVec3::ZERO, DVec3::ONE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_in_range_and_varies() {
        let mut rng = Rng::new(3, 0);
        for pattern in [
            Pattern::Noise,
            Pattern::Checker,
            Pattern::Stripes,
            Pattern::Marble,
        ] {
            let t = Texture::with_pattern(&mut rng, pattern, (2.0, 2.0), (0.5, 1.0), (0.4, 1.0));
            let mut lo = DVec3::ONE;
            let mut hi = DVec3::ZERO;
            for i in 0..400 {
                let p = DVec3::new(i as f64 * 0.037, (i % 17) as f64 * 0.05, 0.3);
                let a = t.albedo(p);
                assert!(a.min_element() >= 0.0 && a.max_element() <= 1.0);
                lo = lo.min(a);
                hi = hi.max(a);
            }
            assert!((hi - lo).max_element() > 0.2, "{pattern:?} is flat");
        }
    }
}
