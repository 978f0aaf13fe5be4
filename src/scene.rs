//! The data model: a [`Scene`] (frames, queries, cameras) goes into a
//! tracker and [`Tracks`] come out.
//!
//! Conventions: pixel centres are at integer coordinates (pixel (i, j)
//! covers [j-0.5, j+0.5] x [i-0.5, i+0.5]); points are (x, y), x right and
//! y down; intrinsics are pinhole K in pixels (only fx, fy, cx, cy are
//! read); extrinsics are 4x4 world-to-camera matrices [R | t]; optional
//! lens distortion is OpenCV's (k1, k2, p1, p2, k3) per view and frame
//! (frames stay as recorded; geometry undistorts pixels, see
//! [`crate::geometry::Distortion`]).
//!
//! Frames are a [`Video`]: bytes in memory (npz files, the C and wasm
//! APIs) or a [`FrameSource`] read on demand (frame folders, video files),
//! from which the trackers pull frames as their windows need them.

use std::borrow::Cow;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::io::frames::{FrameLayout, FrameSource, Video};

/// Tolerance on R^T R = I and the last row of an extrinsic matrix.
const RIGID_TOL: f64 = 1e-3;

/// A multi-view video with its cameras and query points.
///
/// The frames are borrowed, owned or streamed ([`Video`]): a scene made
/// from a benchmark or a synthetic scene borrows their video, a scene read
/// from an npz owns it ([`OwnedScene`]), a scene on a frame folder reads
/// frames when asked. The other arrays are small and owned.
#[derive(Debug, Clone)]
pub struct Scene<'a> {
    /// `[V][T][H][W][3]` RGB frames, in memory or streamed.
    pub video: Video<'a>,
    /// `[V][N][3]` queries (t, x, y): frame index (truncated to an integer;
    /// `T` marks "not queried in this view") and pixel coordinates.
    pub queries: Vec<f32>,
    /// `[V][T][3][3]` pinhole intrinsics in pixels; required by MV-TAP with
    /// the camera embedding, optional otherwise.
    pub intrinsics: Option<Vec<f32>>,
    /// `[V][T][4][4]` world-to-camera extrinsics (row-major).
    pub extrinsics: Option<Vec<f32>>,
    /// `[V][T][5]` OpenCV distortion (k1, k2, p1, p2, k3) of the frames as
    /// recorded; `None` (or all zero) for pinhole cameras. Needs the
    /// intrinsics and extrinsics.
    pub distortion: Option<Vec<f32>>,
    /// Views V.
    pub views: usize,
    /// Frames T per view.
    pub frames: usize,
    /// Frame height H in pixels.
    pub height: usize,
    /// Frame width W in pixels.
    pub width: usize,
    /// Query points N per view.
    pub points: usize,
}

/// A scene that owns its frames.
pub type OwnedScene = Scene<'static>;

/// Tracking results, at the scene's own resolution.
#[derive(Debug, Clone)]
pub struct Tracks {
    /// `[V][T][N][2]` (x, y) pixels.
    pub tracks: Vec<f32>,
    /// `[V][T][N]` probability that the point is visible (sigmoid of the logit).
    pub visibility: Vec<f32>,
    /// `[V][T][N]` probability that the estimate is within a few pixels.
    /// Trackers that estimate no confidence (and prediction files without
    /// one) give 1 everywhere.
    pub confidence: Vec<f32>,
    /// Views V.
    pub views: usize,
    /// Frames T.
    pub frames: usize,
    /// Points N.
    pub points: usize,
}

