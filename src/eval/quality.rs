//! The fixed evaluation set of the no-weights tracker and its benchmark:
//! per-view Lucas-Kanade against Lucas-Kanade with triangulation, scored
//! with the TAP-Vid metrics of [`crate::eval`] on [`crate::synth`] scenes.
//!
//! The set is [`EVAL_SEEDS`] with [`eval_params`]: 4 views, 24 frames,
//! 256x256, 256 points, static cameras, the generator's defaults otherwise.
//! The occlusion model ([`crate::occlusion`]) is fitted on [`FIT_SEEDS`]
//! with the same parameters and [`FIT_HELDOUT_CONFIG_SEEDS`] with
//! [`heldout_params`], on as many scenes of each configuration with
//! cast shadows and on fewer with shadows and photograph-like textures
//! (seeds disjoint from both sets); [`HELDOUT_SEEDS`]
//! with [`heldout_params`] is a differently configured held-out set.

use crate::error::{Error, Result};
use crate::geometry::refine::RefineParams;
use crate::klt::KltParams;
use crate::occlusion::{fit_model, fit_scene, FitScene, OcclusionModel, Prepared};
use crate::scene::{Scene, Tracks};
use crate::synth::{generate, QueryMode, SynthParams, SynthScene};
use crate::tracker::{
    open, replay_online, MethodSpec, NoObserver, PointTracker, TrackOptions, Triangulation,
};

use super::{evaluate, EvalInput, MetricOptions, Metrics};

/// Seeds of the evaluation scenes.
pub const EVAL_SEEDS: [u64; 8] = [101, 202, 303, 404, 505, 606, 707, 808];

/// Seeds of the scenes the occlusion model is fitted on with
/// [`eval_params`], disjoint from [`EVAL_SEEDS`] and [`HELDOUT_SEEDS`].
pub const FIT_SEEDS: [u64; 12] = [
    9001, 9002, 9003, 9004, 9005, 9006, 9007, 9008, 9009, 9010, 9011, 9012,
];

/// Seeds of the scenes the occlusion model is also fitted on, with
/// [`heldout_params`] (the held-out configuration, other seeds than
/// [`HELDOUT_SEEDS`]), so that the fit sees both configurations.
pub const FIT_HELDOUT_CONFIG_SEEDS: [u64; 12] = [
    7101, 7102, 7103, 7104, 7105, 7106, 7107, 7108, 7109, 7110, 7111, 7112,
];

/// Seeds of the fitting scenes rendered with cast shadows
/// ([`SynthParams::shadows`]) in the evaluation configuration.
pub const FIT_SHADOW_SEEDS: [u64; 12] = [
    9301, 9302, 9303, 9304, 9305, 9306, 9307, 9308, 9309, 9310, 9311, 9312,
];

/// Seeds of the fitting scenes rendered with cast shadows in the held-out
/// configuration.
pub const FIT_HELDOUT_CONFIG_SHADOW_SEEDS: [u64; 12] = [
    7301, 7302, 7303, 7304, 7305, 7306, 7307, 7308, 7309, 7310, 7311, 7312,
];

/// Seeds of the fitting scenes with photograph-like textures on half the
/// surfaces ([`SynthParams::flat_textures`] 0.5) and cast shadows, in the
/// evaluation configuration.
pub const FIT_FLAT_SEEDS: [u64; 8] = [9401, 9402, 9403, 9404, 9405, 9406, 9407, 9408];

/// The same in the held-out configuration.
pub const FIT_HELDOUT_CONFIG_FLAT_SEEDS: [u64; 8] =
    [7401, 7402, 7403, 7404, 7405, 7406, 7407, 7408];

/// Seeds of the fitting scenes whose query frames are random visible
/// frames ([`QueryMode::Random`]) instead of the first visible one, in the
/// evaluation configuration: users query any frame.
pub const FIT_RANDOM_QUERY_SEEDS: [u64; 8] = [9501, 9502, 9503, 9504, 9505, 9506, 9507, 9508];

