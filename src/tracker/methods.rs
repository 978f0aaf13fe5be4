//! The trackers that need no weights (KLT, alone or triangulated), the
//! triangulation wrapper around any tracker, and [`open`], which builds
//! the tracker a [`MethodSpec`] names.

use std::ops::Range;
use std::path::PathBuf;

use crate::config::Family;
use crate::error::{Error, Result};
use crate::geometry::refine::{refine_in_place, refine_tracks, RefineParams};
use crate::geometry::SceneCameras;
use crate::klt::{track_klt, track_klt_windowed, KltParams};
use crate::model::Observer;
use crate::occlusion::{track_with_occlusion, OcclusionModel};
use crate::scene::{Scene, Tracks};

use super::online::{OnlineSession, OnlineSetup};
use super::online_weight_free::{self, Stage};
use super::{check_cancel, PointTracker, TrackOptions, Tracker};

/// Pyramidal Lucas-Kanade in each view on its own (no weights, no cameras).
#[derive(Debug, Clone, Default)]
pub struct Klt {
    /// Window, pyramid and forward-backward settings.
    pub params: KltParams,
}

impl PointTracker for Klt {
    fn name(&self) -> &str {
        "klt"
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        _options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        check_cancel(observer)?;
        track_klt(scene, &self.params)
    }

    /// Lucas-Kanade's forward pass, a frame at a time (each frame final
    /// when pushed; see docs/online.md).
    fn online(&self, setup: OnlineSetup, _options: &TrackOptions) -> Result<OnlineSession<'_>> {
        online_weight_free::open(&self.params, Stage::PerView, setup)
    }
}

/// Any tracker followed by triangulation across the views (DLT with
/// RANSAC, reprojected into every view) on its final tracks. The scene
/// needs cameras.
#[derive(Debug, Clone, Default)]
pub struct Triangulated<T> {
    /// The tracker whose output is refined.
    pub inner: T,
    /// Triangulation settings.
    pub params: RefineParams,
}

impl<T: PointTracker> PointTracker for Triangulated<T> {
    fn name(&self) -> &str {
        "triangulated"
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        self.params.validate()?;
        self.params.check_views(scene.views)?;
        SceneCameras::from_scene(scene)?;
        let tracks = self.inner.track(scene, options, observer)?;
        check_cancel(observer)?;
        refine_tracks(&tracks, scene, &self.params)
    }
}

/// Lucas-Kanade with triangulation after each window of `window` frames
/// during tracking (the corrected positions re-seed the tracker), then once
/// more over all frames. The scene needs cameras.
#[derive(Debug, Clone)]
pub struct KltWindowTriangulated {
    /// Lucas-Kanade settings.
    pub klt: KltParams,
    /// Triangulation settings.
    pub params: RefineParams,
    /// Frames per window (at least 1).
    pub window: usize,
}

impl PointTracker for KltWindowTriangulated {
    fn name(&self) -> &str {
        "klt+triangulation (window)"
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        _options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        self.params.validate()?;
        self.params.check_views(scene.views)?;
        let cameras = SceneCameras::from_scene(scene)?;
        if self.window == 0 {
            return Err(Error::Input(
                "refine: the window must be at least 1 frame".into(),
            ));
        }
        check_cancel(observer)?;
        let mut failure = None;
        let mut correct = |tr: &mut Tracks, frames: Range<usize>| {
            if let Err(e) = refine_in_place(
                tr,
                &cameras,
                scene.width,
                scene.height,
                frames,
                &self.params,
            ) {
                failure.get_or_insert(e);
            }
        };
        let mut tracks = track_klt_windowed(scene, &self.klt, self.window, &mut correct)?;
        if let Some(e) = failure {
            return Err(e);
        }
        check_cancel(observer)?;
        // A pass over the whole video, as in the final mode.
        refine_in_place(
            &mut tracks,
            &cameras,
            scene.width,
            scene.height,
            0..scene.frames,
            &self.params,
        )?;
        tracks.pin_queries(&scene.queries);
        Ok(tracks)
    }
}

/// Lucas-Kanade, triangulation on the final tracks, then the occlusion
/// model of [`crate::occlusion`]: visibility is a calibrated probability
/// (positions: those of [`Triangulated`] where the model finds the point
/// visible, the reprojection of its fitted 3D trajectory where hidden).
/// The scene needs cameras.
#[derive(Debug, Clone)]
pub struct KltOccluded {
    /// Lucas-Kanade settings.
    pub klt: KltParams,
    /// Triangulation settings.
    pub params: RefineParams,
    /// The occlusion model.
    pub model: OcclusionModel,
}

