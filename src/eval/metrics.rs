//! TAP-Vid metrics under the MV-TAP evaluation protocol.
//!
//! The protocol, per scene:
//!
//! * ground-truth and predicted (x, y) pixel coordinates are rescaled from the
//!   scene's `width x height` grid to a `256 x 256` grid (the multiplication
//!   is done in float32, as the reference does);
//! * a prediction counts as visible when `visibility * confidence > 0.6`
//!   (float32 product and comparison; the threshold is configurable);
//! * a point is evaluated in the frames strictly after its query frame (the
//!   query frame is rounded half-to-even); a query frame `>= T` marks a point
//!   never seen in that view, and it is evaluated nowhere;
//! * all views are pooled: every count runs over (view, frame, point);
//! * counts are turned into ratios in float64.
//!
//! Shapes use `V` views, `T` frames and `N` points, all arrays row-major.

use serde::{Deserialize, Serialize};

/// PCK thresholds of TAP-Vid, in pixels of the 256x256 evaluation grid.
pub const THRESHOLDS: [u32; 5] = [1, 2, 4, 8, 16];

/// Fractions of tracks kept by the occlusion-frequency subsets, in percent.
pub const OCCLUSION_SUBSETS: [u32; 4] = [25, 50, 75, 100];

/// Errors in the inputs of [`evaluate`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// An array does not have the length its shape implies.
    #[error(
        "`{name}` has {found} elements, expected {expected} for V={views}, T={frames}, N={points}"
    )]
    Length {
        /// The array (`queries`, `gt_tracks`, ...).
        name: &'static str,
        /// Elements its shape implies.
        expected: usize,
        /// Elements given.
        found: usize,
        /// Views V.
        views: usize,
        /// Frames T.
        frames: usize,
        /// Points N.
        points: usize,
    },
    /// A query frame is NaN or infinite (the reference's integer cast of such
    /// a value is undefined, so it is refused).
    #[error("query of view {view}, point {point} has a non-finite frame {frame}")]
    NonFiniteQuery {
        /// The view.
        view: usize,
        /// The point.
        point: usize,
        /// The query frame given.
        frame: f32,
    },
    /// The image grid or the evaluation grid is empty or not finite.
    #[error("image size {width}x{height} (width x height) is not positive")]
    ImageSize {
        /// Width in pixels.
        width: f64,
        /// Height in pixels.
        height: f64,
    },
    /// The visibility threshold is not finite.
    #[error("visibility threshold {0} is not finite")]
    Threshold(f32),
}

/// The MV-TAP evaluation's rule: a prediction is visible when
/// visibility x confidence exceeds this.
pub const VISIBLE_THRESHOLD: f32 = 0.6;

/// Protocol settings; [`Default`] is the MV-TAP evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricOptions {
    /// A prediction is visible when `visibility * confidence > visibility_threshold`
    /// (float32 arithmetic). Default 0.6.
    pub visibility_threshold: f32,
    /// Evaluation grid (width, height) in pixels the coordinates are rescaled
    /// to before thresholds apply. Default (256, 256).
    pub resolution: (f32, f32),
}

impl Default for MetricOptions {
    fn default() -> Self {
        Self {
            visibility_threshold: VISIBLE_THRESHOLD,
            resolution: (256.0, 256.0),
        }
    }
}

/// Ground truth and prediction of one scene, borrowed as flat row-major slices.
#[derive(Debug, Clone, Copy)]
pub struct EvalInput<'a> {
    /// Number of views V.
    pub views: usize,
    /// Number of frames T.
    pub frames: usize,
    /// Number of points N.
    pub points: usize,
    /// Width of the pixel grid the coordinates below are in (px).
    pub width: f64,
    /// Height of that pixel grid (px).
    pub height: f64,
    /// (V, N, 3) queries as (t, x, y): frame index (float) and pixels.
    /// A frame `>= T` means the point is never seen in that view.
    pub queries: &'a [f32],
    /// (V, T, N, 2) ground-truth (x, y) in pixels.
    pub gt_tracks: &'a [f32],
    /// (V, T, N) ground-truth visibility.
    pub gt_visible: &'a [bool],
    /// (V, T, N, 2) predicted (x, y) in pixels.
    pub pred_tracks: &'a [f32],
    /// (V, T, N) predicted visibility probability.
    pub pred_visibility: &'a [f32],
    /// (V, T, N) predicted confidence probability; `None` counts as 1.
    pub pred_confidence: Option<&'a [f32]>,
}