/// One part of [`SceneSet::Fit`]: seeds and how they are generated.
#[derive(Debug, Clone, Copy)]
struct FitPart {
    seeds: &'static [u64],
    /// [`heldout_params`] (else [`eval_params`]).
    heldout: bool,
    /// [`SynthParams::shadows`].
    shadows: bool,
    /// [`SynthParams::flat_textures`].
    flat_textures: f64,
    /// [`SynthParams::query_mode`].
    query_mode: QueryMode,
}

impl FitPart {
    const fn new(seeds: &'static [u64], heldout: bool, shadows: bool, flat_textures: f64) -> Self {
        Self {
            seeds,
            heldout,
            shadows,
            flat_textures,
            query_mode: QueryMode::First,
        }
    }

    const fn random_queries(self) -> Self {
        Self {
            query_mode: QueryMode::Random,
            ..self
        }
    }
}

/// The parts of [`SceneSet::Fit`], in order.
const FIT_PARTS: [FitPart; 7] = [
    FitPart::new(&FIT_SEEDS, false, false, 0.0),
    FitPart::new(&FIT_HELDOUT_CONFIG_SEEDS, true, false, 0.0),
    FitPart::new(&FIT_SHADOW_SEEDS, false, true, 0.0),
    FitPart::new(&FIT_HELDOUT_CONFIG_SHADOW_SEEDS, true, true, 0.0),
    FitPart::new(&FIT_FLAT_SEEDS, false, true, 0.5),
    FitPart::new(&FIT_HELDOUT_CONFIG_FLAT_SEEDS, true, true, 0.5),
    FitPart::new(&FIT_RANDOM_QUERY_SEEDS, false, false, 0.0).random_queries(),
];

/// Number of scenes of [`SceneSet::Fit`].
const FIT_SET_LEN: usize = {
    let (mut len, mut i) = (0, 0);
    while i < FIT_PARTS.len() {
        len += FIT_PARTS[i].seeds.len();
        i += 1;
    }
    len
};

/// [`SceneSet::Fit`]'s seeds: the [`FIT_PARTS`] one after the other.
const FIT_SET: [u64; FIT_SET_LEN] = {
    let mut out = [0; FIT_SET_LEN];
    let (mut k, mut part) = (0, 0);
    while part < FIT_PARTS.len() {
        let seeds = FIT_PARTS[part].seeds;
        let mut i = 0;
        while i < seeds.len() {
            out[k] = seeds[i];
            k += 1;
            i += 1;
        }
        part += 1;
    }
    out
};

/// Seeds of the held-out scenes ([`heldout_params`]).
pub const HELDOUT_SEEDS: [u64; 8] = [7001, 7002, 7003, 7004, 7005, 7006, 7007, 7008];

/// Generator parameters of the held-out scene with `seed`: another
/// configuration than the fitting and evaluation scenes — 240x320 frames,
/// 6-14 objects 1.4x larger with textures 1.8x finer, cameras that orbit
/// during the clip, closer and lower (8-14 units, 8-40 degrees), 20-60
/// degrees apart with a narrower field of view (35-55 degrees), harsher
/// light (ambient 0.2), a 15% illumination flicker between frames and
/// views, and 80% of the points on objects.
pub fn heldout_params(seed: u64) -> SynthParams {
    SynthParams {
        seed,
        views: 4,
        frames: 24,
        height: 240,
        width: 320,
        points: 256,
        min_objects: 6,
        max_objects: 14,
        fov_deg: [35.0, 55.0],
        radius: [8.0, 14.0],
        view_spacing_deg: [20.0, 60.0],
        elevation_deg: [8.0, 40.0],
        moving_cameras: true,
        camera_orbit_deg: 30.0,
        ambient: 0.2,
        object_point_fraction: 0.8,
        object_scale: 1.4,
        texture_scale: 1.8,
        flicker: 0.15,
        ..SynthParams::default()
    }
}

/// A set of generated scenes: seeds and the generator parameters per seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneSet {
    /// [`EVAL_SEEDS`] with [`eval_params`].
    Eval,
    /// [`HELDOUT_SEEDS`] with [`heldout_params`].
    Heldout,
    /// The occlusion model's fitting scenes: [`FIT_SEEDS`] with
    /// [`eval_params`], [`FIT_HELDOUT_CONFIG_SEEDS`] with
    /// [`heldout_params`], the same two configurations with cast
    /// shadows ([`FIT_SHADOW_SEEDS`], [`FIT_HELDOUT_CONFIG_SHADOW_SEEDS`])
    /// and with shadows and photograph-like textures ([`FIT_FLAT_SEEDS`],
    /// [`FIT_HELDOUT_CONFIG_FLAT_SEEDS`]), and evaluation-configuration
    /// scenes queried at random frames ([`FIT_RANDOM_QUERY_SEEDS`]).
    Fit,
}