impl<'a> Scene<'a> {
    /// Checks shapes ([`Error::Shape`]), values ([`Error::Value`]) and
    /// cameras ([`Error::Camera`]).
    pub fn validate(&self) -> Result<()> {
        let (v, t, h, w, n) = (
            self.views,
            self.frames,
            self.height,
            self.width,
            self.points,
        );
        if v == 0 || t == 0 || h == 0 || w == 0 || n == 0 {
            return Err(Error::Shape(format!(
                "empty scene: V={v} T={t} H={h} W={w} N={n}"
            )));
        }
        self.video.check(&self.layout()).map_err(Error::Shape)?;
        if self.queries.len() != v * n * 3 {
            return Err(Error::Shape(format!(
                "queries have {} values, expected V*N*3 = {v}*{n}*3",
                self.queries.len()
            )));
        }
        for (i, q) in self.queries.chunks_exact(3).enumerate() {
            let (view, point) = (i / n, i % n);
            if !q.iter().all(|x| x.is_finite()) {
                return Err(Error::Value(format!(
                    "query {point} of view {view} has a non-finite value {q:?}"
                )));
            }
            if q[0] < 0.0 || q[0].trunc() as usize > t {
                return Err(Error::Value(format!(
                    "query {point} of view {view} is at frame {}, outside [0, {t}] ({t} marks not queried)",
                    q[0]
                )));
            }
            let inside =
                q[1] >= -0.5 && q[1] <= w as f32 - 0.5 && q[2] >= -0.5 && q[2] <= h as f32 - 0.5;
            if (q[0].trunc() as usize) < t && !inside {
                return Err(Error::Value(format!(
                    "query {point} of view {view} at ({}, {}) lies outside the {w}x{h} frame",
                    q[1], q[2]
                )));
            }
        }
        match (&self.intrinsics, &self.extrinsics) {
            (None, None) if self.distortion.is_some() => Err(Error::Camera(
                "distortion needs intrinsics and extrinsics".into(),
            )),
            (None, None) => Ok(()),
            (Some(k), Some(e)) => {
                self.validate_cameras(k, e)?;
                self.validate_distortion()
            }
            _ => Err(Error::Camera(
                "intrinsics and extrinsics must be given together".into(),
            )),
        }
    }

    fn validate_distortion(&self) -> Result<()> {
        let Some(d) = &self.distortion else {
            return Ok(());
        };
        let (v, t) = (self.views, self.frames);
        if d.len() != v * t * 5 {
            return Err(Error::Camera(format!(
                "distortion has {} values, expected V*T*5 = {v}*{t}*5",
                d.len()
            )));
        }
        for (i, c) in d.chunks_exact(5).enumerate() {
            if !c.iter().all(|x| x.is_finite()) {
                return Err(Error::Camera(format!(
                    "distortion of view {} frame {} is not finite: {c:?}",
                    i / t,
                    i % t
                )));
            }
        }
        Ok(())
    }

    /// A scene on a streamed frame source: its views, frames and size are
    /// the source's, `queries` are `[V][N][3]` (t, x, y) and the cameras as
    /// in the fields' docs. Validated.
    pub fn streamed(
        source: Arc<dyn FrameSource>,
        queries: Vec<f32>,
        intrinsics: Option<Vec<f32>>,
        extrinsics: Option<Vec<f32>>,
    ) -> Result<OwnedScene> {
        let views = source.views();
        let points = if views == 0 {
            0
        } else {
            queries.len() / (3 * views)
        };
        let scene = Scene {
            views,
            frames: source.frames(),
            height: source.height(),
            width: source.width(),
            points,
            video: Video::Stream(source),
            queries,
            intrinsics,
            extrinsics,
            distortion: None,
        };
        scene.validate()?;
        Ok(scene)
    }

    /// Views, frames and frame size.
    pub fn layout(&self) -> FrameLayout {
        FrameLayout {
            views: self.views,
            frames: self.frames,
            height: self.height,
            width: self.width,
        }
    }

