//! Knowing when a point is hidden: the occlusion model of the weight-free
//! tracker (Lucas-Kanade + triangulation).
//!
//! Per (view, frame, point) entry, [`features::compute`] gathers
//! photometric evidence (Lucas-Kanade's forward-backward error and
//! appearance checks, the NCC of the patch at the final position against
//! the query's patch and against the point's patches in the other views
//! that see it — NCC is invariant to gain and offset, so illumination
//! changes cancel), geometric evidence (whether the point was triangulated
//! from this view, how far Lucas-Kanade's own estimate is from the
//! reprojection of the point's 3D position, and a sparse z-buffer: the
//! other confidently visible points near its projection, and whether they
//! are nearer the camera) and the tracker's history. A logistic model
//! turns them into a per-frame probability of "visible"; a two-state
//! hidden Markov model per (view, point) over time ([`hmm::smooth`])
//! makes occlusion a state that persists; a last logistic (Platt) step
//! calibrates the smoothed probability.
//!
//! The output is a probability: `visibility` holds P(visible) and
//! `confidence` is 1 on the entries the model decides, so the MV-TAP rule
//! `visibility x confidence > 0.6` reads "more than 60% likely visible".
//! The numbers of [`OcclusionModel::fitted`] come from [`fit`] on
//! generated scenes whose seeds are disjoint from the evaluation's
//! (`mvtap quality --fit` reproduces them; docs/klt.md lists them).

pub(crate) mod causal;
pub mod features;
pub mod fit;
pub mod hmm;

use crate::error::{Error, Result};
use crate::geometry::refine::{refine_with_points, Placed, RefineParams};
use crate::geometry::trajectory::{place_hidden, HiddenParams};
use crate::geometry::SceneCameras;
use crate::klt::{track_klt_evidence, KltEvidence, KltParams};
use crate::scene::{Scene, Tracks};
use features::{Inputs, FEATURES};
use fit::{logistic, logit, sigmoid};

/// The fitted numbers of the occlusion model (JSON through serde, as
/// `mvtap quality --fit --fit-out` writes and `mvtap track
/// --occlusion-model` reads).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OcclusionModel {
    /// Logistic weights of [`features::FEATURE_NAMES`] (weight 0: bias).
    pub weights: [f64; FEATURES],
    /// Share of visible entries in the fitting data: the prior the
    /// per-frame probabilities are divided by to become likelihoods.
    pub prior: f64,
    /// Probability that an entry keeps its state from one frame to the next.
    pub stay: f64,
    /// Platt calibration of the smoothed probability:
    /// `sigmoid(a * logit(p) + b)` with `[a, b]`.
    pub calibration: [f64; 2],
}

impl OcclusionModel {
    /// The model fitted on `mvtap::eval::quality::SceneSet::Fit` (both
    /// generator configurations, with and without cast shadows, with
    /// shadows and photograph-like textures, and queried at random frames;
    /// see docs/klt.md).
    pub fn fitted() -> Self {
        Self {
            weights: [
                1.9885, 0.0886, 0.6489, -0.1305, -0.9052, 0.0875, -0.4315, 0.1917, 0.7385, -0.1374,
                1.1196, -0.8216, -0.0856, -0.6639, -2.3152, 0.1519, -0.5497, 1.1984, -0.2716,
                1.0637, -0.2874,
            ],
            prior: 0.6523,
            stay: 0.8,
            calibration: [0.4561, 0.667],
        }
    }

    /// Checks that every number is finite and the probabilities are in (0, 1).
    pub fn validate(&self) -> Result<()> {
        let ok = self.weights.iter().all(|w| w.is_finite())
            && self.calibration.iter().all(|w| w.is_finite())
            && self.prior > 0.0
            && self.prior < 1.0
            && self.stay > 0.0
            && self.stay < 1.0;
        if ok {
            Ok(())
        } else {
            Err(Error::Input(format!(
                "occlusion model out of range: {self:?}"
            )))
        }
    }

    /// Per-frame probability of visible from one feature vector.
    pub fn frame_probability(&self, x: &[f32; FEATURES]) -> f64 {
        sigmoid(
            x.iter()
                .zip(&self.weights)
                .map(|(&a, b)| a as f64 * b)
                .sum(),
        )
    }

    /// The Platt calibration of a smoothed (or filtered) probability.
    pub fn calibrated(&self, p: f64) -> f64 {
        sigmoid(self.calibration[0] * logit(p) + self.calibration[1])
    }

    /// The online counterpart of the smoothing: a causal filter (the
    /// forward pass alone) with the same prior and stay probability.
    pub fn forward_filter(&self) -> hmm::ForwardFilter {
        hmm::ForwardFilter::new(self.prior, self.stay)
    }

