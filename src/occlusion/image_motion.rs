//! Where a hidden point is in one view when nothing in 3D says so: moved
//! by the image motion of the points tracked confidently around it.
//!
//! An entry that is not confidently visible in view `v` at frame `f` gets
//! its position from its nearest confident frames in that view, one
//! before (`a`) and one after (`b`) `f`: from each, its own confident
//! position there plus the median displacement, from that frame to `f`,
//! of its nearest image neighbours (within [`ImageMotionParams::radius_256`]
//! of it at the anchor frame) that are confident at both frames. The two
//! estimates are blended linearly in time (the nearer anchor weighs more);
//! with one side only, that side. Camera motion and the motion of the
//! surface around the point are what moves a hidden point in the image,
//! and its neighbours share both; Lucas-Kanade's own estimate instead
//! coasts or follows the occluder.

use crate::scene::Tracks;

/// Settings of [`image_motion_estimates`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageMotionParams {
    /// Neighbour search radius at the anchor frame, in pixels of a frame
    /// whose larger side is 256 (scaled with the frame).
    pub radius_256: f64,
    /// Most neighbours used (the nearest at the anchor frame); 0 holds the
    /// anchor's position (linear interpolation between the two anchors).
    pub neighbours: usize,
    /// Least neighbours for an estimate from one anchor.
    pub min_neighbours: usize,
    /// An entry is confident when `visibility * confidence` exceeds this.
    pub confident: f32,
}

impl Default for ImageMotionParams {
    fn default() -> Self {
        Self {
            radius_256: 24.0,
            neighbours: 8,
            min_neighbours: 2,
            confident: 0.6,
        }
    }
}

/// Per entry `[V][T][N]`, the image-motion estimate `(x, y)` in pixels of
/// every entry that is not confident in `tracks` (frame size `width` x
/// `height`), `None` where neither anchor has enough neighbours (and on
/// confident entries).
pub fn image_motion_estimates(
    tracks: &Tracks,
    width: usize,
    height: usize,
    params: &ImageMotionParams,
) -> Vec<Option<[f32; 2]>> {
    let (v, t, n) = (tracks.views, tracks.frames, tracks.points);
    let mut out = vec![None; v * t * n];
    let radius = params.radius_256 * width.max(height) as f64 / 256.0;
    let r2 = (radius * radius) as f32;
    for view in 0..v {
        let idx = |f: usize, p: usize| (view * t + f) * n + p;
        let conf: Vec<bool> = (0..t * n)
            .map(|k| {
                let i = view * t * n + k;
                tracks.visibility[i] * tracks.confidence[i] > params.confident
                    && tracks.tracks[2 * i].is_finite()
                    && tracks.tracks[2 * i + 1].is_finite()
            })
            .collect();
        let at = |f: usize, p: usize| {
            let i = idx(f, p);
            [tracks.tracks[2 * i], tracks.tracks[2 * i + 1]]
        };
        // From anchor frame `a` (where `p` is confident) to frame `f`.
        let from = |p: usize, a: usize, f: usize| -> Option<[f32; 2]> {
            let pa = at(a, p);
            if params.neighbours == 0 {
                // No neighbours asked for: hold the anchor's position.
                return Some(pa);
            }
            let mut near: Vec<(f32, [f32; 2])> = (0..n)
                .filter(|&q| q != p && conf[a * n + q] && conf[f * n + q])
                .filter_map(|q| {
                    let qa = at(a, q);
                    let d2 = (qa[0] - pa[0]).powi(2) + (qa[1] - pa[1]).powi(2);
                    let qf = at(f, q);
                    (d2 <= r2).then_some((d2, [qf[0] - qa[0], qf[1] - qa[1]]))
                })
                .collect();
            if near.len() < params.min_neighbours.max(1) {
                return None;
            }
            near.sort_by(|x, y| x.0.total_cmp(&y.0));
            near.truncate(params.neighbours.max(1));
            let dx = median(near.iter().map(|x| x.1[0]).collect());
            let dy = median(near.iter().map(|x| x.1[1]).collect());
            Some([pa[0] + dx, pa[1] + dy])
        };
        for p in 0..n {
            let confident: Vec<usize> = (0..t).filter(|&f| conf[f * n + p]).collect();
            if confident.is_empty() {
                continue;
            }
            for f in 0..t {
                if conf[f * n + p] {
                    continue;
                }
                let before = confident.iter().rev().find(|&&a| a < f).copied();
                let after = confident.iter().find(|&&b| b > f).copied();
                let ea = before.and_then(|a| from(p, a, f));
                let eb = after.and_then(|b| from(p, b, f));
                out[idx(f, p)] = match (ea, eb, before, after) {
                    (Some(x), Some(y), Some(a), Some(b)) => {
                        let w = (f - a) as f32 / (b - a) as f32;
                        Some([x[0] + w * (y[0] - x[0]), x[1] + w * (y[1] - x[1])])
                    }
                    (Some(x), _, _, _) | (None, Some(x), _, _) => Some(x),
                    _ => None,
                };
            }
        }
    }
    out
}

/// Median of a non-empty list (mean of the middle two for even lengths).
fn median(mut d: Vec<f32>) -> f32 {
    d.sort_by(|a, b| a.total_cmp(b));
    let m = d.len() / 2;
    if d.len() % 2 == 1 {
        d[m]
    } else {
        0.5 * (d[m - 1] + d[m])
    }
}