/// The metrics of one scene (or their mean over scenes), as fractions in
/// [0, 1]. A ratio with an empty denominator is NaN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Fraction of evaluated (view, frame, point) entries whose predicted
    /// occlusion equals the ground truth.
    pub occlusion_accuracy: f64,
    /// PCK at 1, 2, 4, 8, 16 px among ground-truth-visible entries.
    pub pts_within: [f64; 5],
    /// Jaccard at 1, 2, 4, 8, 16 px.
    pub jaccard: [f64; 5],
    /// Mean of `pts_within` (delta_avg).
    pub average_pts_within_thresh: f64,
    /// Mean of `jaccard` (AJ).
    pub average_jaccard: f64,
    /// PCK at 1, 2, 4, 8, 16 px among ground-truth-occluded entries whose
    /// ground-truth position lies inside the image (not in the reference).
    pub occluded_pts_within: [f64; 5],
    /// Mean of `occluded_pts_within` (delta_occ).
    pub occluded_pts_within_thresh: f64,
}

impl Metrics {
    /// The metrics as (key, value) pairs with the reference's key names, plus
    /// `occluded_pts_within_{t}` and `occluded_pts_within_thresh`.
    pub fn entries(&self) -> Vec<(String, f64)> {
        let mut out = vec![
            ("average_jaccard".to_string(), self.average_jaccard),
            (
                "average_pts_within_thresh".to_string(),
                self.average_pts_within_thresh,
            ),
            ("occlusion_accuracy".to_string(), self.occlusion_accuracy),
        ];
        for (i, t) in THRESHOLDS.iter().enumerate() {
            out.push((format!("pts_within_{t}"), self.pts_within[i]));
        }
        for (i, t) in THRESHOLDS.iter().enumerate() {
            out.push((format!("jaccard_{t}"), self.jaccard[i]));
        }
        out.push((
            "occluded_pts_within_thresh".to_string(),
            self.occluded_pts_within_thresh,
        ));
        for (i, t) in THRESHOLDS.iter().enumerate() {
            out.push((
                format!("occluded_pts_within_{t}"),
                self.occluded_pts_within[i],
            ));
        }
        out
    }

    /// A flat JSON object with the keys of [`Metrics::entries`]; NaN is `null`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut map = serde_json::Map::new();
        for (k, v) in self.entries() {
            map.insert(k, json_number(v));
        }
        serde_json::Value::Object(map)
    }

    /// Field-wise mean over `items`, skipping NaN values per field (a scene
    /// with no entry for a ratio does not count towards that ratio's mean).
    /// `None` when `items` is empty.
    pub fn mean(items: &[Metrics]) -> Option<Metrics> {
        if items.is_empty() {
            return None;
        }
        let m = |f: &dyn Fn(&Metrics) -> f64| nan_mean(items.iter().map(f));
        let arr = |f: &dyn Fn(&Metrics) -> [f64; 5]| {
            let mut out = [0.0; 5];
            for (i, o) in out.iter_mut().enumerate() {
                *o = nan_mean(items.iter().map(|x| f(x)[i]));
            }
            out
        };
        Some(Metrics {
            occlusion_accuracy: m(&|x| x.occlusion_accuracy),
            pts_within: arr(&|x| x.pts_within),
            jaccard: arr(&|x| x.jaccard),
            average_pts_within_thresh: m(&|x| x.average_pts_within_thresh),
            average_jaccard: m(&|x| x.average_jaccard),
            occluded_pts_within: arr(&|x| x.occluded_pts_within),
            occluded_pts_within_thresh: m(&|x| x.occluded_pts_within_thresh),
        })
    }
}