    /// Calibrated, smoothed probabilities of visible `[V][T][N]` (0 where
    /// `mask` is false) from per-frame probabilities.
    fn smoothed(&self, per_frame: &[f64], mask: &[bool], views: usize, frames: usize) -> Vec<f64> {
        let n = per_frame.len() / (views * frames).max(1);
        let mut out = vec![0.0; per_frame.len()];
        let mut p = vec![0.0; frames];
        let mut pinned = vec![false; frames];
        for v in 0..views {
            for q in 0..n {
                let i = |f: usize| (v * frames + f) * n + q;
                if !(0..frames).any(|f| mask[i(f)]) {
                    continue;
                }
                for f in 0..frames {
                    p[f] = per_frame[i(f)];
                    // The query frame (the one entry of a queried track
                    // the model does not decide) is seen by definition.
                    pinned[f] = !mask[i(f)];
                }
                let s = hmm::smooth(&p, &pinned, self.prior, self.stay);
                for f in 0..frames {
                    if mask[i(f)] {
                        out[i(f)] = self.calibrated(s[f]);
                    }
                }
            }
        }
        out
    }

    /// Replaces the visibility and confidence of `tracks` (the refined
    /// tracks of `inputs`) by the model's probability; positions stay.
    pub fn apply(&self, inputs: &Inputs<'_>, tracks: &mut Tracks) -> Result<()> {
        self.validate()?;
        let s = inputs.scene;
        let (feats, mask) = features::compute(inputs)?;
        let per_frame: Vec<f64> = feats.iter().map(|x| self.frame_probability(x)).collect();
        let prob = self.smoothed(&per_frame, &mask, s.views, s.frames);
        for (i, &m) in mask.iter().enumerate() {
            if m {
                tracks.visibility[i] = prob[i] as f32;
                tracks.confidence[i] = 1.0;
            }
        }
        Ok(())
    }
}

/// The fitting data of one scene: features, mask of modelled entries,
/// ground-truth visibility and which entries the metric evaluates.
#[derive(Debug, Clone)]
pub struct FitScene {
    /// `[V][T][N]` feature vectors.
    pub features: Vec<[f32; FEATURES]>,
    /// Entries the model decides.
    pub mask: Vec<bool>,
    /// Entries the fit counts (evaluated by the metric: after the query frame).
    pub counted: Vec<bool>,
    /// Ground-truth visibility.
    pub visible: Vec<bool>,

    /// Views V.
    pub views: usize,
    /// Frames T.
    pub frames: usize,
}

/// Fits an [`OcclusionModel`] on scenes: the per-frame logistic (L2
/// weight `l2`), then for each `stay` of `stays` the Platt calibration of
/// the smoothed probability; the stay with the least log-loss wins.
pub fn fit_model(scenes: &[FitScene], l2: f64, stays: &[f64]) -> Result<OcclusionModel> {
    let mut rows: Vec<[f64; FEATURES]> = Vec::new();
    let mut labels = Vec::new();
    for s in scenes {
        for i in 0..s.features.len() {
            if s.mask[i] && s.counted[i] {
                rows.push(s.features[i].map(|x| x as f64));
                labels.push(s.visible[i]);
            }
        }
    }
    if rows.is_empty() {
        return Err(Error::Input("occlusion fit: no entries".into()));
    }
    let w = logistic(&rows, &labels, l2);
    let mut weights = [0.0; FEATURES];
    weights.copy_from_slice(&w);
    let prior = labels.iter().filter(|&&b| b).count() as f64 / labels.len() as f64;
    let mut best: Option<(f64, OcclusionModel)> = None;
    for &stay in stays {
        let mut model = OcclusionModel {
            weights,
            prior,
            stay,
            calibration: [1.0, 0.0],
        };
        let mut z = Vec::new();
        let mut y = Vec::new();
        for s in scenes {
            let pf: Vec<f64> = s
                .features
                .iter()
                .map(|x| model.frame_probability(x))
                .collect();
            let sm = model.smoothed(&pf, &s.mask, s.views, s.frames);
            for (i, &q) in sm.iter().enumerate() {
                if s.mask[i] && s.counted[i] {
                    // smoothed() applied the identity calibration.
                    z.push([1.0, logit(q)]);
                    y.push(s.visible[i]);
                }
            }
        }
        let c = logistic(&z, &y, 0.0);
        model.calibration = [c[1], c[0]];
        let loss: f64 = z
            .iter()
            .zip(&y)
            .map(|(x, &t)| {
                let p = sigmoid(c[0] + c[1] * x[1]).clamp(1e-9, 1.0 - 1e-9);
                -(if t { p.ln() } else { (1.0 - p).ln() })
            })
            .sum::<f64>()
            / z.len() as f64;
        if best.as_ref().is_none_or(|(l, _)| loss < *l) {
            best = Some((loss, model));
        }
    }
    best.map(|(_, m)| m)
        .ok_or_else(|| Error::Input("occlusion fit: no stay probabilities".into()))
}

