//! `mvtap.Tracker`: a tracker opened once, used for many clips, from any
//! number of threads.

use std::path::PathBuf;

use mvtap::binding::{Engine, OnlineArrays, Progress, RunOptions, SceneArrays};
use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyBytes};

use crate::arrays::{self, count, flag, text, type_name};
use crate::errors::{argument, guard, library};
use crate::online::{frame_camera, values, OnlineStream};
use crate::progress::Reporter;
use crate::result::Tracks;

/// A point tracker: a learned model (MV-TAP or CoTracker3 offline, as the
/// weights say) or the weight-free tracker (``Tracker.weight_free()``).
///
/// ``Tracker(weights)`` opens weights from a path (``str`` or
/// ``os.PathLike``: ``.safetensors``, memory-mapped, or a PyTorch
/// checkpoint ``.pth`` / ``.pt`` / ``.ckpt``) or from ``bytes`` of such a
/// file. One tracker can be used from several threads at once.
#[pyclass(frozen, module = "mvtap", name = "Tracker")]
pub struct Tracker {
    engine: Engine,
}

// `track` runs on the caller's thread with the GIL released; Python
// threads share one tracker.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<Engine>()
};

#[pymethods]
impl Tracker {
    #[new]
    fn new(py: Python<'_>, weights: &Bound<'_, PyAny>) -> PyResult<Self> {
        let engine = if let Ok(b) = weights.cast::<PyBytes>() {
            let bytes = b.as_bytes();
            py.detach(|| guard("Tracker(bytes)", || Engine::from_bytes(bytes)))?
        } else if let Ok(b) = weights.cast::<PyByteArray>() {
            let bytes = b.to_vec();
            py.detach(|| guard("Tracker(bytes)", || Engine::from_bytes(&bytes)))?
        } else if let Ok(path) = weights.extract::<PathBuf>() {
            if path.as_os_str().is_empty() {
                return Err(argument("weights: the path is empty"));
            }
            py.detach(|| guard("Tracker(path)", || Engine::from_file(&path)))?
        } else {
            return Err(argument(format!(
                "weights must be a path (str or os.PathLike) or bytes, got {}",
                type_name(weights)
            )));
        };
        Ok(Self { engine })
    }

    /// The weight-free tracker: pyramidal Lucas-Kanade in each view,
    /// triangulated across the cameras with the occlusion model when the
    /// scene has intrinsics and extrinsics. Needs no weights.
    #[staticmethod]
    fn weight_free() -> Self {
        Self {
            engine: Engine::weight_free(),
        }
    }

    /// What it runs: ``mvtap``, ``cotracker3`` or ``weight-free``.
    #[getter]
    fn name(&self) -> &str {
        self.engine.name()
    }

    fn __repr__(&self) -> String {
        format!("mvtap.Tracker({:?})", self.engine.name())
    }

    /// Tracks query points through a (multi-view) video.
    ///
    /// See the stub ``mvtap/__init__.pyi`` or ``docs/python.md`` for every
    /// argument's shape, dtype and convention. Returns ``mvtap.Tracks``.
    #[pyo3(signature = (
        video, queries = None, grid_size = None, intrinsics = None, extrinsics = None,
        iters = None, resolution = None, precision = None, support_grid = None,
        backward = None, progress = None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn track(
        &self,
        py: Python<'_>,
        video: &Bound<'_, PyAny>,
        queries: Option<&Bound<'_, PyAny>>,
        grid_size: Option<&Bound<'_, PyAny>>,
        intrinsics: Option<&Bound<'_, PyAny>>,
        extrinsics: Option<&Bound<'_, PyAny>>,
        iters: Option<&Bound<'_, PyAny>>,
        resolution: Option<&Bound<'_, PyAny>>,
        precision: Option<&Bound<'_, PyAny>>,
        support_grid: Option<&Bound<'_, PyAny>>,
        backward: Option<&Bound<'_, PyAny>>,
        progress: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Tracks> {
        let given = |o: Option<&Bound<'_, PyAny>>| o.filter(|o| !o.is_none()).is_some();
        let opt_count = |name: &str, o: Option<&Bound<'_, PyAny>>, default: usize| match o {
            Some(o) if !o.is_none() => count(name, o),
            _ => Ok(default),
        };
        let opt_text = |name: &str, o: Option<&Bound<'_, PyAny>>, default: &str| match o {
            Some(o) if !o.is_none() => text(name, o),
            _ => Ok(default.to_string()),
        };
        let grid_size = opt_count("grid_size", grid_size, 0)?;
        let iters = opt_count("iters", iters, RunOptions::default().iters)?;
        let support_grid = opt_count("support_grid", support_grid, 0)?;
        let backward = match backward {
            Some(b) if !b.is_none() => flag("backward", b)?,
            _ => false,
        };
        let resolution = opt_text("resolution", resolution, "model")?;
        let precision = opt_text("precision", precision, "exact")?;
        let options = RunOptions {
            support_grid,
            backward,
            ..RunOptions::from_words(iters, &resolution, &precision).map_err(library)?
        };
        options.check().map_err(library)?;

