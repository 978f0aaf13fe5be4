//! Online tracking for the bindings: a stream over flat arrays that owns
//! what it needs, so a C handle, a Python object or a wasm table entry can
//! hold it without borrowing the engine.

use crate::error::{Error, OnlineError, Result};
use crate::tracker::{FinalFrame, FrameCameras, OnlineCameras, OnlineSession, OnlineSetup};
use crate::tracker::{Observer, Progress as Event};

use super::scene::array_len;

/// What an online stream tracks, as flat row-major arrays borrowed from a
/// caller for [`super::Engine::online`]; every length is checked (products
/// that overflow included) before a value is read.
#[derive(Debug, Clone, Copy)]
pub struct OnlineArrays<'a> {
    /// Views V.
    pub views: usize,
    /// Frame height H in pixels.
    pub height: usize,
    /// Frame width W in pixels.
    pub width: usize,
    /// `[V][N][3]` queries (t, x, y), t the stream's frame index; N is
    /// `len / (3 V)` (at least 1).
    pub queries: &'a [f32],
    /// Fixed cameras: `[V][3][3]` pinhole intrinsics, given with
    /// `extrinsics` (or neither).
    pub intrinsics: Option<&'a [f32]>,
    /// Fixed cameras: `[V][4][4]` world-to-camera extrinsics.
    pub extrinsics: Option<&'a [f32]>,
    /// Fixed cameras: optional `[V][5]` OpenCV distortion (k1, k2, p1, p2, k3).
    pub distortion: Option<&'a [f32]>,
    /// Every push brings its frame's cameras (the fixed ones are then
    /// not given).
    pub per_frame_cameras: bool,
}

impl<'a> OnlineArrays<'a> {
    /// The arrays of a stream without cameras.
    pub fn new(views: usize, height: usize, width: usize, queries: &'a [f32]) -> Self {
        Self {
            views,
            height,
            width,
            queries,
            intrinsics: None,
            extrinsics: None,
            distortion: None,
            per_frame_cameras: false,
        }
    }

    /// The library's setup, every size checked; the values (queries in
    /// the frame, finite cameras) are checked by the tracker that opens it.
    pub(super) fn setup(&self) -> Result<(OnlineSetup, StreamShape)> {
        let (v, h, w) = (self.views, self.height, self.width);
        if v == 0 || h == 0 || w == 0 {
            return Err(Error::Shape(format!(
                "empty online setup: V={v} H={h} W={w}"
            )));
        }
        let frame_len = array_len("frames", "V*H*W*3", &[v, h, w, 3])?;
        let q = self.queries;
        if q.is_empty() || !q.len().is_multiple_of(3 * v) {
            return Err(Error::Shape(format!(
                "queries have {} values, expected V*N*3 = {v}*N*3 with N >= 1",
                q.len()
            )));
        }
        let cameras = match (self.intrinsics, self.extrinsics) {
            (None, None) => {
                if self.distortion.is_some() {
                    return Err(Error::Camera(
                        "distortion is given without intrinsics and extrinsics".into(),
                    ));
                }
                if self.per_frame_cameras {
                    OnlineCameras::PerFrame
                } else {
                    OnlineCameras::None
                }
            }
            (Some(k), Some(e)) => {
                if self.per_frame_cameras {
                    return Err(Error::Camera(
                        "cameras come with every push: give no fixed intrinsics or extrinsics"
                            .into(),
                    ));
                }
                OnlineCameras::Fixed(camera_arrays(
                    v,
                    &FrameCameraArrays {
                        intrinsics: k,
                        extrinsics: e,
                        distortion: self.distortion,
                    },
                )?)
            }
            _ => {
                return Err(Error::Camera(
                    "intrinsics and extrinsics are given together (or neither)".into(),
                ))
            }
        };
        let shape = StreamShape {
            views: v,
            height: h,
            width: w,
            frame_len,
            per_frame_cameras: self.per_frame_cameras,
        };
        let setup = OnlineSetup {
            views: v,
            height: h,
            width: w,
            points: q.len() / (3 * v),
            queries: q.to_vec(),
            cameras,
        };
        Ok((setup, shape))
    }
}

