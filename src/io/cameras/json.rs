//! mvtap's camera JSON (documented in README.md):
//!
//! ```json
//! {
//!   "convention": "world_to_camera",
//!   "views": {
//!     "cam0": { "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
//!               "R": [[...], [...], [...]], "t": [tx, ty, tz],
//!               "distortion": [k1, k2, p1, p2, k3] },
//!     "cam1": { "K": ..., "matrix": [[4x4]] },
//!     "cam2": { "K": ..., "frames": [ { "R": ..., "t": ... }, ... ] }
//!   }
//! }
//! ```
//!
//! `convention` is required (`world_to_camera` or `camera_to_world`: the
//! pose R, t or matrix maps world to camera, or camera to world); K uses
//! mvtap's pixels (centres at integers). A view is static, or has
//! `frames`, one object per frame whose missing fields (K, distortion, the
//! pose) come from the view. `distortion` has 4 or 5 values (OpenCV
//! order).

use std::path::Path;

use serde_json::{Map, Value};

use super::{match_views, Camera, CameraRequest, InputFileError, ViewCameras};
use crate::io::input_file::read_text;

/// Which way the poses in the file map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Convention {
    WorldToCamera,
    CameraToWorld,
}

/// Reads the JSON camera file at `path` for `request`'s views.
pub fn read(path: &Path, request: &CameraRequest<'_>) -> Result<Vec<ViewCameras>, InputFileError> {
    parse(path, &read_text(path)?, request)
}