    /// The bytes `[H][W][3]` of frame `t` of `view`: borrowed from an
    /// in-memory video, read (and owned) from a stream.
    pub fn frame(&self, view: usize, t: usize) -> Result<Cow<'_, [u8]>> {
        Ok(self.video.frame(&self.layout(), view, t)?)
    }

    /// The name of `view` (a frame folder's or video file's name;
    /// `view_<i>` for in-memory videos).
    pub fn view_name(&self, view: usize) -> String {
        self.video.view_name(view)
    }

    /// Whether the scene has intrinsics and extrinsics.
    pub fn has_cameras(&self) -> bool {
        self.intrinsics.is_some() && self.extrinsics.is_some()
    }

    /// The same scene borrowing this one's frames (the small arrays are copied).
    pub fn borrowed(&self) -> Scene<'_> {
        Scene {
            video: self.video.borrowed(),
            queries: self.queries.clone(),
            intrinsics: self.intrinsics.clone(),
            extrinsics: self.extrinsics.clone(),
            distortion: self.distortion.clone(),
            ..*self
        }
    }

    /// The same scene owning its frames (copies them if borrowed; a
    /// stream is shared).
    pub fn into_owned(self) -> OwnedScene {
        Scene {
            video: self.video.into_owned(),
            queries: self.queries,
            intrinsics: self.intrinsics,
            extrinsics: self.extrinsics,
            distortion: self.distortion,
            views: self.views,
            frames: self.frames,
            height: self.height,
            width: self.width,
            points: self.points,
        }
    }

    /// Writes the scene npz that [`Scene::from_npz`] reads (video, queries,
    /// and cameras when present). A streamed video is read whole for it.
    #[cfg(feature = "npz")]
    pub fn write_npz(&self, path: &std::path::Path) -> Result<()> {
        let (v, t, h, w, n) = (
            self.views,
            self.frames,
            self.height,
            self.width,
            self.points,
        );
        let mut z = crate::io::npz::NpzWriter::create(path)?;
        let gathered;
        let bytes = match self.video.bytes() {
            Some(b) => b,
            None => {
                let mut all = Vec::with_capacity(v * t * h * w * 3);
                for view in 0..v {
                    for f in 0..t {
                        all.extend_from_slice(&self.frame(view, f)?);
                    }
                }
                gathered = all;
                &gathered
            }
        };
        z.add_u8("video", &[v, t, h, w, 3], bytes)?;
        z.add_f32("queries", &[v, n, 3], &self.queries)?;
        if let (Some(k), Some(e)) = (&self.intrinsics, &self.extrinsics) {
            z.add_f32("intrinsics", &[v, t, 3, 3], k)?;
            z.add_f32("extrinsics", &[v, t, 4, 4], e)?;
            if let Some(d) = &self.distortion {
                z.add_f32("distortion", &[v, t, 5], d)?;
            }
        }
        z.finish()?;
        Ok(())
    }

    pub(crate) fn validate_cameras(&self, k: &[f32], e: &[f32]) -> Result<()> {
        let bad = |m: String| Err(Error::Camera(m));
        let (v, t) = (self.views, self.frames);
        if k.len() != v * t * 9 {
            return bad(format!(
                "intrinsics have {} values, expected V*T*3*3 = {v}*{t}*9",
                k.len()
            ));
        }
        if e.len() != v * t * 16 {
            return bad(format!(
                "extrinsics have {} values, expected V*T*4*4 = {v}*{t}*16",
                e.len()
            ));
        }
        for (i, kk) in k.chunks_exact(9).enumerate() {
            let (view, frame) = (i / t, i % t);
            if !kk.iter().all(|x| x.is_finite()) || kk[0] == 0.0 || kk[4] == 0.0 {
                return bad(format!(
                    "intrinsics of view {view} frame {frame} are singular or non-finite: {kk:?}"
                ));
            }
        }
        for (i, m) in e.chunks_exact(16).enumerate() {
            let (view, frame) = (i / t, i % t);
            let at = |r: usize, c: usize| m[r * 4 + c] as f64;
            if !m.iter().all(|x| x.is_finite()) {
                return bad(format!(
                    "extrinsics of view {view} frame {frame} are not finite"
                ));
            }
            let last_ok = at(3, 0).abs() < RIGID_TOL
                && at(3, 1).abs() < RIGID_TOL
                && at(3, 2).abs() < RIGID_TOL
                && (at(3, 3) - 1.0).abs() < RIGID_TOL;
            let mut err: f64 = 0.0;
            for a in 0..3 {
                for b in 0..3 {
                    let dotp: f64 = (0..3).map(|r| at(r, a) * at(r, b)).sum();
                    err = err.max((dotp - if a == b { 1.0 } else { 0.0 }).abs());
                }
            }
            let det = at(0, 0) * (at(1, 1) * at(2, 2) - at(1, 2) * at(2, 1))
                - at(0, 1) * (at(1, 0) * at(2, 2) - at(1, 2) * at(2, 0))
                + at(0, 2) * (at(1, 0) * at(2, 1) - at(1, 1) * at(2, 0));
            if !last_ok || err > RIGID_TOL || det <= 0.0 {
                return bad(format!(
                    "extrinsics of view {view} frame {frame} are not a rigid world-to-camera transform [R|t; 0 0 0 1] (|R^T R - I| = {err:.2e}, det R = {det:.3})"
                ));
            }
        }
        Ok(())
    }

    /// Reads a scene npz (`video` u8 (V,T,H,W,3), `queries` (V,N,3),
    /// optional `intrinsics` (V,T,3,3) and `extrinsics` (V,T,4,4), and with
    /// them optional `distortion` (V,T,5)), the video into memory.
    #[cfg(feature = "npz")]
    pub fn from_npz(path: &std::path::Path) -> Result<OwnedScene> {
        Self::read_npz(path, false)
    }

    /// [`Scene::from_npz`], except that a video stored uncompressed (as
    /// `np.savez` writes it) stays in the file and is read frame by frame
    /// as the trackers ask for frames ([`Video::Stream`]): a long video
    /// then costs one frame of memory. A compressed video is read whole.
    /// The file must not change while the scene is in use.
    #[cfg(feature = "npz")]
    pub fn open_npz(path: &std::path::Path) -> Result<OwnedScene> {
        Self::read_npz(path, true)
    }

    #[cfg(feature = "npz")]
    fn read_npz(path: &std::path::Path, stream: bool) -> Result<OwnedScene> {
        use crate::io::frames::npz::NpzVideo;
        let mut z = crate::io::npz::NpzReader::open(path)?;
        let streamed = match stream {
            true => z.stored("video")?,
            false => None,
        };
        let shape_err = |m: String| Error::Shape(format!("{}: {m}", path.display()));
        let dims = |shape: &[usize]| -> Result<[usize; 5]> {
            let d: [usize; 5] = shape.try_into().map_err(|_| {
                shape_err(format!("video has shape {shape:?}, expected (V,T,H,W,3)"))
            })?;
            if d[4] != 3 {
                return Err(shape_err(format!(
                    "video has {} channels, expected 3 (RGB)",
                    d[4]
                )));
            }
            Ok(d)
        };
        let (video, [v, t, h, w, _]) = match streamed {
            Some(stored) => {
                let d = dims(&stored.shape)?;
                if !matches!(stored.descr.as_str(), "|u1" | "<u1") {
                    return Err(shape_err(format!(
                        "video is {}, expected uint8",
                        stored.descr
                    )));
                }
                let source = NpzVideo::open(path, &stored)?;
                (Video::Stream(std::sync::Arc::new(source)), d)
            }
            None => {
                let a = z.read_u8("video")?;
                let d = dims(&a.shape)?;
                (Video::Memory(Cow::Owned(a.data)), d)
            }
        };
        let queries = z.read_f32("queries")?;
        if queries.shape.len() != 3 || queries.shape[0] != v || queries.shape[2] != 3 {
            return Err(shape_err(format!(
                "queries have shape {:?}, expected ({v},N,3)",
                queries.shape
            )));
        }
        let n = queries.shape[1];
        let mut cams = [None, None];
        for (slot, (name, tail)) in cams
            .iter_mut()
            .zip([("intrinsics", [3usize, 3]), ("extrinsics", [4, 4])])
        {
            if z.contains(name) {
                let a = z.read_f32(name)?;
                if a.shape != [v, t, tail[0], tail[1]] {
                    return Err(shape_err(format!(
                        "{name} have shape {:?}, expected ({v},{t},{},{})",
                        a.shape, tail[0], tail[1]
                    )));
                }
                *slot = Some(a.data);
            }
        }
        let [intrinsics, extrinsics] = cams;
        let distortion = if z.contains("distortion") {
            let a = z.read_f32("distortion")?;
            if a.shape != [v, t, 5] {
                return Err(shape_err(format!(
                    "distortion has shape {:?}, expected ({v},{t},5)",
                    a.shape
                )));
            }
            Some(a.data)
        } else {
            None
        };
        let scene = Scene {
            video,
            queries: queries.data,
            intrinsics,
            extrinsics,
            distortion,
            views: v,
            frames: t,
            height: h,
            width: w,
            points: n,
        };
        scene.validate().map_err(|e| shape_err(e.to_string()))?;
        Ok(scene)
    }
}