/// One frame's cameras as flat arrays: `[V][3][3]` intrinsics, `[V][4][4]`
/// world-to-camera extrinsics, optional `[V][5]` distortion.
#[derive(Debug, Clone, Copy)]
pub struct FrameCameraArrays<'a> {
    /// `[V][3][3]` pinhole intrinsics in pixels.
    pub intrinsics: &'a [f32],
    /// `[V][4][4]` world-to-camera matrices.
    pub extrinsics: &'a [f32],
    /// `[V][5]` (k1, k2, p1, p2, k3), or `None` for pinhole cameras.
    pub distortion: Option<&'a [f32]>,
}

/// The cameras copied, their lengths checked (the values are checked by
/// the session).
fn camera_arrays(views: usize, c: &FrameCameraArrays<'_>) -> Result<FrameCameras> {
    for (what, values, size, shape) in [
        ("intrinsics", Some(c.intrinsics), 9, "3x3"),
        ("extrinsics", Some(c.extrinsics), 16, "4x4"),
        ("distortion", c.distortion, 5, "5"),
    ] {
        let Some(values) = values else { continue };
        let len = array_len(what, "V*k", &[views, size])?;
        if values.len() != len {
            return Err(Error::Camera(format!(
                "{what} have {} values, expected V*{size} = {views}*{size} ({views}x{shape})",
                values.len()
            )));
        }
    }
    Ok(FrameCameras {
        intrinsics: c.intrinsics.to_vec(),
        extrinsics: c.extrinsics.to_vec(),
        distortion: c.distortion.map(<[f32]>::to_vec),
    })
}

/// Sizes fixed at setup.
#[derive(Debug, Clone, Copy)]
pub(super) struct StreamShape {
    views: usize,
    height: usize,
    width: usize,
    /// Bytes of one push: V*H*W*3.
    frame_len: usize,
    per_frame_cameras: bool,
}

/// An online stream opened by [`super::Engine::online`]: frame t of every
/// view pushed as one `[V][H][W][3]` array, each frame's tracks handed
/// back once final ([`FinalFrame`]: index, V, N, `[V][N][2]` tracks,
/// `[V][N]` visibility and confidence, flat), in order, each exactly once.
/// For the learned models the frames, concatenated, are bit for bit what
/// [`super::Engine::track`] gives on the whole clip.
///
/// It owns everything it uses (the learned network is shared with the
/// engine, not copied), so it may outlive the engine, and may move between
/// threads (one call at a time: the methods take `&mut self`).
pub struct OnlineStream {
    session: OnlineSession<'static>,
    shape: StreamShape,
    /// Set when a call was cancelled part way: the tracker's state is then
    /// that of a frame half pushed, so later calls are refused.
    broken: bool,
}

impl std::fmt::Debug for OnlineStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnlineStream")
            .field("views", &self.shape.views)
            .field("height", &self.shape.height)
            .field("width", &self.shape.width)
            .field("points", &self.session.points())
            .field("pushed", &self.session.frames_pushed())
            .finish()
    }
}

// Shells hold streams across threads (a Python call without the GIL).
const _: () = {
    const fn movable<T: Send>() {}
    movable::<OnlineStream>()
};

/// Polls a caller's `cancel` at each step of the tracker.
struct Poll<'a> {
    cancel: &'a mut dyn FnMut() -> bool,
    stop: bool,
}

impl Observer for Poll<'_> {
    fn progress(&mut self, _event: Event) {
        if !self.stop {
            self.stop = (self.cancel)();
        }
    }
    fn cancelled(&self) -> bool {
        self.stop
    }
}

impl OnlineStream {
    pub(super) fn new(session: OnlineSession<'static>, shape: StreamShape) -> Self {
        Self {
            session,
            shape,
            broken: false,
        }
    }

    /// Views V.
    pub fn views(&self) -> usize {
        self.shape.views
    }

