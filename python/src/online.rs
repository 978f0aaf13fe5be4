//! `mvtap.OnlineStream` and `mvtap.FinalFrame`: what `Tracker.online`
//! returns, over the binding core's `OnlineStream`.

use std::sync::Mutex;

use mvtap::binding::{self, FrameCameraArrays};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::arrays;
use crate::errors::{argument, guard};

/// An online stream: frames pushed as they arrive, each frame's tracks
/// returned once final (``mvtap.FinalFrame``), in order, each exactly once.
/// For the learned models, the frames concatenated are bit for bit what
/// ``Tracker.track`` gives on the whole clip. From ``Tracker.online``.
#[pyclass(frozen, module = "mvtap", name = "OnlineStream")]
pub struct OnlineStream {
    // A Mutex: one call at a time, from whichever thread (the GIL is
    // released during push and finish).
    stream: Mutex<binding::OnlineStream>,
}

impl OnlineStream {
    pub fn new(stream: binding::OnlineStream) -> Self {
        Self {
            stream: Mutex::new(stream),
        }
    }

    /// `f` of the stream, the lock taken with the GIL released (a push on
    /// another thread holds the lock and re-attaches to check Ctrl-C).
    fn read<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&binding::OnlineStream) -> T + Send,
    ) -> T {
        py.detach(|| f(&self.stream.lock().unwrap_or_else(|p| p.into_inner())))
    }
}

/// One frame's final tracks.
///
/// * ``frame``: its index in the stream;
/// * ``tracks``: float32 ``(V, N, 2)``, (x, y) in pixels;
/// * ``visibility``, ``confidence``: float32 ``(V, N)``.
#[pyclass(frozen, module = "mvtap", name = "FinalFrame")]
pub struct FinalFrame {
    #[pyo3(get)]
    frame: usize,
    tracks: Py<PyArray3<f32>>,
    visibility: Py<PyArray2<f32>>,
    confidence: Py<PyArray2<f32>>,
    shape: (usize, usize),
}

impl FinalFrame {
    fn new(py: Python<'_>, f: mvtap::tracker::FinalFrame) -> PyResult<Self> {
        let (v, n) = (f.views, f.points);
        Ok(Self {
            frame: f.frame,
            tracks: PyArray1::from_vec(py, f.tracks)
                .reshape([v, n, 2])?
                .unbind(),
            visibility: PyArray1::from_vec(py, f.visibility)
                .reshape([v, n])?
                .unbind(),
            confidence: PyArray1::from_vec(py, f.confidence)
                .reshape([v, n])?
                .unbind(),
            shape: (v, n),
        })
    }
}

#[pymethods]
impl FinalFrame {
    /// float32 (V, N, 2): (x, y) in pixels.
    #[getter]
    fn tracks<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        self.tracks.bind(py).clone()
    }

    /// float32 (V, N): probability that the point is visible.
    #[getter]
    fn visibility<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        self.visibility.bind(py).clone()
    }

    /// float32 (V, N): probability that the estimate is within a few pixels.
    #[getter]
    fn confidence<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        self.confidence.bind(py).clone()
    }

    fn __repr__(&self) -> String {
        let (v, n) = self.shape;
        format!(
            "mvtap.FinalFrame(frame={}, views={v}, points={n})",
            self.frame
        )
    }
}

/// A camera array of one frame: `(V, k, k)` float32 (`(k, k)` for one view).
pub fn frame_camera<'py>(
    name: &str,
    o: Option<&Bound<'py, PyAny>>,
    side: usize,
    v: usize,
) -> PyResult<Option<Bound<'py, PyArrayDyn<f32>>>> {
    o.filter(|o| !o.is_none())
        .map(|c| {
            arrays::float32(
                name,
                c,
                &format!("(V, {side}, {side}) with V={v}"),
                |s| match s {
                    [vc, a, b] => (*vc, *a, *b) == (v, side, side),
                    [a, b] => v == 1 && (*a, *b) == (side, side),
                    _ => false,
                },
            )
        })
        .transpose()
}

/// The values of a converted (C-contiguous) array.
pub fn values<'a, T: numpy::Element>(
    name: &str,
    a: &'a numpy::PyReadonlyArrayDyn<'_, T>,
) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|e| argument(format!("{name} is not contiguous: {e}")))
}

/// Runs `call` on the stream with the GIL released; Ctrl-C stops it
/// (KeyboardInterrupt) at the tracker's next step.
fn detached<T: Send>(
    py: Python<'_>,
    what: &str,
    stream: &Mutex<binding::OnlineStream>,
    call: impl FnOnce(&mut binding::OnlineStream, &mut dyn FnMut() -> bool) -> mvtap::Result<T> + Send,
) -> PyResult<T> {
    let mut interrupt: Option<PyErr> = None;
    let out = py.detach(|| {
        // A poisoned lock is only left by a panic, which `guard` catches
        // inside the lock: the stream's own checks still hold.
        let mut s = stream.lock().unwrap_or_else(|p| p.into_inner());
        let mut cancel = || {
            Python::attach(|py| match py.check_signals() {
                Ok(()) => false,
                Err(e) => {
                    interrupt = Some(e);
                    true
                }
            })
        };
        guard(what, || call(&mut s, &mut cancel))
    });
    if let Some(e) = interrupt {
        return Err(e);
    }
    out
}

