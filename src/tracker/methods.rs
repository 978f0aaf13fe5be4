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
}

/// The tracker that needs no weights: Lucas-Kanade, triangulated on the
/// final tracks with the occlusion model ([`KltOccluded`]) when the scene
/// has cameras, per view otherwise.
#[derive(Debug, Clone, Default)]
pub struct WeightFree {
    /// Lucas-Kanade settings.
    pub klt: KltParams,
    /// Triangulation settings (used when the scene has cameras).
    pub params: RefineParams,
}

impl PointTracker for WeightFree {
    fn name(&self) -> &str {
        "klt"
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        let klt = Klt {
            params: self.klt.clone(),
        };
        if scene.has_cameras() {
            KltOccluded {
                klt: self.klt.clone(),
                params: self.params,
                model: OcclusionModel::fitted(),
            }
            .track(scene, options, observer)
        } else {
            klt.track(scene, options, observer)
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

/// Builds the tracker `spec` describes for a scene with or without cameras,
/// checking the combination (weights for the learned methods and none for
/// KLT; cameras for triangulation; the window mode for KLT only; the
/// weights' family matching an explicit method).
pub fn open(spec: &MethodSpec, has_cameras: bool) -> Result<Box<dyn PointTracker>> {
    let method = spec.resolved_method();
    let triangulation = spec.resolved_triangulation(has_cameras);
    spec.refine.validate()?;
    if triangulation != Triangulation::None && !has_cameras {
        return Err(Error::Input(
            "triangulation needs the scene's intrinsics and extrinsics".into(),
        ));
    }
    match method {
        Method::Klt => {
            if spec.weights.is_some() && spec.method.is_some() {
                return Err(Error::Input("the klt method uses no weights".into()));
            }
            let klt = Klt {
                params: spec.klt.clone(),
            };
            Ok(match triangulation {
                Triangulation::None => Box::new(klt),
                Triangulation::Final if spec.no_occlusion => Box::new(Triangulated {
                    inner: klt,
                    params: spec.refine,
                }),
                Triangulation::Final => {
                    let model = spec
                        .occlusion
                        .clone()
                        .unwrap_or_else(OcclusionModel::fitted);
                    model.validate()?;
                    Box::new(KltOccluded {
                        klt: spec.klt.clone(),
                        params: spec.refine,
                        model,
                    })
                }
                Triangulation::Window(window) => {
                    if window == 0 {
                        return Err(Error::Input(
                            "the triangulation window must be at least 1 frame".into(),
                        ));
                    }
                    Box::new(KltWindowTriangulated {
                        klt: spec.klt.clone(),
                        params: spec.refine,
                        window,
                    })
                }
            })
        }
        Method::Mvtap | Method::Cotracker3 => {
            let name = if method == Method::Mvtap {
                "mvtap"
            } else {
                "cotracker3"
            };
            let Some(path) = &spec.weights else {
                return Err(Error::Input(format!(
                    "the {name} method needs weights (a .safetensors file or a checkpoint)"
                )));
            };
            if let Triangulation::Window(_) = triangulation {
                return Err(Error::Input(
                    "window triangulation runs inside klt tracking; use final with a model".into(),
                ));
            }
            let tracker = load_tracker(path)?;
            let want = if method == Method::Mvtap {
                Family::Mvtap
            } else {
                Family::Cotracker3Offline
            };
            if spec.method.is_some() && tracker.family() != want {
                return Err(Error::Input(format!(
                    "{} holds {:?} weights, not {want:?}",
                    path.display(),
                    tracker.family()
                )));
            }
            Ok(match triangulation {
                Triangulation::None => Box::new(tracker),
                _ => Box::new(Triangulated {
                    inner: tracker,
                    params: spec.refine,
                }),
            })
        }
    }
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
