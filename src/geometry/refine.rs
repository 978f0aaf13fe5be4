//! Multi-view refinement of tracks by triangulation (the paper's
//! "w/ Tri." baseline).
//!
//! Per frame and point, the views where the point is *confidently visible*
//! (`visibility * confidence > `[`RefineParams::confident`]) are
//! triangulated by DLT with RANSAC over views
//! ([`triangulate_ransac`]). With at least `min_views` inliers the 3D point
//! is reprojected into every view and
//! * inlier views keep their own (sub-pixel) estimate and become confident;
//! * outlier views (visible, but disagreeing with the other views by more
//!   than the threshold) take the reprojection and are marked occluded;
//! * the other views (occluded or not queried) take the reprojection where
//!   it is in front of the camera, keeping their visibility: this is what
//!   raises the accuracy on occluded points.
//!
//! The refinement reads nothing but tracks and cameras, so it applies to
//! any tracker's output ([`refine_tracks`], the "final" mode). The
//! "window" mode ([`track_klt_triangulated`] with [`RefineMode::Window`])
//! applies it during Lucas-Kanade tracking after each window of frames, and
//! the corrected positions re-seed the tracker.

use std::ops::Range;

use glam::DVec2;

use super::triangulate::{triangulate_ransac, RansacParams};
use super::{PinholeCamera, SceneCameras};
use crate::error::{Error, Result};
use crate::klt::{track_klt, track_klt_windowed, KltParams};
use crate::tracker::{Scene, Tracks};

/// Settings of the multi-view refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineParams {
    /// RANSAC inlier threshold: reprojection error in pixels.
    pub threshold_px: f64,
    /// Least views agreeing on a 3D point (at least 2).
    pub min_views: usize,
    /// A view counts as confidently visible when `visibility * confidence`
    /// exceeds this (the MV-TAP evaluation's 0.6).
    pub confident: f32,
    /// Whether disagreeing visible views are marked occluded (else they
    /// only move to the reprojection).
    pub occlude_outliers: bool,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            threshold_px: 4.0,
            min_views: 2,
            confident: 0.6,
            occlude_outliers: true,
        }
    }
}

impl RefineParams {
    /// Checks the ranges; errors are [`Error::Input`].
    pub fn validate(&self) -> Result<()> {
        if !(self.threshold_px.is_finite() && self.threshold_px > 0.0) {
            return Err(Error::Input(format!(
                "refine: the reprojection threshold must be positive, got {}",
                self.threshold_px
            )));
        }
        if self.min_views < 2 {
            return Err(Error::Input(format!(
                "refine: triangulation needs at least 2 views, got min_views = {}",
                self.min_views
            )));
        }
        if !self.confident.is_finite() {
            return Err(Error::Input("refine: the confidence threshold must be finite".into()));
        }
        Ok(())
    }
}

/// When the refinement runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefineMode {
    /// Once, on the final tracks.
    Final,
    /// During tracking, after each window of this many frames (KLT only).
    Window(usize),
}

/// Counts of what a refinement changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RefineStats {
    /// (frame, point) pairs triangulated.
    pub triangulated: usize,
    /// Visible entries found to disagree and replaced.
    pub outliers: usize,
    /// Occluded or unqueried entries filled with the reprojection.
    pub filled: usize,
}