/// [`read`] on text already read (`path` names it in messages).
pub fn parse(
    path: &Path,
    text: &str,
    request: &CameraRequest<'_>,
) -> Result<Vec<ViewCameras>, InputFileError> {
    let root: Value = crate::io::json_strict::parse(text)
        .map_err(|e| InputFileError::at(path, e.line(), format!("invalid JSON: {e}")))?;
    let err = |m: String| InputFileError::new(path, m);
    let root = root
        .as_object()
        .ok_or_else(|| err("expected a JSON object with `convention` and `views`".into()))?;
    let convention = match root.get("convention").and_then(Value::as_str) {
        Some("world_to_camera") => Convention::WorldToCamera,
        Some("camera_to_world") => Convention::CameraToWorld,
        Some(other) => {
            return Err(err(format!(
                "convention `{other}` is neither world_to_camera nor camera_to_world"
            )))
        }
        None => {
            return Err(err(
                "`convention` is required: \"world_to_camera\" or \"camera_to_world\" (which way R, t / matrix map)".into(),
            ))
        }
    };
    let views = root
        .get("views")
        .and_then(Value::as_object)
        .ok_or_else(|| err("`views` must be an object: view name -> camera".into()))?;
    let names: Vec<String> = views.keys().cloned().collect();
    let index = match_views(path, request, &names)?;
    let mut out = Vec::with_capacity(index.len());
    for i in index {
        let name = &names[i];
        let view = views[name]
            .as_object()
            .ok_or_else(|| err(format!("view {name}: expected an object")))?;
        match view.get("frames") {
            None => out.push(ViewCameras::Static(Box::new(camera(
                path, name, None, view, view, convention,
            )?))),
            Some(Value::Array(frames)) => {
                let cams = frames
                    .iter()
                    .enumerate()
                    .map(|(f, fr)| {
                        let fr = fr.as_object().ok_or_else(|| {
                            err(format!("view {name} frame {f}: expected an object"))
                        })?;
                        camera(path, name, Some(f), fr, view, convention)
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                out.push(ViewCameras::PerFrame(cams));
            }
            Some(_) => return Err(err(format!("view {name}: `frames` must be a list"))),
        }
    }
    Ok(out)
}

/// One camera from `obj`, falling back to `view` for absent fields.
fn camera(
    path: &Path,
    name: &str,
    frame: Option<usize>,
    obj: &Map<String, Value>,
    view: &Map<String, Value>,
    convention: Convention,
) -> Result<Camera, InputFileError> {
    let whom = match frame {
        Some(f) => format!("view {name} frame {f}"),
        None => format!("view {name}"),
    };
    let err = |m: String| InputFileError::new(path, format!("{whom}: {m}"));
    let get = |key: &str| obj.get(key).or_else(|| view.get(key));
    let k = matrix(get("K").ok_or_else(|| err("`K` is missing".into()))?, 3, 3)
        .map_err(|m| err(format!("K: {m}")))?;
    let mut distortion = [0.0; 5];
    if let Some(d) = get("distortion") {
        let d = numbers(d).map_err(|m| err(format!("distortion: {m}")))?;
        if !(d.len() == 4 || d.len() == 5) {
            return Err(err(format!(
                "distortion has {} values, expected 4 or 5 (k1 k2 p1 p2 [k3])",
                d.len()
            )));
        }
        distortion[..d.len()].copy_from_slice(&d);
    }
    // The pose comes as a whole from one level: the frame's, else the view's.
    let pose_of = |m: &Map<String, Value>| m.contains_key("matrix") || m.contains_key("R");
    let src = if pose_of(obj) { obj } else { view };
    let mut m = [0.0; 16];
    if let Some(mat) = src.get("matrix") {
        if src.contains_key("R") || src.contains_key("t") {
            return Err(err("give either `matrix` or `R` and `t`, not both".into()));
        }
        m.copy_from_slice(&matrix(mat, 4, 4).map_err(|e| err(format!("matrix: {e}")))?);
    } else {
        let r = matrix(
            src.get("R")
                .ok_or_else(|| err("the pose (`R` and `t`, or `matrix`) is missing".into()))?,
            3,
            3,
        )
        .map_err(|e| err(format!("R: {e}")))?;
        let t = numbers(src.get("t").ok_or_else(|| err("`t` is missing".into()))?)
            .map_err(|e| err(format!("t: {e}")))?;
        if t.len() != 3 {
            return Err(err(format!("t has {} values, expected 3", t.len())));
        }
        m = Camera::from_k_r_t(
            [0.0; 9],
            r.try_into().expect("3x3"),
            [t[0], t[1], t[2]],
            [0.0; 5],
        )
        .world_to_camera;
    }
    let mut cam = Camera {
        k: k.try_into().expect("3x3"),
        world_to_camera: m,
        distortion,
    };
    // Check the rotation as given (the inverse of a non-rotation is none either).
    cam.check().map_err(err)?;
    if convention == Convention::CameraToWorld {
        cam.world_to_camera = invert_rigid(&m);
    }
    Ok(cam)
}

/// `[R | t]^-1 = [R^T | -R^T t]` of a row-major rigid 4x4.
fn invert_rigid(m: &[f64; 16]) -> [f64; 16] {
    let mut out = [0.0; 16];
    for i in 0..3 {
        for j in 0..3 {
            out[i * 4 + j] = m[j * 4 + i];
        }
        out[i * 4 + 3] = -(0..3).map(|j| m[j * 4 + i] * m[j * 4 + 3]).sum::<f64>();
    }
    out[15] = 1.0;
    out
}

fn numbers(v: &Value) -> Result<Vec<f64>, String> {
    let a = v.as_array().ok_or("expected a list of numbers")?;
    a.iter()
        .map(|x| {
            x.as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("`{x}` is not a finite number"))
        })
        .collect()
}

/// A `rows` x `cols` matrix as nested lists (or one flat row-major list).
fn matrix(v: &Value, rows: usize, cols: usize) -> Result<Vec<f64>, String> {
    let a = v.as_array().ok_or("expected a list")?;
    let flat = if a.iter().all(Value::is_array) {
        if a.len() != rows {
            return Err(format!("{} rows, expected {rows}", a.len()));
        }
        let mut out = Vec::with_capacity(rows * cols);
        for row in a {
            let r = numbers(row)?;
            if r.len() != cols {
                return Err(format!("a row has {} values, expected {cols}", r.len()));
            }
            out.extend(r);
        }
        out
    } else {
        numbers(v)?
    };
    if flat.len() != rows * cols {
        return Err(format!("{} values, expected {rows}x{cols}", flat.len()));
    }
    Ok(flat)
}
