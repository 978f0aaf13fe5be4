//! The package's exceptions and the library's errors as them.
//!
//! Every error is an `mvtap.Error` carrying the library's message. Bad
//! arguments and input are `mvtap.InputError`, also a `ValueError`; files
//! that cannot be read are `mvtap.FileError`, also an `OSError`; malformed
//! weights and files `mvtap.FormatError`; a run stopped by a progress
//! callable that returned `True`, `mvtap.CancelledError`. The classes have
//! two bases, which pyo3's exception macro cannot make, so they are made
//! by Python code when the module loads.

use std::panic::{catch_unwind, AssertUnwindSafe};

use mvtap::ErrorKind;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyType};

const CLASSES: &std::ffi::CStr = c"
class Error(Exception):
    '''Any failure of mvtap; the message says which argument, shape or file.'''
    __module__ = 'mvtap'

class InputError(Error, ValueError):
    '''A bad argument or input: a shape, a dtype, a value, an option.'''
    __module__ = 'mvtap'

class FileError(Error, OSError):
    '''A file or folder could not be read.'''
    __module__ = 'mvtap'

class FormatError(Error):
    '''Weights, a checkpoint or another file is malformed or of an unknown kind.'''
    __module__ = 'mvtap'

class CancelledError(Error):
    '''The progress callable returned True.'''
    __module__ = 'mvtap'
";

/// The classes, made once per interpreter.
struct Classes {
    error: Py<PyType>,
    input: Py<PyType>,
    file: Py<PyType>,
    format: Py<PyType>,
    cancelled: Py<PyType>,
}

static CLASSES_ONCE: PyOnceLock<Classes> = PyOnceLock::new();

fn classes(py: Python<'_>) -> PyResult<&Classes> {
    CLASSES_ONCE.get_or_try_init(py, || {
        let ns = PyDict::new(py);
        py.run(CLASSES, Some(&ns), None)?;
        let get = |name: &str| -> PyResult<Py<PyType>> {
            Ok(ns
                .get_item(name)?
                .expect("defined above")
                .cast_into::<PyType>()?
                .unbind())
        };
        Ok(Classes {
            error: get("Error")?,
            input: get("InputError")?,
            file: get("FileError")?,
            format: get("FormatError")?,
            cancelled: get("CancelledError")?,
        })
    })
}

/// Adds the classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let c = classes(py)?;
    m.add("Error", c.error.bind(py))?;
    m.add("InputError", c.input.bind(py))?;
    m.add("FileError", c.file.bind(py))?;
    m.add("FormatError", c.format.bind(py))?;
    m.add("CancelledError", c.cancelled.bind(py))?;
    Ok(())
}

fn raise(py: Python<'_>, pick: impl Fn(&Classes) -> &Py<PyType>, message: String) -> PyErr {
    match classes(py) {
        Ok(c) => PyErr::from_type(pick(c).bind(py).clone(), message),
        Err(e) => e,
    }
}

/// A bad argument (its name and what is wrong) as `mvtap.InputError`.
pub fn argument(message: impl Into<String>) -> PyErr {
    Python::attach(|py| raise(py, |c| &c.input, message.into()))
}

/// A library error as the exception of its kind, with its message.
pub fn library(e: mvtap::Error) -> PyErr {
    let message = match &e {
        mvtap::Error::Cancelled => "cancelled by the progress callable".to_string(),
        e => e.to_string(),
    };
    Python::attach(|py| {
        raise(
            py,
            |c| match e.kind() {
                ErrorKind::Input | ErrorKind::Argument => &c.input,
                ErrorKind::Io => &c.file,
                ErrorKind::Format => &c.format,
                ErrorKind::Cancelled => &c.cancelled,
                _ => &c.error,
            },
            message,
        )
    })
}

/// Runs `body` (with or without the GIL), turning a panic into an
/// `mvtap.Error` naming `what`, so that nothing panics into Python.
pub fn guard<T>(what: &str, body: impl FnOnce() -> mvtap::Result<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(library(e)),
        Err(payload) => {
            let why = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".to_string());
            Err(Python::attach(|py| {
                raise(
                    py,
                    |c| &c.error,
                    format!("internal error in {what}: {why} (please report it)"),
                )
            }))
        }
    }
}
