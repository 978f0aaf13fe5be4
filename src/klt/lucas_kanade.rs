//! Pyramidal, inverse-compositional Lucas-Kanade for one point between two
//! frames (translation warp, gain- and bias-compensated residual).
//!
//! At each level from coarse to fine, the template is the patch around the
//! point in the source frame, its gradients give a fixed 2x2 Gauss-Newton
//! Hessian, and each iteration warps the target patch at the current
//! estimate p, solves `H dp = sum grad(T) (W - T - mean(W - T))` and
//! updates `p <- p - dp` until `|dp|` falls below `epsilon`. With gain
//! compensation, W is first mapped onto T's mean and standard deviation.
//! The robust solve (`LkSettings::robust`) weights each pixel's term by
//! Tukey's biweight of its residual instead (the Hessian is then rebuilt
//! from the weighted gradients at every iteration), so pixels that move
//! differently from the window — a shadow edge, part of an occluder —
//! stop pulling the estimate.

use kernels::lk::{hessian, residual, sample_patch, tukey_normal_equations};

use super::appearance::median_and_mad;
use super::pyramid::{from_level, to_level, Pyramid};

/// Settings of one two-frame LK solve.
#[derive(Debug, Clone, Copy)]
pub struct LkSettings {
    /// Patch radius r: the window is (2r+1) x (2r+1) pixels at every level.
    pub radius: usize,
    /// Most Gauss-Newton iterations per level.
    pub iterations: usize,
    /// Stop a level once the update is below this many pixels (of that level).
    pub epsilon: f32,
    /// Smallest accepted eigenvalue of the per-pixel Hessian at level 0
    /// (intensities in [0, 1] per pixel, squared); flatter patches fail.
    pub min_eigen: f32,
    /// Map each warped patch onto the template's mean and contrast
    /// before the residual (gain and bias compensation).
    pub gain_compensation: bool,
    /// Down-weight outlier pixels (Tukey's biweight, iteratively reweighted).
    pub robust: bool,
}

/// Scratch buffers of one solve (reused across calls).
#[derive(Debug, Clone, Default)]
pub struct LkScratch {
    template: Vec<f32>,
    tgx: Vec<f32>,
    tgy: Vec<f32>,
    warped: Vec<f32>,
    residual: Vec<f32>,
    sorted: Vec<f32>,
}

impl LkScratch {
    fn resize(&mut self, n: usize) {
        for b in [
            &mut self.template,
            &mut self.tgx,
            &mut self.tgy,
            &mut self.warped,
            &mut self.residual,
            &mut self.sorted,
        ] {
            b.resize(n, 0.0);
        }
    }
}

/// The result of a solve: the level-0 position.
#[derive(Debug, Clone, Copy)]
pub struct LkResult {
    /// (x, y) in level-0 pixels of the target frame.
    pub pos: [f32; 2],
}

