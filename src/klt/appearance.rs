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
    let gain = noise_gain(va, vb, noise_a, noise_b);
    ((c as f64 * gain) as f32).clamp(-1.0, 1.0)
}

/// The factor by which noise of standard deviations `noise_a`, `noise_b`
/// attenuates the NCC of patches with variances `va`, `vb`:
/// `sqrt(va vb / (sa sb))`, signal variance `s = max(v - noise^2, v / 4)`.
fn noise_gain(va: f64, vb: f64, noise_a: f32, noise_b: f32) -> f64 {
    let signal = |v: f64, noise: f32| (v - (noise as f64).powi(2)).max(0.25 * v);
    (va * vb / (signal(va, noise_a) * signal(vb, noise_b))).sqrt()
}

/// Median of `values` and their median absolute deviation from it, with
/// `scratch` (as long as `values`) as the selection's workspace.
pub(crate) fn median_and_mad(values: &[f32], scratch: &mut [f32]) -> (f32, f32) {
    let n = values.len();
    scratch.copy_from_slice(values);
    let median = *scratch.select_nth_unstable_by(n / 2, f32::total_cmp).1;
    for x in scratch.iter_mut() {
        *x = (*x - median).abs();
    }
    let mad = *scratch.select_nth_unstable_by(n / 2, f32::total_cmp).1;
    (median, mad)
}

/// Appearance agreement that ignores the pixels that disagree: `b` is
/// fitted to `a` by an offset (gain 1), then by a gain and an offset in
/// three rounds of iteratively reweighted least squares (Tukey's biweight
/// on each pixel's residual; scale: 4.685 robust standard deviations from
/// the offset-only residual's median absolute deviation, at least the
/// residual's noise), and the result is
/// `(weighted NCC, mean weight)`, the NCC with the attenuation by noise
/// divided out as in [`ncc_with_noise`] (`noise_a`, `noise_b`: the
/// patches' noise). A shadow or an occluder over part of the window lowers
/// the mean weight but not the weighted NCC; a different surface lowers
/// both. Flat or empty patches give `(0, 0)`.
pub fn robust_ncc(a: &[f32], b: &[f32], noise_a: f32, noise_b: f32) -> (f32, f32) {
    let n = a.len();
    assert_eq!(n, b.len());
    if n == 0 {
        return (0.0, 0.0);
    }
    let mut w = vec![1.0f64; n];
    let mut residual = vec![0f32; n];
    let mut sorted = vec![0f32; n];
    // Round 0 starts from gain 1 (an offset only): a global least-squares
    // fit would be pulled by the very pixels it should reject.
    let mut fit = (0.0f64, 1.0f64, 0.0f64); // (mean a, gain, mean b)
    let mut scale = 1f32;
    for round in 0..4 {
        if round > 0 {
            let Some(m) = weighted_moments(a, b, &w) else {
                return (0.0, 0.0);
            };
            if !(m.vb > 1e-12 && m.va > 1e-12) {
                return (0.0, 0.0);
            }
            fit = (m.ma, m.cov / m.vb, m.mb);
        }
        let (ma, gain, mb) = fit;
        for i in 0..n {
            residual[i] = (a[i] as f64 - ma - gain * (b[i] as f64 - mb)) as f32;
        }
        // The scale comes from the offset-only residual; later rounds keep
        // it (the weighted fits centre the residual on 0).
        let centre = if round == 0 {
            let (median, mad) = median_and_mad(&residual, &mut sorted);
            let noise = (noise_a * noise_a + noise_b * noise_b).sqrt();
            scale = 4.685 * (1.4826 * mad).max(noise).max(1e-4);
            median
        } else {
            0.0
        };
        for (wi, &r) in w.iter_mut().zip(&residual) {
            let u = ((r - centre) / scale) as f64;
            let t = (1.0 - u * u).max(0.0);
            *wi = t * t;
        }
    }
    let Some(m) = weighted_moments(a, b, &w) else {
        return (0.0, 0.0);
    };
    if !(m.va > 0.0 && m.vb > 0.0) {
        return (0.0, 0.0);
    }
    let gain = noise_gain(m.va, m.vb, noise_a, noise_b);
    let c = (m.cov / (m.va * m.vb).sqrt() * gain) as f32;
    (c.clamp(-1.0, 1.0), (m.sw / n as f64) as f32)
}

/// Weighted means, variances and covariance of two patches.
struct Moments {
    sw: f64,
    ma: f64,
    mb: f64,
    va: f64,
    vb: f64,
    cov: f64,
}

fn weighted_moments(a: &[f32], b: &[f32], w: &[f64]) -> Option<Moments> {
    let (mut sw, mut sa, mut sb) = (0f64, 0f64, 0f64);
    for ((&wi, &x), &y) in w.iter().zip(a).zip(b) {
        sw += wi;
        sa += wi * x as f64;
        sb += wi * y as f64;
    }
    if sw <= 1e-9 {
        return None;
    }
    let (ma, mb) = (sa / sw, sb / sw);
    let (mut va, mut vb, mut cov) = (0f64, 0f64, 0f64);
    for ((&wi, &x), &y) in w.iter().zip(a).zip(b) {
        let (dx, dy) = (x as f64 - ma, y as f64 - mb);
        va += wi * dx * dx;
        vb += wi * dy * dy;
        cov += wi * dx * dy;
    }
    Some(Moments {
        sw,
        ma,
        mb,
        va: va / sw,
        vb: vb / sw,
        cov: cov / sw,
    })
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

    #[test]
    fn robust_ncc_sees_through_a_partial_shadow() {
        let (side, len) = (15, 225);
        let a: Vec<f32> = noise(4, len).iter().map(|x| 0.5 + 0.2 * x).collect();
        // A shadow over the left third: that part at 40% of the light.
        let shadowed: Vec<f32> = a
            .iter()
            .enumerate()
            .map(|(i, &x)| if i % side < 5 { 0.4 * x } else { x })
            .collect();
        let (same, all_in) = robust_ncc(&a, &a, 0.0, 0.0);
        assert!(same > 0.999 && all_in > 0.999, "{same} {all_in}");
        let plain = ncc(&a, &shadowed);
        let (robust, inliers) = robust_ncc(&a, &shadowed, 0.0, 0.0);
        assert!(plain < 0.8, "the shadow lowers the plain NCC: {plain}");
        assert!(robust > 0.95, "{plain} -> {robust}");
        assert!((0.4..0.85).contains(&inliers), "inlier share {inliers}");
        // A different surface: neither agrees.
        let other: Vec<f32> = noise(5, len).iter().map(|x| 0.5 + 0.2 * x).collect();
        let (c, _) = robust_ncc(&a, &other, 0.0, 0.0);
        assert!(c.abs() < 0.35, "{c}");
        assert_eq!(robust_ncc(&a, &[0.5; 225], 0.0, 0.0), (0.0, 0.0));
        assert_eq!(robust_ncc(&[], &[], 0.0, 0.0), (0.0, 0.0));
    }
}