impl Tracks {
    /// The index of entry (`view`, `frame`, `point`) in `visibility` and
    /// `confidence` (`tracks` holds its (x, y) at twice this index); the
    /// arrays are row-major `[V][T][N]`.
    #[inline]
    pub fn index(&self, view: usize, frame: usize, point: usize) -> usize {
        debug_assert!(view < self.views && frame < self.frames && point < self.points);
        (view * self.frames + frame) * self.points + point
    }

    /// Zero tracks, visibility and confidence for `views` x `frames` x
    /// `points` entries, to be filled in.
    pub fn zeros(views: usize, frames: usize, points: usize) -> Self {
        let n = views * frames * points;
        Self {
            tracks: vec![0.0; n * 2],
            visibility: vec![0.0; n],
            confidence: vec![0.0; n],
            views,
            frames,
            points,
        }
    }

    /// Puts every queried (view, point) back on its query at the query's
    /// frame: position (x, y) in pixels, visibility and confidence 1.
    /// `queries` is [`Scene::queries`] (`[V][N]` of (t, x, y)); views where
    /// a point is not queried (t >= T) and queries of another shape are
    /// left alone. The geometric steps (triangulation, trajectory
    /// placement) treat every entry as an estimate and may move one that
    /// disagrees with the other views; the query is exact by definition.
    pub fn pin_queries(&mut self, queries: &[f32]) {
        let (t_n, n) = (self.frames, self.points);
        if queries.len() != self.views * n * 3 {
            return;
        }
        for (k, q) in queries.chunks_exact(3).enumerate() {
            let (view, p) = (k / n, k % n);
            if !(q[0] >= 0.0 && q[0] < t_n as f32) {
                continue;
            }
            let i = (view * t_n + q[0] as usize) * n + p;
            self.tracks[2 * i] = q[1];
            self.tracks[2 * i + 1] = q[2];
            self.visibility[i] = 1.0;
            self.confidence[i] = 1.0;
        }
    }

