//! The `progress=` argument of `Tracker.track`, and Ctrl-C.
//!
//! The core calls back from the tracking thread with the GIL released;
//! each event re-attaches to run Python's signal handlers (so Ctrl-C
//! raises `KeyboardInterrupt` at the next event, within one window) and
//! the caller's callable or the tqdm bar. Any exception they raise stops
//! the run and is raised from `track` as it is.

use mvtap::binding::Progress;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::type_name;
use crate::errors::argument;

/// What to do with each event.
pub enum Reporter {
    /// Nothing (`progress=False`, or no tqdm / no terminal).
    Silent,
    /// `callable(done, total)`; returning `True` cancels the run.
    Callable(Py<PyAny>),
    /// A tqdm bar, made at the first event (when the total is known).
    Bar {
        tqdm: Py<PyAny>,
        bar: Option<Py<PyAny>>,
        shown: u64,
    },
}

impl Reporter {
    /// From the `progress` argument: `None` (a tqdm bar when tqdm is
    /// installed and stderr is a terminal), `False`, or a callable.
    pub fn new(py: Python<'_>, progress: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let Some(p) = progress.filter(|p| !p.is_none()) else {
            return Self::default_bar(py);
        };
        if p.is_instance_of::<pyo3::types::PyBool>() {
            if p.extract::<bool>()? {
                return Err(argument(
                    "progress must be None, False or a callable(done, total), got True",
                ));
            }
            return Ok(Self::Silent);
        }
        if !p.is_callable() {
            return Err(argument(format!(
                "progress must be None, False or a callable(done, total), got {}",
                type_name(p)
            )));
        }
        Ok(Self::Callable(p.clone().unbind()))
    }

    fn default_bar(py: Python<'_>) -> PyResult<Self> {
        let tty = py
            .import("sys")?
            .getattr("stderr")?
            .call_method0("isatty")
            .and_then(|t| t.extract::<bool>())
            .unwrap_or(false);
        if !tty {
            return Ok(Self::Silent);
        }
        Ok(match py.import("tqdm") {
            Ok(m) => Self::Bar {
                tqdm: m.getattr("tqdm")?.unbind(),
                bar: None,
                shown: 0,
            },
            Err(_) => Self::Silent,
        })
    }

    /// Reports one event; `Ok(true)` cancels the run.
    pub fn report(&mut self, py: Python<'_>, p: Progress) -> PyResult<bool> {
        py.check_signals()?;
        match self {
            Self::Silent => Ok(false),
            Self::Callable(f) => f.bind(py).call1((p.done, p.total))?.is_truthy(),
            Self::Bar { tqdm, bar, shown } => {
                if bar.is_none() {
                    let kwargs = PyDict::new(py);
                    kwargs.set_item("total", p.total)?;
                    kwargs.set_item("desc", "mvtap")?;
                    kwargs.set_item("unit", "step")?;
                    *bar = Some(tqdm.bind(py).call((), Some(&kwargs))?.unbind());
                }
                if let Some(b) = bar {
                    if p.done > *shown {
                        b.bind(py).call_method1("update", (p.done - *shown,))?;
                        *shown = p.done;
                    }
                }
                Ok(false)
            }
        }
    }

    /// Closes the bar, if one was shown.
    pub fn close(&mut self, py: Python<'_>) {
        if let Self::Bar { bar, .. } = self {
            if let Some(b) = bar.take() {
                // A bar that cannot close must not hide the run's result.
                let _ = b.bind(py).call_method0("close");
            }
        }
    }
}
