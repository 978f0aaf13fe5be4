//! A point's 3D trajectory from its scattered, noisy 3D samples: a robust
//! local-linear fit in time (LOESS with bisquare reweighting), evaluated at
//! every frame — between samples it interpolates, near them it averages
//! out the triangulation noise, beyond the first and last samples it
//! extrapolates up to [`TrajectoryParams::max_extrapolation`] frames.
//! [`place_hidden`] moves the weight-free tracker's hidden entries onto
//! it; the defaults were chosen on development seeds (docs/klt.md, "Where
//! hidden points go").
//!
//! Triangulated positions are noisy (two-view triangulations are barely
//! constrained along the epipolar line, Lucas-Kanade drifts), and a hidden
//! point's position in its hidden views is their reprojection; objects move
//! smoothly, so a fit over neighbouring frames is both a better estimate at
//! a sampled frame and the natural estimate at a frame with no sample.

use glam::{DVec2, DVec3};

use super::refine::Placed;
use super::SceneCameras;
use crate::scene::Tracks;

/// Settings of [`smooth_trajectory`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryParams {
    /// Half-width of the fit's window in frames (samples farther away
    /// weigh nothing).
    pub half_window: usize,
    /// Farthest a fit reaches beyond the first or last sample, in frames.
    pub max_extrapolation: usize,
    /// Robust reweighting rounds (bisquare on the residuals).
    pub robust_rounds: usize,
}

impl Default for TrajectoryParams {
    fn default() -> Self {
        Self {
            half_window: 24,
            max_extrapolation: 24,
            robust_rounds: 2,
        }
    }
}

/// The fitted trajectory at every frame of `samples` (a 3D sample or none
/// per frame, with a weight `w >= 0` each): `None` where no sample lies
/// within the window, or the frame is more than
/// [`TrajectoryParams::max_extrapolation`] frames outside the sampled span.
pub fn smooth_trajectory(
    samples: &[Option<(DVec3, f64)>],
    params: &TrajectoryParams,
) -> Vec<Option<DVec3>> {
    let t = samples.len();
    let pts: Vec<(usize, DVec3, f64)> = samples
        .iter()
        .enumerate()
        .filter_map(|(j, s)| s.and_then(|(x, w)| (x.is_finite() && w > 0.0).then_some((j, x, w))))
        .collect();
    if pts.is_empty() {
        return vec![None; t];
    }
    let (first, last) = (pts[0].0, pts[pts.len() - 1].0);
    let mut robust = vec![1.0; pts.len()];
    let h = params.half_window as f64 + 1.0;
    let fit_at = |k: usize, robust: &[f64]| -> Option<DVec3> {
        // Weighted least squares of x = a + b (j - k), per coordinate.
        let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
        let (mut m0, mut m1) = (DVec3::ZERO, DVec3::ZERO);
        for (idx, &(j, x, w)) in pts.iter().enumerate() {
            let u = (j as f64 - k as f64) / h;
            if u.abs() >= 1.0 {
                continue;
            }
            let tri = (1.0 - u.abs().powi(3)).powi(3);
            let wt = w * tri * robust[idx];
            let d = j as f64 - k as f64;
            s0 += wt;
            s1 += wt * d;
            s2 += wt * d * d;
            m0 += wt * x;
            m1 += wt * d * x;
        }
        if s0 <= 1e-12 {
            return None;
        }
        let det = s0 * s2 - s1 * s1;
        // A slope needs spread in time; otherwise the weighted mean.
        let a = if det > 1e-6 * s0 * s0 {
            (m0 * s2 - m1 * s1) / det
        } else {
            m0 / s0
        };
        a.is_finite().then_some(a)
    };
    for _ in 0..params.robust_rounds {
        let res: Vec<f64> = pts
            .iter()
            .map(|&(j, x, _)| fit_at(j, &robust).map_or(0.0, |y| (y - x).length()))
            .collect();
        let mut sorted = res.clone();
        sorted.sort_by(|a, b| a.total_cmp(b));
        let scale = 6.0 * sorted[sorted.len() / 2];
        if scale <= 1e-12 {
            break;
        }
        for (r, e) in robust.iter_mut().zip(&res) {
            let u = e / scale;
            *r = if u < 1.0 { (1.0 - u * u).powi(2) } else { 0.0 };
        }
    }
    (0..t)
        .map(|k| {
            let outside =
                k + params.max_extrapolation < first || k > last + params.max_extrapolation;
            if outside {
                None
            } else {
                fit_at(k, &robust)
            }
        })
        .collect()
}

