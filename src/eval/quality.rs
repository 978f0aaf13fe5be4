//! The fixed evaluation set of the no-weights tracker and its benchmark:
//! per-view Lucas-Kanade against Lucas-Kanade with triangulation, scored
//! with the TAP-Vid metrics of [`crate::eval`] on [`crate::synth`] scenes.
//!
//! The set is [`EVAL_SEEDS`] with [`eval_params`]: 4 views, 24 frames,
//! 256x256, 256 points, static cameras, the generator's defaults otherwise.

use crate::error::{Error, Result};
use crate::geometry::refine::RefineParams;
use crate::klt::KltParams;
use crate::scene::Tracks;
use crate::synth::{generate, SynthParams, SynthScene};
use crate::tracker::{
    Klt, KltWindowTriangulated, NoObserver, PointTracker, TrackOptions, Triangulated,
};

use super::{evaluate, EvalInput, MetricOptions, Metrics};

/// Seeds of the evaluation scenes.
pub const EVAL_SEEDS: [u64; 8] = [101, 202, 303, 404, 505, 606, 707, 808];

/// Generator parameters of the evaluation scene with `seed`.
pub fn eval_params(seed: u64) -> SynthParams {
    SynthParams {
        seed,
        views: 4,
        frames: 24,
        height: 256,
        width: 256,
        points: 256,
        ..SynthParams::default()
    }
}

/// A tracking method of the benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Lucas-Kanade in each view on its own.
    PerView,
    /// Lucas-Kanade, then triangulation on the final tracks.
    TriangulateFinal,
    /// Lucas-Kanade with triangulation after each window of frames.
    TriangulateWindow(usize),
}

impl Method {
    /// A short label for tables.
    pub fn label(&self) -> String {
        match self {
            Method::PerView => "LK (per view)".into(),
            Method::TriangulateFinal => "LK + triangulation (final)".into(),
            Method::TriangulateWindow(w) => format!("LK + triangulation (window {w})"),
        }
    }

    /// The method as a tracker.
    pub fn tracker(&self, klt: &KltParams, refine: &RefineParams) -> Box<dyn PointTracker> {
        let per_view = Klt {
            params: klt.clone(),
        };
        match *self {
            Method::PerView => Box::new(per_view),
            Method::TriangulateFinal => Box::new(Triangulated {
                inner: per_view,
                params: *refine,
            }),
            Method::TriangulateWindow(window) => Box::new(KltWindowTriangulated {
                klt: klt.clone(),
                params: *refine,
                window,
            }),
        }
    }
}

/// Scores `tracks` against a generated scene's ground truth (all views
/// pooled; MV-TAP protocol, 256x256 grid, `visibility * confidence > 0.6`).
pub fn score(s: &SynthScene, tracks: &Tracks) -> Result<Metrics> {
    let p = &s.params;
    let input = EvalInput {
        views: p.views,
        frames: p.frames,
        points: p.points,
        width: p.width as f64,
        height: p.height as f64,
        queries: &s.queries,
        gt_tracks: &s.gt_tracks,
        gt_visible: &s.gt_visibility,
        pred_tracks: &tracks.tracks,
        pred_visibility: &tracks.visibility,
        pred_confidence: Some(&tracks.confidence),
    };
    evaluate(&input, &MetricOptions::default()).map_err(|e| Error::Input(format!("eval: {e}")))
}

/// One row of the quality table: a method's metrics, mean over scenes.
#[derive(Debug, Clone)]
pub struct QualityRow {
    /// The method.
    pub method: Method,
    /// Mean metrics over the scenes.
    pub metrics: Metrics,
    /// Seconds spent tracking, all scenes.
    pub seconds: f64,
}

/// Generates the scenes of `seeds` and scores every method on each.
pub fn benchmark(
    seeds: &[u64],
    methods: &[Method],
    klt: &KltParams,
    refine: &RefineParams,
) -> Result<Vec<QualityRow>> {
    let mut per: Vec<(Vec<Metrics>, f64)> = vec![(Vec::new(), 0.0); methods.len()];
    for &seed in seeds {
        let s = generate(&eval_params(seed)).map_err(|e| Error::Input(e.to_string()))?;
        let scene = s.scene();
        for (k, m) in methods.iter().enumerate() {
            let start = std::time::Instant::now();
            let tracks =
                m.tracker(klt, refine)
                    .track(&scene, &TrackOptions::default(), &mut NoObserver)?;
            per[k].1 += start.elapsed().as_secs_f64();
            per[k].0.push(score(&s, &tracks)?);
        }
    }
    methods
        .iter()
        .zip(per)
        .map(|(&method, (ms, seconds))| {
            Ok(QualityRow {
                method,
                metrics: Metrics::mean(&ms).ok_or_else(|| Error::Input("no scenes".into()))?,
                seconds,
            })
        })
        .collect()
}

/// The table as Markdown: AJ, delta_avg, OA, delta_occ in percent.
pub fn markdown_table(rows: &[QualityRow]) -> String {
    let mut s = String::from("| method | AJ | delta_avg | OA | delta_occ | time (s) |\n| --- | --- | --- | --- | --- | --- |\n");
    for r in rows {
        let m = &r.metrics;
        s += &format!(
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
            r.method.label(),
            100.0 * m.average_jaccard,
            100.0 * m.average_pts_within_thresh,
            100.0 * m.occlusion_accuracy,
            100.0 * m.occluded_pts_within_thresh,
            r.seconds
        );
    }
    s
}

/// Accuracy of [`crate::lift::lift_queries`] (epipolar search) from view 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiftAccuracy {
    /// (point, view) pairs visible in the target at the query frame.
    pub targets: usize,
    /// Of those, the lifted ones.
    pub lifted: usize,
    /// Share of lifted queries within 2 px of the truth.
    pub within2: f64,
    /// Share within 8 px.
    pub within8: f64,
}

/// Lifts view 0's queries of each scene and scores them against the
/// ground truth at the query frame (targets where the point is visible).
pub fn lift_accuracy(seeds: &[u64]) -> Result<LiftAccuracy> {
    let (mut targets, mut lifted, mut w2, mut w8) = (0usize, 0usize, 0usize, 0usize);
    for &seed in seeds {
        let s = generate(&eval_params(seed)).map_err(|e| Error::Input(e.to_string()))?;
        let scene = s.scene();
        let (out, _) =
            crate::lift::lift_queries(&scene, 0, None, &crate::lift::LiftParams::default())?;
        let (v, t, n) = (scene.views, scene.frames, scene.points);
        for p in 0..n {
            let tq = scene.queries[p * 3] as usize;
            if tq >= t {
                continue;
            }
            for vi in 1..v {
                let i = (vi * t + tq) * n + p;
                if !s.gt_visibility[i] {
                    continue;
                }
                targets += 1;
                let q = &out.queries[(vi * n + p) * 3..][..3];
                if (q[0] as usize) < t {
                    lifted += 1;
                    let e = ((q[1] - s.gt_tracks[2 * i]).powi(2)
                        + (q[2] - s.gt_tracks[2 * i + 1]).powi(2))
                    .sqrt();
                    w2 += (e <= 2.0) as usize;
                    w8 += (e <= 8.0) as usize;
                }
            }
        }
    }
    let share = |k: usize| {
        if lifted > 0 {
            k as f64 / lifted as f64
        } else {
            f64::NAN
        }
    };
    Ok(LiftAccuracy {
        targets,
        lifted,
        within2: share(w2),
        within8: share(w8),
    })
}