impl Default for KltOccluded {
    fn default() -> Self {
        Self {
            klt: KltParams::default(),
            params: RefineParams::default(),
            model: OcclusionModel::fitted(),
        }
    }
}

impl PointTracker for KltOccluded {
    fn name(&self) -> &str {
        "klt+triangulation+occlusion"
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        _options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        self.params.validate()?;
        self.params.check_views(scene.views)?;
        check_cancel(observer)?;
        track_with_occlusion(scene, &self.klt, &self.params, &self.model)
    }

    /// The causal pipeline: Lucas-Kanade forwards, triangulation per
    /// frame, the occlusion model's forward filter (each frame final when
    /// pushed; see docs/online.md). The setup needs cameras.
    fn online(&self, setup: OnlineSetup, _options: &TrackOptions) -> Result<OnlineSession<'_>> {
        let stage = Stage::Occluded {
            refine: &self.params,
            model: &self.model,
        };
        online_weight_free::open(&self.klt, stage, setup)
    }
}

/// The tracker that needs no weights: Lucas-Kanade, triangulated on the
/// final tracks with the occlusion model ([`KltOccluded`]) when the scene
/// has cameras, per view ([`Klt`]) otherwise.
#[derive(Debug, Clone, Default)]
pub struct WeightFree {
    /// The tracker for scenes without cameras.
    pub per_view: Klt,
    /// The tracker for scenes with cameras.
    pub occluded: KltOccluded,
}

impl WeightFree {
    /// The weight-free tracker with these Lucas-Kanade and triangulation
    /// settings and the fitted occlusion model.
    pub fn new(klt: KltParams, params: RefineParams) -> Self {
        Self {
            per_view: Klt {
                params: klt.clone(),
            },
            occluded: KltOccluded {
                klt,
                params,
                model: OcclusionModel::fitted(),
            },
        }
    }
}

impl PointTracker for WeightFree {
    fn name(&self) -> &str {
        "weight-free"
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        if scene.has_cameras() {
            self.occluded.track(scene, options, observer)
        } else {
            self.per_view.track(scene, options, observer)
        }
    }

    /// [`KltOccluded`]'s online session when the setup has cameras,
    /// [`Klt`]'s otherwise (see docs/online.md).
    fn online(&self, setup: OnlineSetup, options: &TrackOptions) -> Result<OnlineSession<'_>> {
        if matches!(setup.cameras, super::OnlineCameras::None) {
            self.per_view.online(setup, options)
        } else {
            self.occluded.online(setup, options)
        }
    }
}

/// A tracking method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Pyramidal Lucas-Kanade per view (no weights).
    Klt,
    /// MV-TAP (weights).
    Mvtap,
    /// CoTracker3 offline (weights).
    Cotracker3,
}

impl Method {
    /// Every method, in the order the command line lists them.
    pub const ALL: [Method; 3] = [Method::Klt, Method::Mvtap, Method::Cotracker3];

    /// The method's name on the command line and in messages.
    pub fn name(self) -> &'static str {
        match self {
            Method::Klt => "klt",
            Method::Mvtap => "mvtap",
            Method::Cotracker3 => "cotracker3",
        }
    }

    /// Whether the method runs a network (needs weights).
    pub fn is_learned(self) -> bool {
        self != Method::Klt
    }
}

impl std::str::FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| Error::InvalidOption {
                option: "method".into(),
                reason: format!("`{s}` is not one of klt, mvtap, cotracker3"),
            })
    }
}

/// When triangulation across views runs, if at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Triangulation {
    /// Never.
    None,
    /// On the final tracks (any method).
    Final,
    /// After each window of this many frames during tracking (KLT only).
    Window(usize),
}

/// What [`open`] builds: a method, its weights, and the triangulation.
#[derive(Debug, Clone, Default)]
pub struct MethodSpec {
    /// The method; `None` picks the weights' model with weights, KLT without.
    pub method: Option<Method>,
    /// Weights (`.safetensors` or a PyTorch checkpoint), for the learned methods.
    pub weights: Option<PathBuf>,
    /// The triangulation; `None` triangulates KLT's tracks when the scene
    /// has cameras and leaves a learned model's tracks as they are.
    pub triangulation: Option<Triangulation>,
    /// Lucas-Kanade settings.
    pub klt: KltParams,
    /// Triangulation settings.
    pub refine: RefineParams,
    /// The occlusion model of KLT with final triangulation; `None` uses
    /// [`OcclusionModel::fitted`].
    pub occlusion: Option<OcclusionModel>,
    /// Whether KLT with final triangulation skips the occlusion model
    /// (visibility from Lucas-Kanade's checks and the triangulation only).
    pub no_occlusion: bool,
}