/// Which hidden entries [`place_hidden`] moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HiddenScope {
    /// Only frames where the point has no 3D position.
    Unplaced,
    /// Frames with no 3D position or a propagated one.
    NotTriangulated,
    /// Every frame.
    All,
}

/// Settings of [`place_hidden`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HiddenParams {
    /// The trajectory fit.
    pub trajectory: TrajectoryParams,
    /// Weight of a propagated 3D position as a sample (0: not used);
    /// a triangulation from `k` views weighs `(k - 1)^inlier_power`.
    pub propagated_weight: f64,
    /// Exponent of a triangulation's weight (see `propagated_weight`).
    pub inlier_power: f64,
    /// Which entries move.
    pub scope: HiddenScope,
    /// An entry is confident when `visibility * confidence` exceeds this.
    pub confident: f32,
    /// Frames the fit leaves without a position get one anyway: linear
    /// interpolation between the nearest fitted frames, or the nearest
    /// fitted position held beyond them.
    pub bridge: bool,
}

impl Default for HiddenParams {
    fn default() -> Self {
        Self {
            bridge: true,
            inlier_power: 3.0,
            trajectory: TrajectoryParams::default(),
            propagated_weight: 0.0,
            scope: HiddenScope::All,
            confident: 0.6,
        }
    }
}

/// Moves the entries of `tracks` that are not confident to the
/// reprojection of the point's fitted trajectory ([`smooth_trajectory`]
/// of its 3D positions `placed`, `[T][N]`), on the frames `params.scope`
/// names; visibility and confidence stay. Returns how many entries moved.
pub fn place_hidden(
    tracks: &mut Tracks,
    cameras: &SceneCameras,
    placed: &[Placed],
    params: &HiddenParams,
) -> usize {
    let (t, n) = (tracks.frames, tracks.points);
    let mut fitted = fitted_trajectories(placed, t, n, params);
    for (x, here) in fitted.iter_mut().zip(placed) {
        let wanted = match params.scope {
            HiddenScope::Unplaced => matches!(here, Placed::None),
            HiddenScope::NotTriangulated => !matches!(here, Placed::Triangulated(..)),
            HiddenScope::All => true,
        };
        if !wanted {
            *x = None;
        }
    }
    reproject_hidden(tracks, cameras, &fitted, params.confident)
}

/// Moves every entry of `tracks` that is not confident (`visibility *
/// confidence <= confident`) to the reprojection of `points` (`[T][N]`
/// world positions, `None`: the entry stays). Returns how many moved.
pub fn reproject_hidden(
    tracks: &mut Tracks,
    cameras: &SceneCameras,
    points: &[Option<DVec3>],
    confident: f32,
) -> usize {
    let (v, t, n) = (tracks.views, tracks.frames, tracks.points);
    let mut moved = 0;
    for f in 0..t {
        for p in 0..n {
            let Some(x) = points[f * n + p] else { continue };
            for view in 0..v {
                let i = tracks.index(view, f, p);
                if tracks.visibility[i] * tracks.confidence[i] > confident {
                    continue;
                }
                let Some((uv, _)) = cameras.at(view, f).project(x) else {
                    continue;
                };
                let uv: DVec2 = uv;
                if uv.is_finite() {
                    tracks.tracks[2 * i] = uv.x as f32;
                    tracks.tracks[2 * i + 1] = uv.y as f32;
                    moved += 1;
                }
            }
        }
    }
    moved
}

/// The fitted 3D trajectory of every point, `[T][N]` like `placed`
/// ([`smooth_trajectory`] of its triangulated and, weighted by
/// `params.propagated_weight`, propagated positions; bridged when
/// `params.bridge`).
pub fn fitted_trajectories(
    placed: &[Placed],
    t: usize,
    n: usize,
    params: &HiddenParams,
) -> Vec<Option<DVec3>> {
    let mut out = vec![None; t * n];
    for p in 0..n {
        let samples: Vec<Option<(DVec3, f64)>> = (0..t)
            .map(|f| trajectory_sample(placed[f * n + p], params))
            .collect();
        let mut fitted = smooth_trajectory(&samples, &params.trajectory);
        if params.bridge {
            bridge_gaps(&mut fitted);
        }
        for (f, x) in fitted.into_iter().enumerate() {
            out[f * n + p] = x;
        }
    }
    out
}