    /// Frame height H.
    pub fn height(&self) -> usize {
        self.shape.height
    }

    /// Frame width W.
    pub fn width(&self) -> usize {
        self.shape.width
    }

    /// Bytes of one push: V*H*W*3.
    pub fn frame_len(&self) -> usize {
        self.shape.frame_len
    }

    /// Whether every push brings its frame's cameras.
    pub fn per_frame_cameras(&self) -> bool {
        self.shape.per_frame_cameras
    }

    /// Query points per view so far.
    pub fn points(&self) -> usize {
        self.session.points()
    }

    /// Frames pushed so far.
    pub fn frames_pushed(&self) -> usize {
        self.session.frames_pushed()
    }

    fn usable(&self) -> Result<()> {
        if self.broken {
            return Err(Error::Input(
                "the stream was cancelled during a push or finish: open a new one".into(),
            ));
        }
        Ok(())
    }

    /// Runs `call` under a [`Poll`] of `cancel`: asked once before (a stop
    /// there leaves the stream as it was), then at each step.
    fn polled<T>(
        &mut self,
        cancel: &mut dyn FnMut() -> bool,
        call: impl FnOnce(&mut OnlineSession<'static>, &mut dyn Observer) -> Result<T>,
    ) -> Result<T> {
        self.usable()?;
        if cancel() {
            return Err(Error::Cancelled);
        }
        let mut poll = Poll {
            cancel,
            stop: false,
        };
        let out = call(&mut self.session, &mut poll);
        if matches!(out, Err(Error::Cancelled)) {
            self.broken = true;
        }
        out
    }

    /// Pushes the next frame: `frames` is `[V][H][W][3]` RGB bytes (frame
    /// t of every view), `cameras` its cameras when the stream takes them
    /// per frame. Returns the frames that became final. `cancel` is asked
    /// before and during the work; `true` stops it with
    /// [`Error::Cancelled`] at the next point where the tracker checks (the
    /// stream is then unusable, unless the stop came before any work; a
    /// push whose work completed returns its frames).
    pub fn push(
        &mut self,
        frames: &[u8],
        cameras: Option<FrameCameraArrays<'_>>,
        cancel: &mut dyn FnMut() -> bool,
    ) -> Result<Vec<FinalFrame>> {
        self.usable()?;
        let s = self.shape;
        let frame = self.session.frames_pushed();
        if frames.len() != s.frame_len {
            return Err(Error::Shape(format!(
                "frame {frame}: frames have {} bytes, expected V*H*W*3 = {}*{}*{}*3 = {}",
                frames.len(),
                s.views,
                s.height,
                s.width,
                s.frame_len
            )));
        }
        if cameras.is_some() != s.per_frame_cameras {
            return Err(OnlineError::Cameras {
                frame,
                pushed: cameras.is_some(),
            }
            .into());
        }
        let cameras = cameras
            .map(|c| camera_arrays(s.views, &c))
            .transpose()
            .map_err(|e| match e {
                Error::Camera(m) => Error::Camera(format!("cameras of frame {frame}: {m}")),
                e => e,
            })?;
        let views: Vec<&[u8]> = frames.chunks_exact(s.frame_len / s.views).collect();
        self.polled(cancel, |session, obs| {
            session.push_with_observer(&views, cameras.as_ref(), obs)
        })
    }

    /// Adds `[V][M][3]` queries (t, x, y) after every view's existing ones;
    /// refused with [`OnlineError::LateQuery`] once they would change
    /// frames already returned.
    pub fn add_queries(&mut self, queries: &[f32]) -> Result<()> {
        self.usable()?;
        self.session.add_queries(queries)
    }

    /// Ends the stream; returns every frame not returned yet. Later calls
    /// are refused ([`OnlineError::Finished`]).
    pub fn finish(&mut self, cancel: &mut dyn FnMut() -> bool) -> Result<Vec<FinalFrame>> {
        self.polled(cancel, |session, obs| session.finish_with_observer(obs))
    }
}