    /// Reads `tracks` (V,T,N,2), `visibility` (V,T,N) and, if present,
    /// `confidence` (V,T,N; 1 everywhere when absent) from an npz file.
    #[cfg(feature = "npz")]
    pub fn from_npz(path: &std::path::Path) -> Result<Self> {
        let mut z = crate::io::npz::NpzReader::open(path)?;
        let tracks = z.read_f32("tracks")?;
        let shape_err = |m: String| Error::Shape(format!("{}: {m}", path.display()));
        let [v, t, n, two]: [usize; 4] = tracks.shape.as_slice().try_into().map_err(|_| {
            shape_err(format!(
                "tracks have shape {:?}, expected (V,T,N,2)",
                tracks.shape
            ))
        })?;
        if two != 2 {
            return Err(shape_err(format!(
                "tracks have shape {:?}, expected (V,T,N,2)",
                tracks.shape
            )));
        }
        let mut per_point = |name: &str, required: bool| -> Result<Option<Vec<f32>>> {
            if !required && !z.contains(name) {
                return Ok(None);
            }
            let a = z.read_f32(name)?;
            if a.shape != [v, t, n] {
                return Err(shape_err(format!(
                    "{name} has shape {:?}, expected ({v},{t},{n})",
                    a.shape
                )));
            }
            Ok(Some(a.data))
        };
        let visibility = per_point("visibility", true)?.unwrap_or_default();
        let confidence = per_point("confidence", false)?.unwrap_or_else(|| vec![1.0; v * t * n]);
        Ok(Self {
            tracks: tracks.data,
            visibility,
            confidence,
            views: v,
            frames: t,
            points: n,
        })
    }

    /// Writes `tracks` (V,T,N,2), `visibility` and `confidence` (V,T,N) as f32.
    #[cfg(feature = "npz")]
    pub fn write_npz(&self, path: &std::path::Path) -> Result<()> {
        let (v, t, n) = (self.views, self.frames, self.points);
        let mut z = crate::io::npz::NpzWriter::create(path)?;
        z.add_f32("tracks", &[v, t, n, 2], &self.tracks)?;
        z.add_f32("visibility", &[v, t, n], &self.visibility)?;
        z.add_f32("confidence", &[v, t, n], &self.confidence)?;
        z.finish()?;
        Ok(())
    }
}
