//! Online tracking: a live rig's frames pushed as they arrive, each frame's
//! tracks handed back once no later computation can change them.
//!
//! [`PointTracker::online`](super::PointTracker::online) opens an
//! [`OnlineSession`] from an [`OnlineSetup`] (frame size, views, cameras,
//! the queries known so far). [`OnlineSession::push`] takes frame t of
//! every view (and its cameras, when they come with the frames) and returns
//! the frames that became final; [`OnlineSession::finish`] ends the stream
//! and returns the rest. For the learned models the frames returned, in
//! order, are bit for bit what `track` gives on the whole clip: the offline
//! pass is the same stream fed everything at once (see `docs/online.md`).

use std::borrow::Cow;

use crate::error::{Error, OnlineError, Result};
use crate::io::frames::Video;
use crate::model::Observer;
use crate::scene::Scene;

/// Where a session's cameras come from.
#[derive(Debug, Clone, Default)]
pub enum OnlineCameras {
    /// No cameras (trackers that need them refuse the setup).
    #[default]
    None,
    /// One camera per view for the whole stream: `[V][3][3]` intrinsics,
    /// `[V][4][4]` world-to-camera extrinsics, optional `[V][5]` distortion.
    Fixed(FrameCameras),
    /// Every push brings its frame's cameras.
    PerFrame,
}

/// The cameras of one frame: `[V][3][3]` intrinsics, `[V][4][4]`
/// world-to-camera extrinsics (row-major), optional `[V][5]` OpenCV
/// distortion, in the conventions of [`Scene`].
#[derive(Debug, Clone, PartialEq)]
pub struct FrameCameras {
    /// `[V][9]` pinhole intrinsics in pixels.
    pub intrinsics: Vec<f32>,
    /// `[V][16]` world-to-camera matrices.
    pub extrinsics: Vec<f32>,
    /// `[V][5]` (k1, k2, p1, p2, k3), or `None` for pinhole cameras.
    pub distortion: Option<Vec<f32>>,
}

/// What a session tracks.
#[derive(Debug, Clone)]
pub struct OnlineSetup {
    /// Views V.
    pub views: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// Frame width in pixels.
    pub width: usize,
    /// Query points N per view known at the start (at least one).
    pub points: usize,
    /// `[V][N][3]` queries (t, x, y): stream frame index and pixels.
    pub queries: Vec<f32>,
    /// The cameras.
    pub cameras: OnlineCameras,
}

/// One frame's final tracks, at the session's resolution and in its pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct FinalFrame {
    /// The frame's index in the stream.
    pub frame: usize,
    /// Views V.
    pub views: usize,
    /// Points N (every query added before this frame became final).
    pub points: usize,
    /// `[V][N][2]` (x, y) pixels.
    pub tracks: Vec<f32>,
    /// `[V][N]` visibility probabilities.
    pub visibility: Vec<f32>,
    /// `[V][N]` confidence probabilities (1 where the tracker has none).
    pub confidence: Vec<f32>,
}

/// A tracker's online machinery behind an [`OnlineSession`]; the session
/// has checked every argument's shape before a call. `Send`, so that a
/// session can move to another thread (a Python call that releases the
/// GIL, a C caller's worker).
pub(crate) trait OnlineEngine: Send {
    /// Frame `t` (the next one) of every view, `[H][W][3]` bytes each, with
    /// its cameras when the setup said so.
    fn push(
        &mut self,
        frames: &[&[u8]],
        cameras: Option<&FrameCameras>,
        obs: &mut dyn Observer,
    ) -> Result<Vec<FinalFrame>>;
    /// `[V][M][3]` more queries; refuses with
    /// [`OnlineError::LateQuery`] once they would change returned frames.
    fn add_queries(&mut self, queries: &[f32], added: usize) -> Result<()>;
    /// Ends the stream.
    fn finish(&mut self, obs: &mut dyn Observer) -> Result<Vec<FinalFrame>>;
}