/// A JSON number, or `null` for NaN and infinities.
pub(crate) fn json_number(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v)
        .map(serde_json::Value::Number)
        .unwrap_or(serde_json::Value::Null)
}

fn nan_mean(values: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values.filter(|v| !v.is_nan()) {
        sum += v;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Metrics of a scene on all its tracks and on the occlusion-frequency subsets.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneReport {
    /// Every track (the reference's numbers plus delta_occ).
    pub all: Metrics,
    /// `(percent, metrics)` for each entry of [`OCCLUSION_SUBSETS`]: the
    /// metrics restricted to the top `percent`% of tracks by number of
    /// ground-truth visibility transitions.
    pub by_occlusion_frequency: Vec<(u32, Metrics)>,
}

impl SceneReport {
    /// JSON: the flat metrics of [`Metrics::to_json`] plus an object
    /// `by_occlusion_frequency` with keys `top_25` .. `top_100`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut value = self.all.to_json();
        let mut subsets = serde_json::Map::new();
        for (p, m) in &self.by_occlusion_frequency {
            subsets.insert(format!("top_{p}"), m.to_json());
        }
        if let serde_json::Value::Object(map) = &mut value {
            map.insert(
                "by_occlusion_frequency".to_string(),
                serde_json::Value::Object(subsets),
            );
        }
        value
    }

    /// Field-wise NaN-skipping mean of reports (see [`Metrics::mean`]).
    pub fn mean(items: &[SceneReport]) -> Option<SceneReport> {
        let all = Metrics::mean(&items.iter().map(|r| r.all.clone()).collect::<Vec<_>>())?;
        let mut by = Vec::new();
        for (i, p) in OCCLUSION_SUBSETS.iter().enumerate() {
            let subset: Vec<Metrics> = items
                .iter()
                .filter_map(|r| r.by_occlusion_frequency.get(i).map(|(_, m)| m.clone()))
                .collect();
            if let Some(m) = Metrics::mean(&subset) {
                by.push((*p, m));
            }
        }
        Some(SceneReport {
            all,
            by_occlusion_frequency: by,
        })
    }
}

/// Per-entry facts shared by all metric computations of a scene.
struct Prepared {
    v: usize,
    t: usize,
    n: usize,
    /// (V, N): first evaluated frame (query frame + 1), or `usize::MAX` when
    /// the point is never evaluated in that view.
    first_eval: Vec<usize>,
    /// (V, T, N) squared distance on the evaluation grid (float32, NaN allowed).
    dist2: Vec<f32>,
    /// (V, T, N) predicted visible.
    pred_visible: Vec<bool>,
    /// (V, T, N) ground truth inside the image.
    inside: Vec<bool>,
}

fn check_len(
    name: &'static str,
    found: usize,
    per: usize,
    input: &EvalInput<'_>,
    with_frames: bool,
) -> Result<(), MetricsError> {
    let expected = input.views * if with_frames { input.frames } else { 1 } * input.points * per;
    if found != expected {
        return Err(MetricsError::Length {
            name,
            expected,
            found,
            views: input.views,
            frames: input.frames,
            points: input.points,
        });
    }
    Ok(())
}

fn prepare(input: &EvalInput<'_>, options: &MetricOptions) -> Result<Prepared, MetricsError> {
    check_len("queries", input.queries.len(), 3, input, false)?;
    check_len("gt_tracks", input.gt_tracks.len(), 2, input, true)?;
    check_len("gt_visible", input.gt_visible.len(), 1, input, true)?;
    check_len("pred_tracks", input.pred_tracks.len(), 2, input, true)?;
    check_len(
        "pred_visibility",
        input.pred_visibility.len(),
        1,
        input,
        true,
    )?;
    if let Some(c) = input.pred_confidence {
        check_len("pred_confidence", c.len(), 1, input, true)?;
    }
    let (w, h) = (input.width, input.height);
    if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
        return Err(MetricsError::ImageSize {
            width: w,
            height: h,
        });
    }
    let (ow, oh) = options.resolution;
    if !(ow.is_finite() && oh.is_finite() && ow > 0.0 && oh > 0.0) {
        return Err(MetricsError::ImageSize {
            width: ow as f64,
            height: oh as f64,
        });
    }
    if !options.visibility_threshold.is_finite() {
        return Err(MetricsError::Threshold(options.visibility_threshold));
    }
    let (v, t, n) = (input.views, input.frames, input.points);

    let mut first_eval = vec![usize::MAX; v * n];
    for vi in 0..v {
        for ni in 0..n {
            let frame = input.queries[(vi * n + ni) * 3];
            if !frame.is_finite() {
                return Err(MetricsError::NonFiniteQuery {
                    view: vi,
                    point: ni,
                    frame,
                });
            }
            let q = frame.round_ties_even();
            if q >= t as f32 {
                continue;
            }
            // Negative query frames are clipped to 0, as the reference does.
            let q = if q < 0.0 { 0 } else { q as usize };
            first_eval[vi * n + ni] = q + 1;
        }
    }

    // Scale factors of the evaluation grid, float32 as in the reference.
    let sx = ow / (w as f32);
    let sy = oh / (h as f32);
    let total = v * t * n;
    let mut dist2 = vec![0f32; total];
    let mut pred_visible = vec![false; total];
    let mut inside = vec![false; total];
    for i in 0..total {
        let (gx, gy) = (input.gt_tracks[2 * i] * sx, input.gt_tracks[2 * i + 1] * sy);
        let (px, py) = (
            input.pred_tracks[2 * i] * sx,
            input.pred_tracks[2 * i + 1] * sy,
        );
        let (dx, dy) = (px - gx, py - gy);
        dist2[i] = dx * dx + dy * dy;
        let conf = input.pred_confidence.map_or(1.0, |c| c[i]);
        pred_visible[i] = input.pred_visibility[i] * conf > options.visibility_threshold;
        let (x, y) = (
            input.gt_tracks[2 * i] as f64,
            input.gt_tracks[2 * i + 1] as f64,
        );
        inside[i] = x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0;
    }
    Ok(Prepared {
        v,
        t,
        n,
        first_eval,
        dist2,
        pred_visible,
        inside,
    })
}