impl MethodSpec {
    /// The method after defaults: the weights' model with weights, KLT without.
    pub fn resolved_method(&self) -> Method {
        self.method.unwrap_or(if self.weights.is_some() {
            Method::Mvtap
        } else {
            Method::Klt
        })
    }

    /// The triangulation after defaults, for a scene with or without cameras.
    pub fn resolved_triangulation(&self, has_cameras: bool) -> Triangulation {
        self.triangulation
            .unwrap_or(if self.resolved_method() == Method::Klt && has_cameras {
                Triangulation::Final
            } else {
                Triangulation::None
            })
    }
}

impl MethodSpec {
    /// Checks the combination for a scene with or without cameras, before
    /// anything is loaded: weights for the learned methods and none for an
    /// explicit KLT; cameras for triangulation; the window mode for KLT
    /// only, with a window of at least one frame; the triangulation and
    /// occlusion settings.
    pub fn check(&self, has_cameras: bool) -> Result<()> {
        let method = self.resolved_method();
        let triangulation = self.resolved_triangulation(has_cameras);
        self.refine.validate()?;
        if method.is_learned() && self.weights.is_none() {
            return Err(invalid(
                "weights",
                format!(
                    "the {} method needs weights (a .safetensors file or a checkpoint); without weights use the klt method",
                    method.name()
                ),
            ));
        }
        if !method.is_learned() && self.weights.is_some() && self.method.is_some() {
            return Err(invalid("weights", "the klt method uses no weights".into()));
        }
        if triangulation != Triangulation::None && !has_cameras {
            return Err(Error::Input(
                "triangulation needs the scene's intrinsics and extrinsics".into(),
            ));
        }
        if let Triangulation::Window(window) = triangulation {
            if method.is_learned() {
                return Err(invalid(
                    "triangulation",
                    "window triangulation runs inside klt tracking; use final with a model".into(),
                ));
            }
            if window == 0 {
                return Err(invalid(
                    "triangulation window",
                    "must be at least 1 frame".into(),
                ));
            }
        }
        if let Some(model) = &self.occlusion {
            model.validate()?;
        }
        Ok(())
    }
}

fn invalid(option: &str, reason: String) -> Error {
    Error::InvalidOption {
        option: option.into(),
        reason,
    }
}

/// Builds the tracker `spec` describes for a scene with or without cameras
/// (the one place trackers are assembled), after [`MethodSpec::check`];
/// the learned methods load their weights and check that the weights'
/// family matches an explicit method.
pub fn open(spec: &MethodSpec, has_cameras: bool) -> Result<Box<dyn PointTracker + Send + Sync>> {
    spec.check(has_cameras)?;
    let method = spec.resolved_method();
    let triangulation = spec.resolved_triangulation(has_cameras);
    let klt = Klt {
        params: spec.klt.clone(),
    };
    if !method.is_learned() {
        return Ok(match triangulation {
            Triangulation::None => Box::new(klt),
            Triangulation::Final if spec.no_occlusion => Box::new(Triangulated {
                inner: klt,
                params: spec.refine,
            }),
            Triangulation::Final => Box::new(KltOccluded {
                klt: spec.klt.clone(),
                params: spec.refine,
                model: spec
                    .occlusion
                    .clone()
                    .unwrap_or_else(OcclusionModel::fitted),
            }),
            Triangulation::Window(window) => Box::new(KltWindowTriangulated {
                klt: spec.klt.clone(),
                params: spec.refine,
                window,
            }),
        });
    }
    let Some(path) = spec.weights.as_deref() else {
        return Err(invalid("weights", "a learned method needs weights".into()));
    };
    let tracker = load_tracker(path)?;
    let want = if method == Method::Mvtap {
        Family::Mvtap
    } else {
        Family::Cotracker3Offline
    };
    if spec.method.is_some() && tracker.family() != want {
        return Err(invalid(
            "method",
            format!(
                "{} holds {:?} weights, not {want:?}",
                path.display(),
                tracker.family()
            ),
        ));
    }
    Ok(match triangulation {
        Triangulation::None => Box::new(tracker),
        _ => Box::new(Triangulated {
            inner: tracker,
            params: spec.refine,
        }),
    })
}

#[cfg(feature = "mmap")]
fn load_tracker(path: &std::path::Path) -> Result<Tracker> {
    Tracker::from_file(path)
}

#[cfg(not(feature = "mmap"))]
fn load_tracker(path: &std::path::Path) -> Result<Tracker> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Tracker::from_bytes(&bytes)
}