impl SceneSet {
    /// The set's seeds.
    pub fn seeds(&self) -> &'static [u64] {
        match self {
            SceneSet::Eval => &EVAL_SEEDS,
            SceneSet::Heldout => &HELDOUT_SEEDS,
            SceneSet::Fit => &FIT_SET,
        }
    }

    /// The generator parameters of `seed` in this set.
    pub fn params(&self, seed: u64) -> SynthParams {
        match self {
            SceneSet::Heldout => heldout_params(seed),
            SceneSet::Fit => match FIT_PARTS.iter().find(|part| part.seeds.contains(&seed)) {
                Some(part) => SynthParams {
                    shadows: part.shadows,
                    flat_textures: part.flat_textures,
                    query_mode: part.query_mode,
                    ..if part.heldout {
                        heldout_params(seed)
                    } else {
                        eval_params(seed)
                    }
                },
                None => eval_params(seed),
            },
            SceneSet::Eval => eval_params(seed),
        }
    }

    /// A one-line description for the table's header.
    pub fn describe(&self) -> String {
        if *self == SceneSet::Fit {
            let (a, b) = (eval_params(0), heldout_params(0));
            return format!(
                "fitting set: seeds {:?} ({}x{}, evaluation configuration) and {:?} ({}x{}, held-out configuration); the same with cast shadows: {:?} and {:?}; with shadows and photograph-like textures: {:?} and {:?}; queried at random frames: {:?}; {} views, {} frames, {} points",
                FIT_SEEDS, a.height, a.width, FIT_HELDOUT_CONFIG_SEEDS, b.height, b.width, FIT_SHADOW_SEEDS, FIT_HELDOUT_CONFIG_SHADOW_SEEDS, FIT_FLAT_SEEDS, FIT_HELDOUT_CONFIG_FLAT_SEEDS, FIT_RANDOM_QUERY_SEEDS, a.views, a.frames, a.points
            );
        }
        let p = self.params(0);
        format!(
            "{}: seeds {:?}, {} views, {} frames, {}x{} (HxW), {} points",
            match self {
                SceneSet::Eval => "evaluation set",
                SceneSet::Heldout => "held-out set",
                SceneSet::Fit => "fitting set",
            },
            self.seeds(),
            p.views,
            p.frames,
            p.height,
            p.width,
            p.points
        )
    }
}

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
    /// Lucas-Kanade, triangulation on the final tracks and the occlusion
    /// model (the weight-free tracker's default).
    Occlusion,
    /// [`Method::PerView`] online: the scene's frames pushed one at a time
    /// ([`crate::tracker::replay_online`]).
    PerViewOnline,
    /// [`Method::Occlusion`] online: Lucas-Kanade forwards, triangulation
    /// per frame, the occlusion model's causal filter (docs/online.md).
    OcclusionOnline,
}

impl Method {
    /// A short label for tables.
    pub fn label(&self) -> String {
        match self {
            Method::PerView => "LK (per view)".into(),
            Method::TriangulateFinal => "LK + triangulation (final)".into(),
            Method::TriangulateWindow(w) => format!("LK + triangulation (window {w})"),
            Method::Occlusion => "LK + triangulation + occlusion model".into(),
            Method::PerViewOnline => "LK (per view), online".into(),
            Method::OcclusionOnline => "LK + triangulation + occlusion model, online".into(),
        }
    }

    /// Whether the method runs online (frames pushed one at a time).
    pub fn is_online(&self) -> bool {
        matches!(self, Method::PerViewOnline | Method::OcclusionOnline)
    }