fn ratio(num: u64, den: u64) -> f64 {
    num as f64 / den as f64
}

/// Metrics over the tracks `(view, point)` for which `keep[view * N + point]`.
fn metrics_over(p: &Prepared, gt_visible: &[bool], keep: &[bool]) -> Metrics {
    let mut evaluated = 0u64;
    let mut occ_correct = 0u64;
    let mut visible = 0u64;
    let mut occluded_inside = 0u64;
    let mut within = [0u64; 5];
    let mut true_pos = [0u64; 5];
    let mut false_pos = [0u64; 5];
    let mut occ_within = [0u64; 5];
    let limits: [f32; 5] = THRESHOLDS.map(|t| (t * t) as f32);
    for vi in 0..p.v {
        for ni in 0..p.n {
            let track = vi * p.n + ni;
            if !keep[track] {
                continue;
            }
            let start = p.first_eval[track];
            if start >= p.t {
                continue;
            }
            for ti in start..p.t {
                let i = (vi * p.t + ti) * p.n + ni;
                let gt_vis = gt_visible[i];
                let pred_vis = p.pred_visible[i];
                evaluated += 1;
                if gt_vis == pred_vis {
                    occ_correct += 1;
                }
                let d2 = p.dist2[i];
                if gt_vis {
                    visible += 1;
                } else if p.inside[i] {
                    occluded_inside += 1;
                }
                for (k, &lim) in limits.iter().enumerate() {
                    let close = d2 < lim;
                    if gt_vis && close {
                        within[k] += 1;
                        if pred_vis {
                            true_pos[k] += 1;
                        }
                    }
                    if pred_vis && (!gt_vis || !close) {
                        false_pos[k] += 1;
                    }
                    if !gt_vis && p.inside[i] && close {
                        occ_within[k] += 1;
                    }
                }
            }
        }
    }
    let pts_within = within.map(|c| ratio(c, visible));
    let mut jaccard = [0.0; 5];
    for k in 0..5 {
        jaccard[k] = ratio(true_pos[k], visible + false_pos[k]);
    }
    let occluded_pts_within = occ_within.map(|c| ratio(c, occluded_inside));
    Metrics {
        occlusion_accuracy: ratio(occ_correct, evaluated),
        average_pts_within_thresh: pts_within.iter().sum::<f64>() / 5.0,
        average_jaccard: jaccard.iter().sum::<f64>() / 5.0,
        occluded_pts_within_thresh: occluded_pts_within.iter().sum::<f64>() / 5.0,
        pts_within,
        jaccard,
        occluded_pts_within,
    }
}

