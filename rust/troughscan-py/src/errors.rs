//! Core errors mapped to the package's own Python exceptions (`troughscan.errors`), by variant:
//! no message parsing on either side of the boundary.

use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use troughscan_core::{CoreError, Stopped};

pyo3::import_exception!(troughscan.errors, InputError);
pyo3::import_exception!(troughscan.errors, ConvergenceError);

/// Rays or points per chunk between two checks for Ctrl-C.
pub const CHUNK: usize = 1 << 20;

/// A core error on its way to Python: `InvalidInput { arg, msg }` → `InputError(arg, msg)` (a
/// `ValueError`), `NotConverged`/`Diverged` → `ConvergenceError(reason, iterations=…,
/// fitness=…, inlier_rmse=…)`, `Interrupted` → `KeyboardInterrupt`.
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
    module.getattr("InputError")?;
    module.getattr("ConvergenceError")?;
    Ok(())
}
