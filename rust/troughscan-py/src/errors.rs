//! Core errors mapped to the package's own Python exceptions (`troughscan.errors`), by variant:
//! no message parsing on either side of the boundary; and [`guard`], the last line of every
//! binding, which turns a Rust panic into `troughscan.errors.InternalError` (pyo3's own
//! `PanicException` is a `BaseException` that no `except Exception` catches).

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use troughscan_core::{CoreError, Stopped};

pyo3::import_exception!(troughscan.errors, InputError);
pyo3::import_exception!(troughscan.errors, ConvergenceError);
pyo3::import_exception!(troughscan.errors, ResourceError);
pyo3::import_exception!(troughscan.errors, InternalError);

/// Rays or points per chunk between two checks for Ctrl-C.
pub const CHUNK: usize = 1 << 20;

/// A core error on its way to Python: `InvalidInput { arg, msg }` → `InputError(arg, msg)` (a
/// `ValueError`), `NotConverged`/`Diverged` → `ConvergenceError(reason, iterations=…,
/// fitness=…, inlier_rmse=…)`, `Interrupted` → `KeyboardInterrupt`, `OutOfMemory` →
/// `ResourceError(message, needed_bytes=…, available_bytes=…)` (a `MemoryError`).
pub struct Error(pub CoreError);

impl From<CoreError> for Error {
    fn from(e: CoreError) -> Self {
        Error(e)
    }
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e.0 {
            CoreError::InvalidInput { arg, msg } => InputError::new_err((arg, msg)),
            CoreError::NotConverged(s) | CoreError::Diverged(s) => {
                Python::attach(|py| convergence_error(py, s).unwrap_or_else(|err| err))
            }
            CoreError::Interrupted => PyKeyboardInterrupt::new_err("interrupted"),
            e @ CoreError::OutOfMemory { .. } => Python::attach(|py| resource_error(py, e).unwrap_or_else(|err| err)),
        }
    }
}

/// `ResourceError(message, needed_bytes=…, available_bytes=…)`.
fn resource_error(py: Python<'_>, e: CoreError) -> PyResult<PyErr> {
    let message = e.to_string();
    let CoreError::OutOfMemory { needed, available, .. } = e else {
        return Ok(InputError::new_err(("memory", message)));
    };
    let kwargs = PyDict::new(py);
    kwargs.set_item("needed_bytes", needed)?;
    kwargs.set_item("available_bytes", available)?;
    let err = py.get_type::<ResourceError>().call((message,), Some(&kwargs))?;
    Ok(PyErr::from_value(err))
}

/// Run the body of the binding `name`; a panic in it (or in the worker threads it waits for)
/// becomes `InternalError("<name>: <panic message> …")` instead of pyo3's `PanicException`.
pub fn guard<T>(name: &'static str, body: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(r) => r,
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(InternalError::new_err(format!(
                "{name}: internal error ({what}); this is a bug in troughscan, please report it with the call that \
                 caused it"
            )))
        }
    }
}

/// `ConvergenceError(reason, iterations=…, fitness=…, inlier_rmse=…)` (its diagnostics are
/// keyword-only, so it is built by calling the class).
fn convergence_error(py: Python<'_>, s: Stopped) -> PyResult<PyErr> {
    let kwargs = PyDict::new(py);
    kwargs.set_item("iterations", s.iterations)?;
    kwargs.set_item("fitness", s.fitness)?;
    kwargs.set_item("inlier_rmse", s.rmse)?;
    let err = py.get_type::<ConvergenceError>().call((s.reason,), Some(&kwargs))?;
    Ok(PyErr::from_value(err))
}

/// Import the exception classes now, so that a missing `troughscan.errors` is an `ImportError`
/// of the extension rather than a failure when the first error is raised.
pub fn import(py: Python<'_>) -> PyResult<()> {
    let module = py.import("troughscan.errors")?;
    for name in ["InputError", "ConvergenceError", "ResourceError", "InternalError"] {
        module.getattr(name)?;
    }
    Ok(())
}

/// Panic on purpose, on the calling thread or in a worker thread (`in_worker`), inside [`guard`]:
/// the check that a panic reaches Python as `InternalError` (private; used by the test suite).
#[pyfunction]
pub fn _panic_check(py: Python<'_>, message: String, in_worker: bool) -> PyResult<()> {
    guard("_panic_check", || {
        py.detach(|| {
            if in_worker {
                rayon::join(|| panic!("{message}"), || ());
            } else {
                panic!("{message}");
            }
        });
        Ok(())
    })
}