/// The metrics of one scene, every track pooled over views (the reference's
/// numbers plus delta_occ).
pub fn evaluate(input: &EvalInput<'_>, options: &MetricOptions) -> Result<Metrics, MetricsError> {
    let p = prepare(input, options)?;
    let keep = vec![true; p.v * p.n];
    Ok(metrics_over(&p, input.gt_visible, &keep))
}

/// Number of ground-truth visibility changes between consecutive frames of
/// each track, (V, N) row-major. `gt_visible` is (V, T, N).
pub(crate) fn visibility_transitions(
    gt_visible: &[bool],
    views: usize,
    frames: usize,
    points: usize,
) -> Vec<usize> {
    let mut out = vec![0usize; views * points];
    if gt_visible.len() != views * frames * points {
        return out;
    }
    for vi in 0..views {
        for ti in 1..frames {
            for ni in 0..points {
                let a = gt_visible[(vi * frames + ti - 1) * points + ni];
                let b = gt_visible[(vi * frames + ti) * points + ni];
                if a != b {
                    out[vi * points + ni] += 1;
                }
            }
        }
    }
    out
}

/// The metrics of one scene on all tracks and on the occlusion-frequency
/// subsets.
///
/// A track is one (view, point) pair with a query frame `< T`. Tracks are
/// ranked by their number of ground-truth visibility transitions over all T
/// frames, most first, ties broken by (view, point) index; the subset for
/// `p`% keeps the first `ceil(p / 100 * tracks)` of them.
pub fn evaluate_scene(
    input: &EvalInput<'_>,
    options: &MetricOptions,
) -> Result<SceneReport, MetricsError> {
    let p = prepare(input, options)?;
    let all_keep = vec![true; p.v * p.n];
    let all = metrics_over(&p, input.gt_visible, &all_keep);
    let transitions = visibility_transitions(input.gt_visible, p.v, p.t, p.n);
    let mut ranked: Vec<usize> = (0..p.v * p.n).filter(|&i| p.first_eval[i] < p.t).collect();
    // Stable sort: equal counts keep (view, point) order.
    ranked.sort_by(|&a, &b| transitions[b].cmp(&transitions[a]));
    let mut by = Vec::new();
    for pct in OCCLUSION_SUBSETS {
        let count = (ranked.len() * pct as usize).div_ceil(100);
        let mut keep = vec![false; p.v * p.n];
        for &i in &ranked[..count] {
            keep[i] = true;
        }
        by.push((pct, metrics_over(&p, input.gt_visible, &keep)));
    }
    Ok(SceneReport {
        all,
        by_occlusion_frequency: by,
    })
}
