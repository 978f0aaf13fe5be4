//! `mvtap.load_video`, `mvtap.load_cameras`, `mvtap.load_queries`: the
//! library's readers ([`mvtap::binding::files`]) with numpy arrays out.

use std::path::PathBuf;

use mvtap::binding::files::{self, ClipLayout};
use numpy::ndarray::Ix5;
use numpy::PyArray;
use numpy::{PyArray1, PyArray3, PyArray4, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::arrays::{self, type_name};
use crate::errors::{argument, guard};

/// One path or a list of paths (`str` / `os.PathLike`).
fn paths(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<PathBuf>> {
    if let Ok(p) = obj.extract::<PathBuf>() {
        return Ok(vec![p]);
    }
    let list: Vec<Bound<'_, PyAny>> = obj.extract().map_err(|_| {
        argument(format!(
            "{name} must be a path (str or os.PathLike) or a list of paths, got {}",
            type_name(obj)
        ))
    })?;
    list.iter()
        .map(|p| {
            p.extract::<PathBuf>().map_err(|_| {
                argument(format!(
                    "{name}: every entry must be a path, got {}",
                    type_name(p)
                ))
            })
        })
        .collect()
}

/// The `views=` selection: `None` or a list of view names.
fn select(views: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<String>>> {
    match views.filter(|v| !v.is_none()) {
        None => Ok(None),
        Some(v) => {
            if v.is_instance_of::<pyo3::types::PyString>() {
                return Err(argument("views must be a list of view names, got a str"));
            }
            v.extract::<Vec<String>>()
                .map(Some)
                .map_err(|_| argument("views must be a list of view names (str)"))
        }
    }
}

/// What a camera or query file is matched against: frames on disk (their
/// view and frame names, nothing decoded) or a video array (views `0`,
/// `1`, ...).
fn layout(
    py: Python<'_>,
    video: &Bound<'_, PyAny>,
    views: Option<&Bound<'_, PyAny>>,
) -> PyResult<ClipLayout> {
    let select = select(views)?;
    let as_array = video.hasattr("__array__")? || video.hasattr("__array_interface__")?;
    if as_array || video.is_instance_of::<pyo3::types::PyList>() && paths("video", video).is_err() {
        if select.is_some() {
            return Err(argument(
                "views selects views of frames on disk; with a video array, index the array",
            ));
        }
        let arr = arrays::video(video)?;
        return Ok(match arr.shape()[..] {
            [v, t, h, w, _] => ClipLayout::numbered(v, t, h, w),
            [t, h, w, _] => ClipLayout::numbered(1, t, h, w),
            _ => unreachable!("arrays::video checks the rank"),
        });
    }
    let paths = paths("video", video)?;
    py.detach(|| {
        guard("reading the video's views", || {
            ClipLayout::open(&paths, select.as_deref())
        })
    })
}

/// Reads every frame of a clip into a uint8 array (V, T, H, W, 3).
#[pyfunction]
#[pyo3(signature = (path, views = None))]
pub fn load_video<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
    views: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray<u8, Ix5>>> {
    let paths = paths("path", path)?;
    let select = select(views)?;
    let read = py.detach(|| {
        guard("load_video", || {
            files::read_video(&paths, select.as_deref())
        })
    })?;
    let l = &read.layout;
    let shape = [l.views.len(), l.frames, l.height, l.width, 3];
    PyArray1::from_vec(py, read.video).reshape(shape)
}

/// (intrinsics (V, T, 3, 3), extrinsics (V, T, 4, 4)), float32.
type Cameras<'py> = (Bound<'py, PyArray4<f32>>, Bound<'py, PyArray4<f32>>);

/// Reads cameras: (intrinsics (V, T, 3, 3), extrinsics (V, T, 4, 4)) float32.
#[pyfunction]
#[pyo3(signature = (path, video, views = None))]
pub fn load_cameras<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
    video: &Bound<'py, PyAny>,
    views: Option<&Bound<'py, PyAny>>,
) -> PyResult<Cameras<'py>> {
    let path: PathBuf = path
        .extract()
        .map_err(|_| argument(format!("path must be a path, got {}", type_name(path))))?;
    let layout = layout(py, video, views)?;
    let cams = py.detach(|| guard("load_cameras", || files::read_cameras(&path, &layout)))?;
    if let Some(d) = &cams.distortion {
        if d.iter().any(|&k| k != 0.0) {
            return Err(argument(format!(
                "{}: the cameras have lens distortion, which Tracker.track does not take (pinhole cameras only): undistort the frames first, or track with `mvtap track --cameras`",
                path.display()
            )));
        }
    }
    let (v, t) = (cams.views, cams.frames);
    let k = PyArray1::from_vec(py, cams.intrinsics).reshape([v, t, 3, 3])?;
    let e = PyArray1::from_vec(py, cams.extrinsics).reshape([v, t, 4, 4])?;
    Ok((k, e))
}

/// Reads query points: float32 (V, N, 3) as (t, x, y).
#[pyfunction]
#[pyo3(signature = (path, video, views = None))]
pub fn load_queries<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
    video: &Bound<'py, PyAny>,
    views: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let path: PathBuf = path
        .extract()
        .map_err(|_| argument(format!("path must be a path, got {}", type_name(path))))?;
    let layout = layout(py, video, views)?;
    let v = layout.views.len();
    let q = py.detach(|| guard("load_queries", || files::read_queries(&path, &layout)))?;
    PyArray1::from_vec(py, q.queries).reshape([v, q.points, 3])
}
