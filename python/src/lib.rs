//! The native module `mvtap._mvtap` behind the Python package `mvtap`.
//!
//! A thin shell over the library's binding core ([`mvtap::binding`]), as
//! the C ABI and the wasm module are: it turns Python arguments into the
//! core's flat arrays and options, calls it with the GIL released, and
//! turns tracks and errors back into numpy arrays and exceptions.
//!
//! * `tracker.rs`: the `Tracker` class;
//! * `result.rs`: the `Tracks` result class;
//! * `online.rs`: `OnlineStream` and its `FinalFrame`s (`Tracker.online`);
//! * `files.rs`: `load_video`, `load_cameras`, `load_queries`;
//! * `arrays.rs`: array-likes to checked contiguous numpy arrays;
//! * `progress.rs`: progress callables, the tqdm bar and Ctrl-C;
//! * `errors.rs`: the exception classes and the library's errors as them.

use pyo3::prelude::*;

mod arrays;
mod errors;
mod files;
mod online;
mod progress;
mod result;
mod tracker;

#[pymodule]
fn _mvtap(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_class::<tracker::Tracker>()?;
    m.add_class::<result::Tracks>()?;
    m.add_class::<online::OnlineStream>()?;
    m.add_class::<online::FinalFrame>()?;
    m.add_function(wrap_pyfunction!(files::load_video, m)?)?;
    m.add_function(wrap_pyfunction!(files::load_cameras, m)?)?;
    m.add_function(wrap_pyfunction!(files::load_queries, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