/// A stream of frames being tracked (see the module docs).
pub struct OnlineSession<'a> {
    engine: Box<dyn OnlineEngine + 'a>,
    views: usize,
    height: usize,
    width: usize,
    points: usize,
    per_frame_cameras: bool,
    pushed: usize,
    finished: bool,
}

impl<'a> OnlineSession<'a> {
    /// A session over `engine` for the (already validated) `setup`.
    pub(crate) fn new(setup: &OnlineSetup, engine: Box<dyn OnlineEngine + 'a>) -> Self {
        Self {
            engine,
            views: setup.views,
            height: setup.height,
            width: setup.width,
            points: setup.points,
            per_frame_cameras: matches!(setup.cameras, OnlineCameras::PerFrame),
            pushed: 0,
            finished: false,
        }
    }

    /// Pushes frame t (the next one) of every view, `[H][W][3]` RGB bytes
    /// each, with its cameras when the setup takes them per frame; returns
    /// the frames that became final, in order.
    pub fn push(
        &mut self,
        frames: &[&[u8]],
        cameras: Option<&FrameCameras>,
    ) -> Result<Vec<FinalFrame>> {
        self.push_with_observer(frames, cameras, &mut crate::model::NoObserver)
    }

    /// Pushes several frames in order (`frames[k]` holds frame t+k of every
    /// view, `cameras[k]` its cameras when they come per frame); returns
    /// every frame that became final. Stops at the first error (the frames
    /// before it stay pushed).
    pub fn push_chunk(
        &mut self,
        frames: &[Vec<&[u8]>],
        cameras: Option<&[FrameCameras]>,
    ) -> Result<Vec<FinalFrame>> {
        if let Some(c) = cameras {
            if c.len() != frames.len() {
                return Err(Error::Input(format!(
                    "push_chunk: {} frames but {} cameras",
                    frames.len(),
                    c.len()
                )));
            }
        }
        let mut out = Vec::new();
        for (k, f) in frames.iter().enumerate() {
            out.extend(self.push(f, cameras.map(|c| &c[k]))?);
        }
        Ok(out)
    }

    /// [`OnlineSession::push`], reporting to `observer`.
    pub fn push_with_observer(
        &mut self,
        frames: &[&[u8]],
        cameras: Option<&FrameCameras>,
        observer: &mut dyn Observer,
    ) -> Result<Vec<FinalFrame>> {
        if self.finished {
            return Err(OnlineError::Finished.into());
        }
        let frame = self.pushed;
        if frames.len() != self.views {
            return Err(OnlineError::ViewCount {
                frame,
                found: frames.len(),
                expected: self.views,
            }
            .into());
        }
        let expected = self.height * self.width * 3;
        for (view, f) in frames.iter().enumerate() {
            if f.len() != expected {
                return Err(OnlineError::FrameSize {
                    frame,
                    view,
                    found: f.len(),
                    expected,
                    height: self.height,
                    width: self.width,
                }
                .into());
            }
        }
        if cameras.is_some() != self.per_frame_cameras {
            return Err(OnlineError::Cameras {
                frame,
                pushed: cameras.is_some(),
            }
            .into());
        }
        if let Some(c) = cameras {
            validate_cameras(self.views, c)
                .map_err(|e| Error::Input(format!("cameras of frame {frame}: {}", inner(e))))?;
        }
        let out = self.engine.push(frames, cameras, observer)?;
        self.pushed += 1;
        Ok(out)
    }

    /// Adds `[V][M][3]` queries (t, x, y) to every view's, after the
    /// existing ones. Refused with [`OnlineError::LateQuery`] once a window
    /// has run whose results they would change.
    pub fn add_queries(&mut self, queries: &[f32]) -> Result<()> {
        if self.finished {
            return Err(OnlineError::Finished.into());
        }
        let v = self.views;
        if queries.is_empty() || !queries.len().is_multiple_of(3 * v) {
            return Err(Error::Input(format!(
                "added queries have {} values, expected V*M*3 with V = {v} and M >= 1",
                queries.len()
            )));
        }
        let m = queries.len() / (3 * v);
        validate_queries(queries, m, self.height, self.width, self.points)?;
        self.engine.add_queries(queries, m)?;
        self.points += m;
        Ok(())
    }