/// Tracks `from` (level-0 pixels of `src`) into `dst`, starting at `guess`.
/// `None` when the template is too flat at level 0, the estimate leaves
/// the frame, or the numbers stop being finite.
pub fn track(
    src: &Pyramid,
    dst: &Pyramid,
    from: [f32; 2],
    guess: [f32; 2],
    s: &LkSettings,
    scratch: &mut LkScratch,
) -> Option<LkResult> {
    let r = s.radius;
    let n = (2 * r + 1) * (2 * r + 1);
    scratch.resize(n);
    let levels = src.levels.len().min(dst.levels.len());
    let mut p = [
        to_level(guess[0], levels - 1),
        to_level(guess[1], levels - 1),
    ];
    for l in (0..levels).rev() {
        let (a, b) = (&src.levels[l], &dst.levels[l]);
        let q = [to_level(from[0], l), to_level(from[1], l)];
        sample_patch(&a.img, a.h, a.w, q[0], q[1], r, &mut scratch.template);
        sample_patch(&a.gx, a.h, a.w, q[0], q[1], r, &mut scratch.tgx);
        sample_patch(&a.gy, a.h, a.w, q[0], q[1], r, &mut scratch.tgy);
        let template_stats = s.gain_compensation.then(|| mean_std(&scratch.template));
        // Bias compensation: the residual's mean is removed, so the
        // Hessian of the projected problem loses the mean-gradient term.
        // With gain compensation the warped patch is first mapped onto the
        // template's mean and contrast (a 2-parameter photometric model
        // solved in closed form at every iteration).
        let [hxx, hxy, hyy] = hessian(&scratch.tgx, &scratch.tgy);
        let sgx: f32 = scratch.tgx.iter().sum();
        let sgy: f32 = scratch.tgy.iter().sum();
        let (mx, my) = (sgx / n as f32, sgy / n as f32);
        let (hxx, hxy, hyy) = (
            hxx - n as f32 * mx * mx,
            hxy - n as f32 * mx * my,
            hyy - n as f32 * my * my,
        );
        let det = hxx * hyy - hxy * hxy;
        let tr = 0.5 * (hxx + hyy);
        let min_eig = (tr - (tr * tr - det).max(0.0).sqrt()) / n as f32;
        if !(min_eig.is_finite() && min_eig > s.min_eigen * if l == 0 { 1.0 } else { 0.25 }) {
            if l == 0 {
                return None;
            }
            // A flat coarse level: go down with the estimate unchanged.
            p = [2.0 * p[0] + 0.5, 2.0 * p[1] + 0.5];
            continue;
        }
        let mut robust_scale = None;
        for _ in 0..s.iterations.max(1) {
            sample_patch(&b.img, b.h, b.w, p[0], p[1], r, &mut scratch.warped);
            if let Some(stats) = template_stats {
                match_gain(&mut scratch.warped, stats);
            }
            let (dx, dy) = if s.robust {
                for ((e, w), t) in scratch
                    .residual
                    .iter_mut()
                    .zip(&scratch.warped)
                    .zip(&scratch.template)
                {
                    *e = w - t;
                }
                robust_step(scratch, &mut robust_scale)?
            } else {
                let [bx, by, _sse, se] = residual(
                    &scratch.tgx,
                    &scratch.tgy,
                    &scratch.template,
                    &scratch.warped,
                );
                let mean = se / n as f32;
                let (bx, by) = (bx - mean * sgx, by - mean * sgy);
                ((hyy * bx - hxy * by) / det, (hxx * by - hxy * bx) / det)
            };
            if !(dx.is_finite() && dy.is_finite()) {
                return None;
            }
            p = [p[0] - dx, p[1] - dy];
            let margin = r as f32;
            if p[0] < -margin
                || p[1] < -margin
                || p[0] > b.w as f32 - 1.0 + margin
                || p[1] > b.h as f32 - 1.0 + margin
            {
                return None;
            }
            if dx * dx + dy * dy < s.epsilon * s.epsilon {
                break;
            }
        }
        if l > 0 {
            p = [2.0 * p[0] + 0.5, 2.0 * p[1] + 0.5];
        }
    }
    let pos = [from_level(p[0], 0), from_level(p[1], 0)];
    let (h0, w0) = (dst.levels[0].h as f32, dst.levels[0].w as f32);
    if pos[0] < -0.5 || pos[1] < -0.5 || pos[0] > w0 - 0.5 || pos[1] > h0 - 0.5 {
        return None;
    }
    Some(LkResult { pos })
}

/// Where a robust solve centres and scales its residuals at one level.
#[derive(Clone, Copy)]
struct RobustScale {
    centre: f32,
    scale: f32,
}

/// One iteratively reweighted Gauss-Newton step on the residual in
/// `sc.residual`: pixels beyond 4.685 robust standard deviations of the
/// centre get no weight, the others Tukey's biweight; bias compensation
/// uses the weighted mean. The scale is the median absolute deviation at
/// the level's first iteration (`*rs == None`), kept for the level's
/// later ones, whose centre is the previous step's weighted mean. `None`
/// when the weighted problem is degenerate.
fn robust_step(sc: &mut LkScratch, rs: &mut Option<RobustScale>) -> Option<(f32, f32)> {
    let RobustScale { centre, scale } = match *rs {
        Some(r) => r,
        None => {
            let (median, mad) = median_and_mad(&sc.residual, &mut sc.sorted);
            // The floor keeps a perfect match (MAD 0) from weighting by rounding.
            RobustScale {
                centre: median,
                scale: 4.685 * (1.4826 * mad).max(1e-3),
            }
        }
    };
    let [sw, swx, swy, swe, hxx, hxy, hyy, bx, by] =
        tukey_normal_equations(&sc.tgx, &sc.tgy, &sc.residual, centre, scale);
    if sw <= 0.0 {
        return None;
    }
    // Weighted bias compensation: gradients and residual centred on their
    // weighted means.
    let (mx, my, me) = (swx / sw, swy / sw, swe / sw);
    *rs = Some(RobustScale { centre: me, scale });
    let (hxx, hxy, hyy) = (hxx - sw * mx * mx, hxy - sw * mx * my, hyy - sw * my * my);
    let (bx, by) = (bx - sw * mx * me, by - sw * my * me);
    let det = hxx * hyy - hxy * hxy;
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    Some(((hyy * bx - hxy * by) / det, (hxx * by - hxy * bx) / det))
}

/// Mean and standard deviation of a patch.
fn mean_std(a: &[f32]) -> (f32, f32) {
    let n = a.len().max(1) as f32;
    let m = a.iter().sum::<f32>() / n;
    let v = a.iter().map(|x| (x - m) * (x - m)).sum::<f32>() / n;
    (m, v.sqrt())
}

/// Maps `w` affinely onto the template's mean and contrast (gain
/// compensation), unless `w` is flat.
fn match_gain(w: &mut [f32], (mt, st): (f32, f32)) {
    let (mw, sw) = mean_std(w);
    if sw > 1e-6 {
        let g = st / sw;
        for x in w.iter_mut() {
            *x = mt + (*x - mw) * g;
        }
    }
}