/// Fitting data from a scene's inputs and ground truth `gt_visible`
/// (`[V][T][N]`); an error when a frame cannot be read.
pub fn fit_scene(inputs: &Inputs<'_>, gt_visible: &[bool]) -> Result<FitScene> {
    let s = inputs.scene;
    let (features, mask) = features::compute(inputs)?;
    let (t_n, n) = (s.frames, s.points);
    let counted = (0..mask.len())
        .map(|i| {
            let (v, f, p) = (i / (t_n * n), (i / n) % t_n, i % n);
            let qt = s.queries[(v * n + p) * 3].trunc();
            (f as f32) > qt
        })
        .collect();
    Ok(FitScene {
        features,
        mask,
        counted,
        visible: gt_visible.to_vec(),
        views: s.views,
        frames: s.frames,
    })
}

/// Lucas-Kanade, triangulation and the inputs of the occlusion model for
/// one scene (with cameras).
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The scene's cameras.
    pub cameras: SceneCameras,
    /// Lucas-Kanade's tracks.
    pub lk: Tracks,
    /// Lucas-Kanade's measurements.
    pub evidence: KltEvidence,
    /// The triangulated tracks, the query frames on the queries.
    pub refined: Tracks,
    /// 3D positions `[T][N]`.
    pub placed: Vec<Placed>,
}

impl Prepared {
    /// Tracks `scene` with Lucas-Kanade and refines it by triangulation.
    pub fn run(scene: &Scene<'_>, klt: &KltParams, refine: &RefineParams) -> Result<Self> {
        let cameras = SceneCameras::from_scene(scene)?;
        let (lk, evidence) = track_klt_evidence(scene, klt)?;
        let mut refined = lk.clone();
        let (_, placed) = refine_with_points(
            &mut refined,
            &cameras,
            scene.width,
            scene.height,
            0..scene.frames,
            refine,
        )?;
        refined.pin_queries(&scene.queries);
        Ok(Self {
            cameras,
            lk,
            evidence,
            refined,
            placed,
        })
    }

    /// The model's inputs (the patch radius is Lucas-Kanade's, the
    /// confident threshold the triangulation's).
    pub fn inputs<'a>(
        &'a self,
        scene: &'a Scene<'a>,
        klt: &KltParams,
        refine: &RefineParams,
    ) -> Inputs<'a> {
        Inputs {
            scene,
            cameras: &self.cameras,
            lk: &self.lk,
            evidence: &self.evidence,
            refined: &self.refined,
            placed: &self.placed,
            radius: klt.window / 2,
            confident: refine.confident,
        }
    }
}

/// The second triangulation of [`track_with_occlusion`], from the views
/// whose `visibility * confidence` in `tracks` exceeds `refine.confident`
/// (the occlusion model's): positions move as [`refine_with_points`] moves
/// them (hidden entries to the reprojection of the better 3D point), while
/// visibility and confidence stay those of `tracks`. Returns the 3D
/// positions `[T][N]`.
pub fn retriangulate(
    tracks: &mut Tracks,
    cameras: &SceneCameras,
    width: usize,
    height: usize,
    refine: &RefineParams,
) -> Result<Vec<Placed>> {
    let mut second = tracks.clone();
    let frames = tracks.frames;
    let (_, placed) = refine_with_points(&mut second, cameras, width, height, 0..frames, refine)?;
    tracks.tracks = second.tracks;
    Ok(placed)
}

/// The weight-free tracker with occlusion reasoning: Lucas-Kanade,
/// triangulation, then `model`'s visibility, a second triangulation from
/// the views the model finds visible, and hidden entries moved onto the
/// point's fitted 3D trajectory ([`place_hidden`]); the query frames'
/// entries stay on the queries. The scene needs cameras.
pub fn track_with_occlusion(
    scene: &Scene<'_>,
    klt: &KltParams,
    refine: &RefineParams,
    model: &OcclusionModel,
) -> Result<Tracks> {
    let prep = Prepared::run(scene, klt, refine)?;
    let mut out = prep.refined.clone();
    model.apply(&prep.inputs(scene, klt, refine), &mut out)?;
    {
        let placed = retriangulate(&mut out, &prep.cameras, scene.width, scene.height, refine)?;
        // Then every hidden entry moves to the reprojection of the point's
        // fitted 3D trajectory (robust local-linear in time over its
        // triangulated positions, held beyond them): less noisy than one
        // frame's two-view triangulation, and defined where the point has
        // no 3D position at that frame (the propagation's estimate was
        // worse there on the development seeds, see docs/klt.md).
        place_hidden(
            &mut out,
            &prep.cameras,
            &placed,
            &HiddenParams {
                confident: refine.confident,
                ..HiddenParams::default()
            },
        );
    }
    out.pin_queries(&scene.queries);
    Ok(out)
}
