//! Array-likes (numpy arrays, torch tensors on the CPU, lists) to
//! contiguous numpy arrays of the dtype the core takes, converted at most
//! once; a C-contiguous uint8 video is used as it is. Every failure is an
//! `mvtap.InputError` naming the argument.

use numpy::{PyArrayDescrMethods, PyArrayDyn, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::argument;

/// `obj` as a numpy array (`np.asarray`: no copy for an array, a CPU
/// tensor, anything with `__array__`).
fn as_array<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyUntypedArray>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,)).map_err(|e| {
        argument(format!(
            "{name}: cannot be read as an array ({})",
            describe(py, &e)
        ))
    })?;
    arr.cast_into::<PyUntypedArray>()
        .map_err(|_| argument(format!("{name}: numpy.asarray did not give an array")))
}

/// What an exception says, for a message of ours.
fn describe(py: Python<'_>, e: &PyErr) -> String {
    e.value(py)
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "unreadable error".into())
}

/// The dtype's kind character (`b` bool, `i` int, `u` uint, `f` float, ...).
fn kind(arr: &Bound<'_, PyUntypedArray>) -> PyResult<char> {
    let k: String = arr.dtype().getattr("kind")?.extract()?;
    Ok(k.chars().next().unwrap_or('?'))
}

fn dtype_name(arr: &Bound<'_, PyUntypedArray>) -> String {
    arr.dtype()
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// `arr` converted to a C-contiguous array of `dtype` (one copy, or none
/// when it already is one).
fn contiguous<'py>(arr: &Bound<'py, PyUntypedArray>, dtype: &str) -> PyResult<Bound<'py, PyAny>> {
    let np = arr.py().import("numpy")?;
    let kwargs = pyo3::types::PyDict::new(arr.py());
    kwargs.set_item("dtype", np.getattr(dtype)?)?;
    np.call_method("ascontiguousarray", (arr,), Some(&kwargs))
}

/// The video: uint8 RGB, `(V, T, H, W, 3)` or `(T, H, W, 3)` (one view).
/// A C-contiguous uint8 array is borrowed; integer arrays with values in
/// 0..=255 are converted once; floats are refused (their scale is unknown).
pub fn video<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    rgb("video", obj, &[5, 4], "(V, T, H, W, 3) or (T, H, W, 3)")
}

/// One frame of every view for an online push: uint8 RGB `(V, H, W, 3)`
/// or `(H, W, 3)` (one view), converted as [`video`] converts.
pub fn frames<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    rgb("frames", obj, &[4, 3], "(V, H, W, 3) or (H, W, 3)")
}

/// `obj` as C-contiguous uint8 RGB of one of the `ranks` (last side 3).
fn rgb<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    ranks: &[usize],
    expected: &str,
) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    let arr = as_array(name, obj)?;
    let shape = arr.shape().to_vec();
    if !ranks.contains(&shape.len()) || shape.last() != Some(&3) {
        return Err(argument(format!(
            "{name} has shape {}, expected {expected} RGB",
            fmt_shape(&shape)
        )));
    }
    let k = kind(&arr)?;
    let ready = match k {
        'u' | 'i' | 'b' => {
            let is_u8 = arr.dtype().is_equiv_to(&numpy::dtype::<u8>(arr.py()));
            if is_u8 && arr.is_c_contiguous() {
                arr.into_any()
            } else {
                if !is_u8 && k != 'b' && arr.len() > 0 {
                    let np = arr.py().import("numpy")?;
                    let lo: i128 = np.call_method1("min", (&arr,))?.extract()?;
                    let hi: i128 = np.call_method1("max", (&arr,))?.extract()?;
                    if lo < 0 || hi > 255 {
                        return Err(argument(format!(
                            "{name} ({}) has values in [{lo}, {hi}], expected uint8 RGB in [0, 255]",
                            dtype_name(&arr)
                        )));
                    }
                }
                contiguous(&arr, "uint8")?
            }
        }
        _ => {
            return Err(argument(format!(
                "{name} has dtype {}, expected uint8 RGB in [0, 255] (for floats in [0, 1] pass (x * 255).round().astype(numpy.uint8))",
                dtype_name(&arr)
            )))
        }
    };
    ready
        .cast_into::<PyArrayDyn<u8>>()
        .map_err(|_| argument(format!("{name}: could not be converted to uint8")))
}

/// A real-valued array (queries, cameras) as C-contiguous float32 (one
/// conversion, or none), its shape accepted by `fits` (else an error
/// saying `expected`).
pub fn float32<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    expected: &str,
    fits: impl Fn(&[usize]) -> bool,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let arr = as_array(name, obj)?;
    let shape = arr.shape().to_vec();
    if !fits(&shape) {
        return Err(argument(format!(
            "{name} has shape {}, expected {expected}",
            fmt_shape(&shape)
        )));
    }
    if !matches!(kind(&arr)?, 'u' | 'i' | 'f' | 'b') {
        return Err(argument(format!(
            "{name} has dtype {}, expected a real number type (float32)",
            dtype_name(&arr)
        )));
    }
    contiguous(&arr, "float32")?
        .cast_into::<PyArrayDyn<f32>>()
        .map_err(|_| argument(format!("{name}: could not be converted to float32")))
}

/// `(2, 3, 4)`.
pub fn fmt_shape(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        s => format!(
            "({})",
            s.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A non-negative integer argument (Python `int` or anything with
/// `__index__`), or an `mvtap.InputError` naming it.
pub fn count(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<usize> {
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(argument(format!("{name} must be an integer, got a bool")));
    }
    let value: i128 = obj
        .call_method0("__index__")
        .and_then(|i| i.extract())
        .map_err(|_| argument(format!("{name} must be an integer, got {}", type_name(obj))))?;
    usize::try_from(value).map_err(|_| {
        argument(format!(
            "{name} must be a non-negative integer, got {value}"
        ))
    })
}

/// A `str` argument, or an `mvtap.InputError` naming it.
pub fn text(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<String> {
    obj.extract::<String>()
        .map_err(|_| argument(format!("{name} must be a str, got {}", type_name(obj))))
}

/// A `bool` argument (True / False, numpy bools), or an `mvtap.InputError`.
pub fn flag(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    obj.extract::<bool>()
        .map_err(|_| argument(format!("{name} must be a bool, got {}", type_name(obj))))
}

/// The Python type name of `obj`.
pub fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}
