//! `mvtap.Tracks`: what `Tracker.track` returns.

use numpy::{PyArray1, PyArray3, PyArray4, PyArrayMethods};
use pyo3::prelude::*;

use crate::errors::argument;

/// Tracks of every query point in every view and frame.
///
/// * ``tracks``: float32 ``(V, T, N, 2)``, (x, y) in pixels of each view,
///   pixel centres at integer coordinates;
/// * ``visibility``: float32 ``(V, T, N)``, the probability that the
///   point is visible (not occluded) there;
/// * ``confidence``: float32 ``(V, T, N)``, the probability that the
///   estimate is within a few pixels (1 for the weight-free tracker);
/// * ``visible(threshold=0.6)``: bool ``(V, T, N)``,
///   ``visibility * confidence > threshold``.
///
/// V is 1 for a single-view ``(T, H, W, 3)`` video.
#[pyclass(frozen, module = "mvtap", name = "Tracks")]
pub struct Tracks {
    tracks: Py<PyArray4<f32>>,
    visibility: Py<PyArray3<f32>>,
    confidence: Py<PyArray3<f32>>,
    shape: (usize, usize, usize),
}

impl Tracks {
    /// The library's tracks as numpy arrays (the vectors are moved, not copied).
    pub fn new(py: Python<'_>, t: mvtap::Tracks) -> PyResult<Self> {
        let (v, f, n) = (t.views, t.frames, t.points);
        Ok(Self {
            tracks: PyArray1::from_vec(py, t.tracks)
                .reshape([v, f, n, 2])?
                .unbind(),
            visibility: PyArray1::from_vec(py, t.visibility)
                .reshape([v, f, n])?
                .unbind(),
            confidence: PyArray1::from_vec(py, t.confidence)
                .reshape([v, f, n])?
                .unbind(),
            shape: (v, f, n),
        })
    }
}

#[pymethods]
impl Tracks {
    /// float32 (V, T, N, 2): (x, y) in pixels.
    #[getter]
    fn tracks<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray4<f32>> {
        self.tracks.bind(py).clone()
    }

    /// float32 (V, T, N): probability that the point is visible.
    #[getter]
    fn visibility<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        self.visibility.bind(py).clone()
    }

    /// float32 (V, T, N): probability that the estimate is within a few pixels.
    #[getter]
    fn confidence<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        self.confidence.bind(py).clone()
    }

    /// bool (V, T, N): visibility * confidence > threshold (the rule of
    /// `mvtap track`'s CSV and JSON `visible`).
    #[pyo3(signature = (threshold = mvtap::eval::metrics::VISIBLE_THRESHOLD))]
    fn visible<'py>(
        &self,
        py: Python<'py>,
        threshold: f32,
    ) -> PyResult<Bound<'py, PyArray3<bool>>> {
        if !threshold.is_finite() {
            return Err(argument(format!(
                "threshold must be a finite number, got {threshold}"
            )));
        }
        let vis = self.visibility.bind(py).readonly();
        let conf = self.confidence.bind(py).readonly();
        let contiguous = |e: numpy::AsSliceError| argument(format!("tracks: {e}"));
        let mask = mvtap::track_files::visible_mask(
            vis.as_slice().map_err(contiguous)?,
            conf.as_slice().map_err(contiguous)?,
            threshold,
        );
        let (v, f, n) = self.shape;
        PyArray1::from_vec(py, mask).reshape([v, f, n])
    }

    fn __repr__(&self) -> String {
        let (v, f, n) = self.shape;
        format!("mvtap.Tracks(views={v}, frames={f}, points={n})")
    }
}
