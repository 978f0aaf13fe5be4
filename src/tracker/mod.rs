//! The method layer: every way of tracking is a [`PointTracker`] — scene in,
//! tracks out, with an [`Observer`] for progress and cancellation.
//!
//! * [`Tracker`]: the learned models (MV-TAP, CoTracker3 offline) from weights;
//! * [`Klt`]: pyramidal Lucas-Kanade in each view, no weights;
//! * [`KltWindowTriangulated`]: Lucas-Kanade triangulated after each window;
//! * [`Triangulated`]: any tracker followed by triangulation across views;
//! * [`KltOccluded`]: Lucas-Kanade, triangulation and the occlusion model;
//! * [`WeightFree`]: KLT, triangulated when the scene has cameras;
//! * [`SupportGrid`], [`Backward`]: CoTracker's predictor options (helper
//!   points, tracking back from the query frames) around any tracker;
//! * [`open`]: the tracker a [`MethodSpec`] describes (what the command
//!   line and a C ABI call).

mod learned;
pub mod memory;
mod methods;
pub mod online;
mod online_learned;
mod online_weight_free;
mod predictor;

pub use crate::model::{NoObserver, Observer, Progress};
pub use crate::scene::{OwnedScene, Scene, Tracks};
pub use kernels::gemm::{fast_unit, Precision};
pub use learned::Tracker;
pub use methods::{
    open, Klt, KltOccluded, KltWindowTriangulated, Method, MethodSpec, Triangulated, Triangulation,
    WeightFree,
};
pub use online::{FinalFrame, FrameCameras, OnlineCameras, OnlineSession, OnlineSetup};
pub use online_weight_free::replay_online;
pub use predictor::{time_reversed, Backward, SupportGrid, COTRACKER_SUPPORT_GRID};

use crate::error::Result;

/// Anything that tracks a scene's queries: scene in, tracks out.
///
/// `track` returns [`Tracks`] of shape (V, T, N) at the scene's own
/// resolution, in its pixels. It checks `observer.cancelled()` between
/// stages and returns [`crate::Error::Cancelled`] when asked to stop.
pub trait PointTracker {
    /// A short name for tables and messages (`mvtap`, `klt+triangulation`).
    fn name(&self) -> &str;

    /// Tracks the scene's queries under `options`, reporting to `observer`.
    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks>;

    /// An online session: frames pushed as they arrive, each frame's
    /// tracks returned once final (see [`OnlineSession`]). Trackers without
    /// an online mode return [`crate::OnlineError::Unsupported`].
    fn online(&self, setup: OnlineSetup, options: &TrackOptions) -> Result<OnlineSession<'_>> {
        let _ = (setup, options);
        Err(crate::OnlineError::Unsupported {
            tracker: self.name().to_string(),
        }
        .into())
    }
}

impl<T: PointTracker + ?Sized> PointTracker for Box<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        (**self).track(scene, options, observer)
    }
    fn online(&self, setup: OnlineSetup, options: &TrackOptions) -> Result<OnlineSession<'_>> {
        (**self).online(setup, options)
    }
}

impl<T: PointTracker + ?Sized> PointTracker for &T {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        (**self).track(scene, options, observer)
    }
    fn online(&self, setup: OnlineSetup, options: &TrackOptions) -> Result<OnlineSession<'_>> {
        (**self).online(setup, options)
    }
}

/// An error when the observer asks to stop.
pub(crate) fn check_cancel(observer: &dyn Observer) -> Result<()> {
    if observer.cancelled() {
        Err(crate::Error::Cancelled)
    } else {
        Ok(())
    }
}

/// The resolution the model runs at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Resolution {
    /// The configuration's `model_resolution` (what the weights were trained
    /// at): frames are resized bilinearly (align_corners=True), queries and
    /// intrinsics scaled, results mapped back.
    #[default]
    Model,
    /// The frames as given; H and W must be divisible by the stride.
    Native,
    /// A chosen size, each side divisible by the stride.
    Fixed {
        /// Height in pixels.
        height: usize,
        /// Width in pixels.
        width: usize,
    },
}

impl std::str::FromStr for Resolution {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "model" => Ok(Resolution::Model),
            "native" => Ok(Resolution::Native),
            _ => {
                let (h, w) = s
                    .split_once('x')
                    .ok_or_else(|| format!("resolution `{s}` is not model, native or HxW"))?;
                let p = |v: &str| {
                    v.parse::<usize>()
                        .map_err(|_| format!("resolution `{s}` is not model, native or HxW"))
                };
                Ok(Resolution::Fixed {
                    height: p(h)?,
                    width: p(w)?,
                })
            }
        }
    }
}

/// Options of one tracking run (a plain struct: fields may be added).
///
/// `iters`, `resolution` and `precision` are read by the learned trackers;
/// KLT and the triangulation wrapper pass them on and otherwise ignore them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackOptions {
    /// Refinement iterations per window (the released models use 4).
    pub iters: usize,
    /// The resolution the model runs at.
    pub resolution: Resolution,
    /// [`Precision::Exact`] (default): f32 throughout, the reference
    /// arithmetic. [`Precision::Fast`]: the encoder's convolutions, the
    /// correlation volumes and MLP, and the refiner's transformer layers
    /// multiply bf16 operands with f32 accumulation on the CPU's bf16 units
    /// ([`fast_unit`]); everything else (sampling, norms, softmax, the
    /// attention itself, the output heads, coordinates, cameras) stays f32.
    /// Tracks land about 0.03 px (median) from the exact mode's. Runs
    /// exactly where there is no unit.
    pub precision: Precision,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self {
            iters: 4,
            resolution: Resolution::Model,
            precision: Precision::Exact,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tracker whose online mode answers with a mark of its own.
    struct Marked;

    impl PointTracker for Marked {
        fn name(&self) -> &str {
            "marked"
        }
        fn track(&self, _: &Scene<'_>, _: &TrackOptions, _: &mut dyn Observer) -> Result<Tracks> {
            Err(crate::Error::Input("track".into()))
        }
        fn online(&self, _: OnlineSetup, _: &TrackOptions) -> Result<OnlineSession<'_>> {
            Err(crate::Error::Input("marked online".into()))
        }
    }

    fn online_of(t: &dyn PointTracker) -> String {
        let setup = OnlineSetup {
            views: 1,
            height: 8,
            width: 8,
            points: 1,
            queries: vec![0.0, 1.0, 1.0],
            cameras: OnlineCameras::None,
        };
        match t.online(setup, &TrackOptions::default()) {
            Ok(_) => "a session".into(),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn references_and_boxes_forward_online() {
        let direct = online_of(&Marked);
        assert!(direct.contains("marked online"), "{direct}");
        // `&T` and `Box<T>` reach the tracker's own `online`, not the
        // default that refuses.
        assert_eq!(online_of(&&Marked), direct);
        assert_eq!(online_of(&Box::new(Marked)), direct);
        let boxed: Box<dyn PointTracker> = Box::new(Marked);
        assert_eq!(online_of(&&*boxed), direct);
    }
}