/// Refines `tracks` in place on `frames`, with the scene's cameras and
/// image size (`width`, `height` pixels).
pub fn refine_in_place(
    tracks: &mut Tracks,
    cameras: &SceneCameras,
    width: usize,
    height: usize,
    frames: Range<usize>,
    params: &RefineParams,
) -> Result<RefineStats> {
    params.validate()?;
    let (v, t, n) = (tracks.views, tracks.frames, tracks.points);
    if cameras.views != v || cameras.frames != t {
        return Err(Error::Input(format!(
            "refine: tracks have V={v} T={t}, cameras V={} T={}",
            cameras.views, cameras.frames
        )));
    }
    if tracks.tracks.len() != v * t * n * 2 || tracks.visibility.len() != v * t * n || tracks.confidence.len() != v * t * n {
        return Err(Error::Input("refine: track arrays do not match V, T, N".into()));
    }
    let ransac = RansacParams {
        threshold_px: params.threshold_px,
        min_inliers: params.min_views,
        max_hypotheses: 256,
    };
    let in_frame = |p: DVec2| p.x >= -0.5 && p.y >= -0.5 && p.x <= width as f64 - 0.5 && p.y <= height as f64 - 0.5;
    let mut stats = RefineStats::default();
    let idx = |view: usize, f: usize, p: usize| (view * t + f) * n + p;
    for f in frames.start..frames.end.min(t) {
        for p in 0..n {
            let mut cams: Vec<&PinholeCamera> = Vec::new();
            let mut px = Vec::new();
            let mut which = Vec::new();
            for view in 0..v {
                let i = idx(view, f, p);
                let uv = DVec2::new(tracks.tracks[2 * i] as f64, tracks.tracks[2 * i + 1] as f64);
                if tracks.visibility[i] * tracks.confidence[i] > params.confident && uv.is_finite() {
                    cams.push(cameras.at(view, f));
                    px.push(uv);
                    which.push(view);
                }
            }
            if which.len() < params.min_views {
                continue;
            }
            let Some(tri) = triangulate_ransac(&cams, &px, &ransac) else {
                continue;
            };
            stats.triangulated += 1;
            let support = tri.inlier_count() as f32 / which.len() as f32;
            for view in 0..v {
                let i = idx(view, f, p);
                let Some((uv, _)) = cameras.at(view, f).project(tri.point) else {
                    continue;
                };
                match which.iter().position(|&w| w == view) {
                    Some(k) if tri.inliers[k] => {
                        tracks.confidence[i] = tracks.confidence[i].max(0.8 + 0.2 * support);
                    }
                    Some(_) => {
                        stats.outliers += 1;
                        tracks.tracks[2 * i] = uv.x as f32;
                        tracks.tracks[2 * i + 1] = uv.y as f32;
                        if params.occlude_outliers {
                            tracks.visibility[i] = 0.0;
                        }
                        tracks.confidence[i] = 0.5;
                    }
                    None => {
                        stats.filled += 1;
                        tracks.tracks[2 * i] = uv.x as f32;
                        tracks.tracks[2 * i + 1] = uv.y as f32;
                        // A fill is a good position estimate, but the
                        // point stays occluded (or out of frame).
                        let c = if in_frame(uv) { 0.5 } else { 0.3 };
                        tracks.confidence[i] = tracks.confidence[i].max(c).min(0.59);
                    }
                }
            }
        }
    }
    Ok(stats)
}

/// Refines a copy of `tracks` on all frames ("final" mode; any tracker).
pub fn refine_tracks(tracks: &Tracks, scene: &Scene, params: &RefineParams) -> Result<Tracks> {
    let cameras = SceneCameras::from_scene(scene)?;
    if tracks.views != scene.views || tracks.frames != scene.frames || tracks.points != scene.points {
        return Err(Error::Input(format!(
            "refine: tracks are V={} T={} N={}, the scene V={} T={} N={}",
            tracks.views, tracks.frames, tracks.points, scene.views, scene.frames, scene.points
        )));
    }
    let mut out = tracks.clone();
    refine_in_place(&mut out, &cameras, scene.width, scene.height, 0..scene.frames, params)?;
    Ok(out)
}

/// Lucas-Kanade in every view refined by triangulation, in either mode.
/// In window mode the final tracks are refined once more over all frames
/// (both directions' results are then known for every frame).
pub fn track_klt_triangulated(
    scene: &Scene,
    klt: &KltParams,
    params: &RefineParams,
    mode: RefineMode,
) -> Result<Tracks> {
    params.validate()?;
    let cameras = SceneCameras::from_scene(scene)?;
    match mode {
        RefineMode::Final => {
            let mut tracks = track_klt(scene, klt)?;
            refine_in_place(&mut tracks, &cameras, scene.width, scene.height, 0..scene.frames, params)?;
            Ok(tracks)
        }
        RefineMode::Window(len) => {
            if len == 0 {
                return Err(Error::Input("refine: the window must be at least 1 frame".into()));
            }
            let mut failure = None;
            let mut correct = |tr: &mut Tracks, frames: Range<usize>| {
                if let Err(e) = refine_in_place(tr, &cameras, scene.width, scene.height, frames, params) {
                    failure.get_or_insert(e);
                }
            };
            let mut tracks = track_klt_windowed(scene, klt, len, &mut correct)?;
            if let Some(e) = failure {
                return Err(e);
            }
            refine_in_place(&mut tracks, &cameras, scene.width, scene.height, 0..scene.frames, params)?;
            Ok(tracks)
        }
    }
}