        let video = arrays::video(video)?;
        let shape = video.shape().to_vec();
        let (v, t, h, w) = match shape[..] {
            [v, t, h, w, _] => (v, t, h, w),
            [t, h, w, _] => (1, t, h, w),
            _ => unreachable!("arrays::video checks the rank"),
        };
        let queries = match queries.filter(|q| !q.is_none()) {
            Some(q) => {
                if grid_size > 0 {
                    return Err(argument(
                        "give queries or grid_size, not both (grid_size makes the queries)",
                    ));
                }
                Some(arrays::float32(
                    "queries",
                    q,
                    if v == 1 {
                        "(N, 3) or (1, N, 3) as (t, x, y)"
                    } else {
                        "(V, N, 3) as (t, x, y), V the video's views"
                    },
                    |s| match s {
                        [vq, _, 3] => *vq == v,
                        [_, 3] => v == 1,
                        _ => false,
                    },
                )?)
            }
            None => None,
        };
        if given(intrinsics) != given(extrinsics) {
            return Err(argument(
                "intrinsics and extrinsics are given together (or neither)",
            ));
        }
        let intrinsics = camera("intrinsics", intrinsics, 3, v, t)?;
        let extrinsics = camera("extrinsics", extrinsics, 4, v, t)?;
        if queries.is_none() && grid_size == 0 {
            return Err(argument(
                "no queries: give queries (V, N, 3) or grid_size >= 1",
            ));
        }