    /// The method as the method layer's description (`occlusion`: the
    /// model of [`Method::Occlusion`]), built by [`crate::tracker::open`].
    pub fn spec(
        &self,
        klt: &KltParams,
        refine: &RefineParams,
        occlusion: &OcclusionModel,
    ) -> MethodSpec {
        let triangulation = match *self {
            Method::PerView | Method::PerViewOnline => Triangulation::None,
            Method::TriangulateFinal | Method::Occlusion | Method::OcclusionOnline => {
                Triangulation::Final
            }
            Method::TriangulateWindow(window) => Triangulation::Window(window),
        };
        MethodSpec {
            method: Some(crate::tracker::Method::Klt),
            triangulation: Some(triangulation),
            klt: klt.clone(),
            refine: *refine,
            occlusion: Some(occlusion.clone()),
            no_occlusion: *self == Method::TriangulateFinal,
            ..MethodSpec::default()
        }
    }
}

/// A scene to score: the tracker's input and its ground truth, from the
/// generator ([`LabelledScene::from_synth`]) or from a scene file
/// ([`crate::eval::scene_dir`]).
#[derive(Debug, Clone)]
pub struct LabelledScene<'a> {
    /// A name for messages and temporary files (`seed_101`, a file stem).
    pub name: String,
    /// Frames, queries `(V, N, 3)` as (t, x, y) and cameras.
    pub scene: Scene<'a>,
    /// `(V, T, N, 2)` ground-truth (x, y) in pixels.
    pub gt_tracks: &'a [f32],
    /// `(V, T, N)` ground-truth visibility.
    pub gt_visible: &'a [bool],
}

impl<'a> LabelledScene<'a> {
    /// A generated scene with its ground truth (frames borrowed).
    pub fn from_synth(s: &'a SynthScene) -> Self {
        LabelledScene {
            name: format!("seed_{}", s.params.seed),
            scene: s.scene(),
            gt_tracks: &s.gt_tracks,
            gt_visible: &s.gt_visibility,
        }
    }

    /// Scores `tracks` against the ground truth (all views pooled; MV-TAP
    /// protocol, 256x256 grid, `visibility * confidence > 0.6`).
    pub fn score(&self, tracks: &Tracks) -> Result<Metrics> {
        let sc = &self.scene;
        let input = EvalInput {
            views: sc.views,
            frames: sc.frames,
            points: sc.points,
            width: sc.width as f64,
            height: sc.height as f64,
            queries: &sc.queries,
            gt_tracks: self.gt_tracks,
            gt_visible: self.gt_visible,
            pred_tracks: &tracks.tracks,
            pred_visibility: &tracks.visibility,
            pred_confidence: Some(&tracks.confidence),
        };
        evaluate(&input, &MetricOptions::default())
            .map_err(|e| Error::Input(format!("eval of {}: {e}", self.name)))
    }

    /// Occlusion accuracy of predicting every entry visible: the share of
    /// visible entries among the evaluated ones (a floor for OA).
    pub fn always_visible_oa(&self) -> Result<f64> {
        let sc = &self.scene;
        let n = self.gt_visible.len();
        let all = Tracks {
            tracks: self.gt_tracks.to_vec(),
            visibility: vec![1.0; n],
            confidence: vec![1.0; n],
            views: sc.views,
            frames: sc.frames,
            points: sc.points,
        };
        Ok(self.score(&all)?.occlusion_accuracy)
    }
}

/// Scores `tracks` against a generated scene's ground truth (all views
/// pooled; MV-TAP protocol, 256x256 grid, `visibility * confidence > 0.6`).
pub fn score(s: &SynthScene, tracks: &Tracks) -> Result<Metrics> {
    LabelledScene::from_synth(s).score(tracks)
}

/// One row of the quality table: a method's metrics, mean over scenes.
#[derive(Debug, Clone)]
pub struct QualityRow {
    /// The method's label.
    pub label: String,
    /// Mean metrics over the scenes.
    pub metrics: Metrics,
    /// Seconds spent tracking, all scenes.
    pub seconds: f64,
}

/// A tracker outside this crate (e.g. OpenCV through a script): given a
/// scene, its tracks, or `None` to leave its row out.
pub type External<'a> = dyn FnMut(&LabelledScene<'_>) -> Result<Option<Tracks>> + 'a;

