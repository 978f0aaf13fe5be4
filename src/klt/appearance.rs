//! Appearance comparisons that allow for sensor noise.
//!
//! Noise lowers the NCC of two views of the same surface: with signal
//! variance `s` and noise variance `n` in each patch, the expected NCC of
//! identical content is `s / (s + n)`, so on a low-contrast patch a noisy
//! camera reads as "changed appearance" (occluded). [`noise_sigma`]
//! estimates a frame's noise and [`ncc_with_noise`] divides that
//! attenuation out.

use kernels::lk::ncc;

/// Robust estimate of the standard deviation of a grey image's noise
/// (intensities as given, e.g. [0, 1]): the median absolute response of
/// the 3x3 Laplacian-difference kernel `[1 -2 1; -2 4 -2; 1 -2 1]` (which
/// has gain 6 on white noise and cancels linear ramps), over every other
/// pixel, divided by 0.6745 (median of a unit Gaussian's absolute value)
/// and by 6. Texture inflates it a little (clean synthetic frames read
/// about 0.3 grey levels); 0 for images smaller than 3x3.
pub fn noise_sigma(img: &[f32], h: usize, w: usize) -> f32 {
    if h < 3 || w < 3 || img.len() < h * w {
        return 0.0;
    }
    let mut a = Vec::with_capacity((h / 2) * (w / 2));
    for y in (1..h - 1).step_by(2) {
        for x in (1..w - 1).step_by(2) {
            let p = |dy: usize, dx: usize| img[(y + dy - 1) * w + x + dx - 1];
            let l = p(0, 0) - 2.0 * p(0, 1) + p(0, 2) - 2.0 * p(1, 0) + 4.0 * p(1, 1)
                - 2.0 * p(1, 2)
                + p(2, 0)
                - 2.0 * p(2, 1)
                + p(2, 2);
            if l.is_finite() {
                a.push(l.abs());
            }
        }
    }
    if a.is_empty() {
        return 0.0;
    }
    let mid = a.len() / 2;
    let (_, m, _) = a.select_nth_unstable_by(mid, |x, y| x.total_cmp(y));
    *m / 0.6745 / 6.0
}

/// NCC of two equal-length patches with the attenuation by noise of
/// standard deviations `noise_a`, `noise_b` (per pixel, the patches'
/// units) divided out: `ncc * sqrt(va vb / (sa sb))` with `v` a patch's
/// variance and `s = max(v - noise^2, v / 4)` its signal variance (so a
/// patch flatter than its noise gains at most 4x), clamped to [-1, 1].
/// Zero noise gives [`ncc`] exactly.
pub fn ncc_with_noise(a: &[f32], b: &[f32], noise_a: f32, noise_b: f32) -> f32 {
    let c = ncc(a, b);
    if noise_a <= 0.0 && noise_b <= 0.0 {
        return c;
    }
    let (va, vb) = (variance(a), variance(b));
    if !(va > 0.0 && vb > 0.0) {
        return c;
    }
    let signal = |v: f64, noise: f32| (v - (noise as f64).powi(2)).max(0.25 * v);
    let gain = (va * vb / (signal(va, noise_a) * signal(vb, noise_b))).sqrt();
    ((c as f64 * gain) as f32).clamp(-1.0, 1.0)
}

/// Population variance of a patch (f64 sums).
fn variance(a: &[f32]) -> f64 {
    let n = a.len().max(1) as f64;
    let m = a.iter().map(|&x| x as f64).sum::<f64>() / n;
    a.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random sequence in [-0.5, 0.5).
    fn noise(seed: u64, len: usize) -> Vec<f32> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
            })
            .collect()
    }

    #[test]
    fn the_noise_of_a_smooth_image_is_found() {
        let (h, w) = (64, 80);
        // A ramp (no Laplacian response) plus uniform noise of sd 0.02.
        let sd = 0.02f32;
        let scale = sd * 12f32.sqrt();
        let n = noise(3, h * w);
        let img: Vec<f32> = (0..h * w)
            .map(|i| 0.2 + 0.003 * (i % w) as f32 + 0.002 * (i / w) as f32 + scale * n[i])
            .collect();
        let est = noise_sigma(&img, h, w);
        assert!((est - sd).abs() < 0.25 * sd, "{est} vs {sd}");
        let clean: Vec<f32> = (0..h * w).map(|i| 0.003 * (i % w) as f32).collect();
        assert!(noise_sigma(&clean, h, w) < 1e-4);
        assert_eq!(noise_sigma(&clean, 2, 2), 0.0);
    }

    #[test]
    fn noise_correction_restores_the_ncc_of_identical_content() {
        let len = 225;
        let signal: Vec<f32> = noise(1, len).iter().map(|x| 0.1 * x).collect();
        let sd_noise = 0.02f32;
        let scale = sd_noise * 12f32.sqrt();
        let (na, nb) = (noise(7, len), noise(8, len));
        let a: Vec<f32> = signal.iter().zip(&na).map(|(s, n)| s + scale * n).collect();
        let b: Vec<f32> = signal.iter().zip(&nb).map(|(s, n)| s + scale * n).collect();
        let raw = ncc(&a, &b);
        let fixed = ncc_with_noise(&a, &b, sd_noise, sd_noise);
        assert!(raw < 0.85, "noise lowers the NCC: {raw}");
        assert!(fixed > 0.93 && fixed <= 1.0, "{raw} -> {fixed}");
        // Unrelated content stays unrelated; no noise: plain NCC.
        let other: Vec<f32> = noise(9, len).iter().map(|x| 0.1 * x).collect();
        assert!(ncc_with_noise(&a, &other, sd_noise, sd_noise).abs() < 0.3);
        assert_eq!(ncc_with_noise(&a, &b, 0.0, 0.0), raw);
    }
}