    /// Ends the stream: runs what is left with the offline padding rule and
    /// returns every frame not returned yet.
    pub fn finish(&mut self) -> Result<Vec<FinalFrame>> {
        self.finish_with_observer(&mut crate::model::NoObserver)
    }

    /// [`OnlineSession::finish`], reporting to `observer`.
    pub fn finish_with_observer(&mut self, observer: &mut dyn Observer) -> Result<Vec<FinalFrame>> {
        if self.finished {
            return Err(OnlineError::Finished.into());
        }
        if self.pushed == 0 {
            return Err(OnlineError::NoFrames.into());
        }
        self.finished = true;
        self.engine.finish(observer)
    }

    /// Frames pushed so far.
    pub fn frames_pushed(&self) -> usize {
        self.pushed
    }

    /// Query points per view so far.
    pub fn points(&self) -> usize {
        self.points
    }

    /// Views.
    pub fn views(&self) -> usize {
        self.views
    }
}

/// Checks a setup's shapes, queries and cameras (every problem an
/// `Error::Input`, naming the field).
pub(crate) fn validate_setup(setup: &OnlineSetup) -> Result<()> {
    let (v, h, w, n) = (setup.views, setup.height, setup.width, setup.points);
    if v == 0 || h == 0 || w == 0 || n == 0 {
        return Err(Error::Input(format!(
            "online setup: V={v} H={h} W={w} N={n}: every one must be at least 1"
        )));
    }
    if setup.queries.len() != v * n * 3 {
        return Err(Error::Input(format!(
            "online setup: queries have {} values, expected V*N*3 = {v}*{n}*3",
            setup.queries.len()
        )));
    }
    validate_queries(&setup.queries, n, h, w, 0)?;
    if let OnlineCameras::Fixed(c) = &setup.cameras {
        validate_cameras(v, c).map_err(|e| Error::Input(format!("online setup: {}", inner(e))))?;
    }
    Ok(())
}

/// The message of an `Error::Input` without its prefix (context is added once).
fn inner(e: Error) -> String {
    match e {
        Error::Input(m) => m,
        other => other.to_string(),
    }
}

/// Queries `[V][M][3]` (t, x, y): finite, t >= 0, inside the frame. `first`
/// numbers them after the existing ones in messages.
fn validate_queries(q: &[f32], m: usize, h: usize, w: usize, first: usize) -> Result<()> {
    for (i, q) in q.chunks_exact(3).enumerate() {
        let (view, point) = (i / m, first + i % m);
        if !q.iter().all(|x| x.is_finite()) || q[0] < 0.0 {
            return Err(Error::Input(format!(
                "query {point} of view {view} is {q:?}: values must be finite and the frame at least 0"
            )));
        }
        if q[1] < -0.5 || q[1] > w as f32 - 0.5 || q[2] < -0.5 || q[2] > h as f32 - 0.5 {
            return Err(Error::Input(format!(
                "query {point} of view {view} at ({}, {}) lies outside the {w}x{h} frame",
                q[1], q[2]
            )));
        }
    }
    Ok(())
}

/// One frame's cameras, checked as a scene's are.
fn validate_cameras(views: usize, c: &FrameCameras) -> Result<()> {
    let scene = Scene {
        video: Video::Memory(Cow::Borrowed(&[])),
        queries: Vec::new(),
        intrinsics: None,
        extrinsics: None,
        distortion: None,
        views,
        frames: 1,
        height: 1,
        width: 1,
        points: 0,
    };
    scene.validate_cameras(&c.intrinsics, &c.extrinsics)?;
    if let Some(d) = &c.distortion {
        if d.len() != views * 5 || !d.iter().all(|x| x.is_finite()) {
            return Err(Error::Input(format!(
                "distortion has {} values, expected V*5 = {views}*5 finite values",
                d.len()
            )));
        }
    }
    Ok(())
}