/// The quality table under construction: every method scored on one
/// scene after another ([`QualityTally::add`]), then averaged
/// ([`QualityTally::finish`]). [`benchmark`] feeds it generated scenes,
/// [`crate::eval::scene_dir::benchmark_files`] scene files.
pub struct QualityTally<'m, 'e> {
    methods: &'m [Method],
    klt: &'m KltParams,
    refine: &'m RefineParams,
    occlusion: &'m OcclusionModel,
    external: Option<(String, &'e mut External<'e>)>,
    per: Vec<(Vec<Metrics>, f64)>,
    /// `None` once the external tracker declined a scene.
    ext: Option<(Vec<Metrics>, f64)>,
    always: Vec<f64>,
}

impl<'m, 'e> QualityTally<'m, 'e> {
    /// An empty tally of `methods`, plus `external` (row `label`) when given.
    pub fn new(
        methods: &'m [Method],
        klt: &'m KltParams,
        refine: &'m RefineParams,
        occlusion: &'m OcclusionModel,
        external: Option<(&str, &'e mut External<'e>)>,
    ) -> Self {
        QualityTally {
            methods,
            klt,
            refine,
            occlusion,
            external: external.map(|(l, f)| (l.to_string(), f)),
            per: vec![(Vec::new(), 0.0); methods.len()],
            ext: Some((Vec::new(), 0.0)),
            always: Vec::new(),
        }
    }

    /// Tracks `s` with every method (and the external tracker) and scores it.
    pub fn add(&mut self, s: &LabelledScene<'_>) -> Result<()> {
        self.always.push(s.always_visible_oa()?);
        for (k, m) in self.methods.iter().enumerate() {
            let start = std::time::Instant::now();
            let spec = m.spec(self.klt, self.refine, self.occlusion);
            let tracker = open(&spec, s.scene.has_cameras())?;
            let options = TrackOptions::default();
            let tracks = if m.is_online() {
                replay_online(&tracker, &s.scene, &options)?
            } else {
                tracker.track(&s.scene, &options, &mut NoObserver)?
            };
            self.per[k].1 += start.elapsed().as_secs_f64();
            self.per[k].0.push(s.score(&tracks)?);
        }
        if let Some((_, f)) = self.external.as_mut() {
            let start = std::time::Instant::now();
            match f(s)? {
                Some(tracks) => {
                    if let Some(e) = self.ext.as_mut() {
                        e.1 += start.elapsed().as_secs_f64();
                        e.0.push(s.score(&tracks)?);
                    }
                }
                None => self.ext = None,
            }
        }
        Ok(())
    }

    /// The rows (the external tracker's first, when it answered for every
    /// scene) and the mean OA of "always visible".
    pub fn finish(self) -> Result<(Vec<QualityRow>, f64)> {
        if self.always.is_empty() {
            return Err(Error::Input("quality: no scenes".into()));
        }
        let always = self.always.iter().sum::<f64>() / self.always.len() as f64;
        let mut rows: Vec<QualityRow> = self
            .methods
            .iter()
            .zip(self.per)
            .map(|(method, (ms, seconds))| {
                Ok(QualityRow {
                    label: method.label(),
                    metrics: Metrics::mean(&ms).ok_or_else(|| Error::Input("no scenes".into()))?,
                    seconds,
                })
            })
            .collect::<Result<_>>()?;
        if let (Some((label, _)), Some((ms, seconds))) = (self.external, self.ext) {
            if let Some(metrics) = Metrics::mean(&ms) {
                rows.insert(
                    0,
                    QualityRow {
                        label,
                        metrics,
                        seconds,
                    },
                );
            }
        }
        Ok((rows, always))
    }
}

/// Generates the scenes of `set` (its first `scenes` seeds) and scores
/// every method on each, plus `external` (row `external_label`) when it
/// answers for every scene. Also returns the mean OA of "always visible".
pub fn benchmark<'e>(
    set: SceneSet,
    scenes: usize,
    methods: &[Method],
    klt: &KltParams,
    refine: &RefineParams,
    occlusion: &OcclusionModel,
    external: Option<(&str, &'e mut External<'e>)>,
) -> Result<(Vec<QualityRow>, f64)> {
    let seeds = &set.seeds()[..scenes.min(set.seeds().len())];
    let mut tally = QualityTally::new(methods, klt, refine, occlusion, external);
    for &seed in seeds {
        let s = generate(&set.params(seed)).map_err(|e| Error::Input(e.to_string()))?;
        tally.add(&LabelledScene::from_synth(&s))?;
    }
    tally.finish()
}