/// A 3D position as a sample of the trajectory fit, with its weight (see
/// [`HiddenParams::propagated_weight`]); `None` when it is not one.
pub fn trajectory_sample(placed: Placed, params: &HiddenParams) -> Option<(DVec3, f64)> {
    match placed {
        Placed::Triangulated(x, k) => Some((
            x,
            (k.saturating_sub(1).max(1) as f64).powf(params.inlier_power),
        )),
        Placed::Propagated(x) if params.propagated_weight > 0.0 => {
            Some((x, params.propagated_weight))
        }
        _ => None,
    }
}

/// Fills the `None` frames of `x` by linear interpolation between the
/// nearest known frames, or the nearest one held beyond the known span
/// (nothing when no frame is known).
pub fn bridge_gaps(x: &mut [Option<DVec3>]) {
    let known: Vec<usize> = (0..x.len()).filter(|&k| x[k].is_some()).collect();
    let (Some(&first), Some(&last)) = (known.first(), known.last()) else {
        return;
    };
    for k in 0..x.len() {
        if x[k].is_some() {
            continue;
        }
        x[k] = if k < first {
            x[first]
        } else if k > last {
            x[last]
        } else {
            let a = known[known.partition_point(|&j| j < k) - 1];
            let b = known[known.partition_point(|&j| j < k)];
            let (xa, xb) = (x[a].unwrap_or_default(), x[b].unwrap_or_default());
            Some(xa + (xb - xa) * ((k - a) as f64 / (b - a) as f64))
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_motion_is_reproduced_between_and_beyond_samples() {
        let x = |k: usize| DVec3::new(1.0 + 0.5 * k as f64, -2.0, 0.25 * k as f64);
        let mut s = vec![None; 20];
        for k in [2, 3, 4, 9, 10, 11, 12] {
            s[k] = Some((x(k), 1.0));
        }
        let params = TrajectoryParams {
            half_window: 4,
            max_extrapolation: 3,
            robust_rounds: 2,
        };
        let out = smooth_trajectory(&s, &params);
        // Interpolated inside the gap 5..=8, extrapolated up to 3 frames.
        for (k, y) in out.iter().enumerate().take(16) {
            let y = y.unwrap_or_else(|| panic!("frame {k} has no estimate"));
            assert!((y - x(k)).length() < 1e-9, "frame {k}: {y} vs {}", x(k));
        }
        // Beyond max_extrapolation (3) of the span 2..=12: nothing.
        assert!(out[16..].iter().all(|y| y.is_none()));
    }

    #[test]
    fn a_gross_outlier_is_rejected() {
        let mut s: Vec<Option<(DVec3, f64)>> = (0..12)
            .map(|k| Some((DVec3::new(k as f64 * 0.1, 0.0, 5.0), 1.0)))
            .collect();
        s[6] = Some((DVec3::new(0.6, 3.0, 9.0), 1.0));
        let params = TrajectoryParams {
            half_window: 4,
            ..TrajectoryParams::default()
        };
        let out = smooth_trajectory(&s, &params);
        let y = out[6].expect("estimate");
        assert!((y - DVec3::new(0.6, 0.0, 5.0)).length() < 0.05, "{y}");
        // Without the robust rounds the outlier drags the estimate.
        let plain = smooth_trajectory(
            &s,
            &TrajectoryParams {
                robust_rounds: 0,
                ..params
            },
        );
        assert!((plain[6].expect("estimate") - DVec3::new(0.6, 0.0, 5.0)).length() > 0.5);
    }

    /// A camera `distance` from the origin, turned `yaw` radians about the
    /// vertical, looking at the origin (f = 200 px, 128x128).
    fn camera(yaw: f64, distance: f64) -> super::super::PinholeCamera {
        let rot = glam::DMat4::from_rotation_y(yaw);
        let world_to_camera = glam::DMat4::from_translation(DVec3::new(0.0, 0.0, distance)) * rot;
        super::super::PinholeCamera {
            fx: 200.0,
            fy: 200.0,
            cx: 64.0,
            cy: 64.0,
            world_to_camera,
            distortion: None,
        }
    }

    #[test]
    fn hidden_views_follow_the_trajectory_across_a_gap() {
        // Two points, three views, 10 frames. Point 0 moves linearly and is
        // triangulated (2 views) on frames 0-2 and 7-9 only; view 2 never
        // sees it. Point 1 has no 3D position anywhere.
        let (v, t, n) = (3, 10, 2);
        let x = |f: usize| DVec3::new(-0.5 + 0.1 * f as f64, 0.2, 0.05 * f as f64);
        let cams: Vec<_> = (0..v)
            .flat_map(|view| {
                let yaw = [0.0, 0.5, -0.5][view];
                (0..t).map(move |_| camera(yaw, 6.0))
            })
            .collect();
        let cameras = SceneCameras {
            views: v,
            frames: t,
            cameras: cams,
        };
        let mut tracks = Tracks::zeros(v, t, n);
        let mut placed = vec![Placed::None; t * n];
        for f in 0..t {
            for view in 0..2 {
                let i = (view * t + f) * n;
                tracks.visibility[i] = 1.0;
                tracks.confidence[i] = 1.0;
                let (uv, _) = cameras.at(view, f).project(x(f)).unwrap();
                tracks.tracks[2 * i] = uv.x as f32;
                tracks.tracks[2 * i + 1] = uv.y as f32;
            }
            if !(3..7).contains(&f) {
                placed[f * n] = Placed::Triangulated(x(f), 2);
            }
            // Garbage positions of the hidden entries.
            for p in 0..n {
                let i = (2 * t + f) * n + p;
                tracks.tracks[2 * i] = -100.0;
                tracks.tracks[2 * i + 1] = 500.0;
            }
        }
        let before = tracks.clone();
        let moved = place_hidden(&mut tracks, &cameras, &placed, &HiddenParams::default());
        assert_eq!(moved, t, "view 2 of point 0 at every frame");
        for f in 0..t {
            let i = (2 * t + f) * n;
            let (uv, _) = cameras.at(2, f).project(x(f)).unwrap();
            let got = DVec2::new(tracks.tracks[2 * i] as f64, tracks.tracks[2 * i + 1] as f64);
            assert!((got - uv).length() < 1e-3, "frame {f}: {got} vs {uv}");
            // Confident entries and the point without 3D stay as they were.
            for j in [i + 1, (2 * t + f) * n + 1, f * n, (t + f) * n] {
                assert_eq!(tracks.tracks[2 * j], before.tracks[2 * j], "entry {j}");
            }
        }
        // No bridge and a window of one frame: only the frames next to a
        // sample (3 and 6) are reached, the middle of the gap keeps garbage.
        let mut held = before.clone();
        let params = HiddenParams {
            bridge: false,
            trajectory: TrajectoryParams {
                half_window: 1,
                max_extrapolation: 0,
                robust_rounds: 0,
            },
            ..HiddenParams::default()
        };
        assert_eq!(place_hidden(&mut held, &cameras, &placed, &params), 8);
        for f in [4, 5] {
            assert_eq!(held.tracks[2 * ((2 * t + f) * n)], -100.0);
        }
    }

    #[test]
    fn bridging_interpolates_and_holds() {
        let mut x = vec![
            None,
            Some(DVec3::X),
            None,
            None,
            Some(DVec3::new(4.0, 0.0, 3.0)),
            None,
        ];
        bridge_gaps(&mut x);
        let want = [
            DVec3::X,
            DVec3::X,
            DVec3::new(2.0, 0.0, 1.0),
            DVec3::new(3.0, 0.0, 2.0),
            DVec3::new(4.0, 0.0, 3.0),
            DVec3::new(4.0, 0.0, 3.0),
        ];
        for (k, w) in want.iter().enumerate() {
            assert!((x[k].unwrap() - *w).length() < 1e-12, "frame {k}");
        }
        let mut none: Vec<Option<DVec3>> = vec![None; 3];
        bridge_gaps(&mut none);
        assert!(none.iter().all(|y| y.is_none()));
    }

    #[test]
    fn no_samples_no_estimates() {
        let out = smooth_trajectory(&[None; 5], &TrajectoryParams::default());
        assert!(out.iter().all(|x| x.is_none()));
    }
}