        let mut reporter = Reporter::new(py, progress)?;
        // Borrowed for the run: the video without a copy, the small
        // arrays as converted above.
        let video_ro = video.readonly();
        let queries_ro = queries.as_ref().map(|q| q.readonly());
        let intrinsics_ro = intrinsics.as_ref().map(|c| c.readonly());
        let extrinsics_ro = extrinsics.as_ref().map(|c| c.readonly());
        let arrays = SceneArrays {
            grid_size,
            intrinsics: intrinsics_ro.as_ref().map(slice).transpose()?,
            extrinsics: extrinsics_ro.as_ref().map(slice).transpose()?,
            ..SceneArrays::new(
                v,
                t,
                h,
                w,
                video_ro
                    .as_slice()
                    .map_err(|e| argument(format!("video is not contiguous: {e}")))?,
                queries_ro.as_ref().map(slice).transpose()?,
            )
        };
        let engine = &self.engine;
        let mut failure: Option<PyErr> = None;
        let outcome = py.detach(|| {
            let mut on_progress = |p: Progress| -> bool {
                Python::attach(|py| match reporter.report(py, p) {
                    Ok(cancel) => cancel,
                    Err(e) => {
                        failure = Some(e);
                        true
                    }
                })
            };
            guard("Tracker.track", || {
                let scene = arrays.scene()?;
                engine.track(&scene, &options, &mut on_progress)
            })
        });
        reporter.close(py);
        if let Some(e) = failure {
            return Err(e);
        }
        Tracks::new(py, outcome?)
    }

    /// Opens an online stream: frames pushed as they arrive
    /// (``OnlineStream.push``), each frame's tracks returned once final.
    ///
    /// See the stub ``mvtap/__init__.pyi`` or ``docs/python.md`` for the
    /// arguments. Returns ``mvtap.OnlineStream``.
    #[pyo3(signature = (
        height, width, queries, views = None, intrinsics = None, extrinsics = None,
        distortion = None, per_frame_cameras = false, iters = None, resolution = None,
        precision = None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn online(
        &self,
        py: Python<'_>,
        height: &Bound<'_, PyAny>,
        width: &Bound<'_, PyAny>,
        queries: &Bound<'_, PyAny>,
        views: Option<&Bound<'_, PyAny>>,
        intrinsics: Option<&Bound<'_, PyAny>>,
        extrinsics: Option<&Bound<'_, PyAny>>,
        distortion: Option<&Bound<'_, PyAny>>,
        per_frame_cameras: bool,
        iters: Option<&Bound<'_, PyAny>>,
        resolution: Option<&Bound<'_, PyAny>>,
        precision: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<OnlineStream> {
        let height = count("height", height)?;
        let width = count("width", width)?;
        let iters = match iters {
            Some(o) if !o.is_none() => count("iters", o)?,
            _ => RunOptions::default().iters,
        };
        let word = |name: &str, o: Option<&Bound<'_, PyAny>>, default: &str| match o {
            Some(o) if !o.is_none() => text(name, o),
            _ => Ok(default.to_string()),
        };
        let options = RunOptions::from_words(
            iters,
            &word("resolution", resolution, "model")?,
            &word("precision", precision, "exact")?,
        )
        .map_err(library)?;
        let q = arrays::float32(
            "queries",
            queries,
            "(V, N, 3) or (N, 3) as (t, x, y)",
            |s| matches!(s, [_, _, 3] | [_, 3]),
        )?;
        let from_queries = match q.shape() {
            [v, _, _] => *v,
            _ => 1,
        };
        let v = match views {
            Some(o) if !o.is_none() => count("views", o)?,
            _ => from_queries,
        };
        if v != from_queries {
            return Err(argument(format!(
                "queries have {from_queries} views (shape {}), views is {v}",
                arrays::fmt_shape(q.shape())
            )));
        }
        let given = |o: Option<&Bound<'_, PyAny>>| o.filter(|o| !o.is_none()).is_some();
        if given(intrinsics) != given(extrinsics) {
            return Err(argument(
                "intrinsics and extrinsics are given together (or neither)",
            ));
        }
        if per_frame_cameras && given(intrinsics) {
            return Err(argument(
                "per_frame_cameras=True: the cameras come with every push, give no intrinsics or extrinsics here",
            ));
        }
        let k = frame_camera("intrinsics", intrinsics, 3, v)?;
        let e = frame_camera("extrinsics", extrinsics, 4, v)?;
        let d = distortion
            .filter(|o| !o.is_none())
            .map(|o| {
                arrays::float32(
                    "distortion",
                    o,
                    &format!("(V, 5) with V={v}"),
                    |s| match s {
                        [dv, 5] => *dv == v,
                        [5] => v == 1,
                        _ => false,
                    },
                )
            })
            .transpose()?;
        let q_ro = q.readonly();
        let k_ro = k.as_ref().map(|c| c.readonly());
        let e_ro = e.as_ref().map(|c| c.readonly());
        let d_ro = d.as_ref().map(|c| c.readonly());
        let arrays = OnlineArrays {
            intrinsics: k_ro.as_ref().map(|a| values("intrinsics", a)).transpose()?,
            extrinsics: e_ro.as_ref().map(|a| values("extrinsics", a)).transpose()?,
            distortion: d_ro.as_ref().map(|a| values("distortion", a)).transpose()?,
            per_frame_cameras,
            ..OnlineArrays::new(v, height, width, values("queries", &q_ro)?)
        };
        let engine = &self.engine;
        let stream = py.detach(|| guard("Tracker.online", || engine.online(&arrays, &options)))?;
        Ok(OnlineStream::new(stream))
    }
}

/// An optional camera array: `(V, k, k)` or `(V, T, k, k)` float32.
fn camera<'py>(
    name: &str,
    o: Option<&Bound<'py, PyAny>>,
    side: usize,
    v: usize,
    t: usize,
) -> PyResult<Option<Bound<'py, PyArrayDyn<f32>>>> {
    o.filter(|o| !o.is_none())
        .map(|c| {
            arrays::float32(
                name,
                c,
                &format!("(V, {side}, {side}) or (V, T, {side}, {side}) with V={v}, T={t}"),
                |s| match s {
                    [vc, a, b] => (*vc, *a, *b) == (v, side, side),
                    [vc, tc, a, b] => (*vc, *tc, *a, *b) == (v, t, side, side),
                    _ => false,
                },
            )
        })
        .transpose()
}

/// The values of a converted (C-contiguous) array.
fn slice<'a>(a: &'a PyReadonlyArrayDyn<'_, f32>) -> PyResult<&'a [f32]> {
    a.as_slice()
        .map_err(|e| argument(format!("array is not contiguous: {e}")))
}