/// Fits the occlusion model on the scenes of `set` (its first `scenes`
/// seeds; [`SceneSet::Fit`] for the shipped numbers) with Lucas-Kanade and
/// triangulation settings `klt`, `refine`.
pub fn fit_occlusion(
    set: SceneSet,
    scenes: usize,
    klt: &KltParams,
    refine: &RefineParams,
) -> Result<OcclusionModel> {
    let seeds = &set.seeds()[..scenes.min(set.seeds().len())];
    let mut data = Vec::new();
    for &seed in seeds {
        let s = generate(&set.params(seed)).map_err(|e| Error::Input(e.to_string()))?;
        data.push(fit_data(&s.scene(), &s.gt_visibility, klt, refine)?);
    }
    fit_model(&data, FIT_L2, &FIT_STAYS)
}

/// L2 weight of the occlusion model's logistic fit.
pub const FIT_L2: f64 = 1e-4;
/// Stay probabilities the occlusion fit tries.
pub const FIT_STAYS: [f64; 7] = [0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95];

/// The occlusion model's fitting data of one scene with ground-truth
/// visibility `gt_visible` (`[V][T][N]`).
pub fn fit_data(
    scene: &Scene<'_>,
    gt_visible: &[bool],
    klt: &KltParams,
    refine: &RefineParams,
) -> Result<FitScene> {
    if gt_visible.len() != scene.views * scene.frames * scene.points {
        return Err(Error::Input(format!(
            "occlusion fit: {} ground-truth entries for V={} T={} N={}",
            gt_visible.len(),
            scene.views,
            scene.frames,
            scene.points
        )));
    }
    let prep = Prepared::run(scene, klt, refine)?;
    fit_scene(&prep.inputs(scene, klt, refine), gt_visible)
}

/// Occlusion accuracy of predicting every entry of `s` visible: the share
/// of visible entries among the evaluated ones (a floor for OA).
pub fn always_visible_oa(s: &SynthScene) -> Result<f64> {
    LabelledScene::from_synth(s).always_visible_oa()
}

/// The table as Markdown: AJ, delta_avg, OA, delta_occ in percent.
pub fn markdown_table(rows: &[QualityRow]) -> String {
    let mut s = String::from("| method | AJ | delta_avg | OA | delta_occ | time (s) |\n| --- | --- | --- | --- | --- | --- |\n");
    for r in rows {
        let m = &r.metrics;
        s += &format!(
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
            r.label,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fitting_set_has_every_part_with_its_configuration() {
        let set = SceneSet::Fit;
        assert_eq!(set.seeds().len(), 72);
        assert_eq!(set.seeds()[48..50], [9401, 9402]);
        assert_eq!(set.seeds()[64..66], [9501, 9502]);
        let expect_queried =
            |seed: u64, heldout: bool, shadows: bool, flat_textures: f64, query_mode: QueryMode| {
                let base = if heldout {
                    heldout_params(seed)
                } else {
                    eval_params(seed)
                };
                assert_eq!(
                    set.params(seed),
                    SynthParams {
                        shadows,
                        flat_textures,
                        query_mode,
                        ..base
                    },
                    "seed {seed}"
                );
            };
        let expect = |seed: u64, heldout: bool, shadows: bool, flat_textures: f64| {
            expect_queried(seed, heldout, shadows, flat_textures, QueryMode::First)
        };
        expect(9001, false, false, 0.0);
        expect(7112, true, false, 0.0);
        expect(9306, false, true, 0.0);
        expect(7301, true, true, 0.0);
        expect(9408, false, true, 0.5);
        expect(7401, true, true, 0.5);
        expect_queried(9508, false, false, 0.0, QueryMode::Random);
        assert!(!SceneSet::Eval.params(101).shadows);
        // The occlusion model's time features stop where the fitting
        // scenes end.
        for &seed in set.seeds() {
            let frames = set.params(seed).frames as f32;
            assert_eq!(frames - 1.0, crate::occlusion::features::TIME_CAP_FRAMES);
        }
    }
}