fn frames_out(
    py: Python<'_>,
    frames: Vec<mvtap::tracker::FinalFrame>,
) -> PyResult<Vec<FinalFrame>> {
    frames.into_iter().map(|f| FinalFrame::new(py, f)).collect()
}

#[pymethods]
impl OnlineStream {
    /// Pushes the next frame of every view: uint8 RGB ``(V, H, W, 3)``, or
    /// ``(H, W, 3)`` for one view; ``intrinsics`` ``(V, 3, 3)`` and
    /// ``extrinsics`` ``(V, 4, 4)`` are the frame's cameras when the
    /// stream was opened with ``per_frame_cameras=True``. Returns the
    /// frames that became final (a list of ``mvtap.FinalFrame``).
    #[pyo3(signature = (frames, intrinsics = None, extrinsics = None))]
    fn push(
        &self,
        py: Python<'_>,
        frames: &Bound<'_, PyAny>,
        intrinsics: Option<&Bound<'_, PyAny>>,
        extrinsics: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Vec<FinalFrame>> {
        let (v, h, w) = self.read(py, |s| (s.views(), s.height(), s.width()));
        let frames = arrays::frames(frames)?;
        let shape = frames.shape().to_vec();
        let fits = match shape[..] {
            [fv, fh, fw, _] => (fv, fh, fw) == (v, h, w),
            [fh, fw, _] => v == 1 && (fh, fw) == (h, w),
            _ => false,
        };
        if !fits {
            return Err(argument(format!(
                "frames has shape {}, expected ({v}, {h}, {w}, 3){}",
                arrays::fmt_shape(&shape),
                if v == 1 { " or (H, W, 3)" } else { "" }
            )));
        }
        let k = frame_camera("intrinsics", intrinsics, 3, v)?;
        let e = frame_camera("extrinsics", extrinsics, 4, v)?;
        if k.is_some() != e.is_some() {
            return Err(argument(
                "intrinsics and extrinsics are given together (or neither)",
            ));
        }
        let frames_ro = frames.readonly();
        let k_ro = k.as_ref().map(|c| c.readonly());
        let e_ro = e.as_ref().map(|c| c.readonly());
        let bytes = values("frames", &frames_ro)?;
        let cameras = match (&k_ro, &e_ro) {
            (Some(k), Some(e)) => Some(FrameCameraArrays {
                intrinsics: values("intrinsics", k)?,
                extrinsics: values("extrinsics", e)?,
                distortion: None,
            }),
            _ => None,
        };
        let out = detached(py, "OnlineStream.push", &self.stream, |s, cancel| {
            s.push(bytes, cameras, cancel)
        })?;
        frames_out(py, out)
    }

    /// Adds queries after every view's existing ones: float ``(V, M, 3)``
    /// (``(M, 3)`` for one view) as (t, x, y). Refused (InputError) once
    /// they would change frames already returned.
    fn add_queries(&self, py: Python<'_>, queries: &Bound<'_, PyAny>) -> PyResult<()> {
        let v = self.read(py, |s| s.views());
        let q = arrays::float32(
            "queries",
            queries,
            &format!("(V, M, 3) as (t, x, y) with V={v}"),
            |sh| match sh {
                [vq, _, 3] => *vq == v,
                [_, 3] => v == 1,
                _ => false,
            },
        )?;
        let ro = q.readonly();
        let q = values("queries", &ro)?;
        detached(py, "OnlineStream.add_queries", &self.stream, |s, _| {
            s.add_queries(q)
        })
    }

    /// Ends the stream; returns every frame not returned yet.
    fn finish(&self, py: Python<'_>) -> PyResult<Vec<FinalFrame>> {
        let out = detached(py, "OnlineStream.finish", &self.stream, |s, cancel| {
            s.finish(cancel)
        })?;
        frames_out(py, out)
    }

    /// Views V.
    #[getter]
    fn views(&self, py: Python<'_>) -> usize {
        self.read(py, |s| s.views())
    }

    /// Query points per view so far.
    #[getter]
    fn points(&self, py: Python<'_>) -> usize {
        self.read(py, |s| s.points())
    }

    /// Frames pushed so far.
    #[getter]
    fn frames_pushed(&self, py: Python<'_>) -> usize {
        self.read(py, |s| s.frames_pushed())
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        self.read(py, |s| {
            format!(
                "mvtap.OnlineStream(views={}, height={}, width={}, points={}, pushed={})",
                s.views(),
                s.height(),
                s.width(),
                s.points(),
                s.frames_pushed()
            )
        })
    }
}
