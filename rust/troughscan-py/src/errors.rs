//! Error mapping and numpy conversion helpers shared by every binding module.

use std::borrow::Cow;

use numpy::ndarray::Array2;
use numpy::PyUntypedArrayMethods;
use numpy::PyReadonlyArray2;
use pyo3::exceptions::{PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;

use troughscan_core::CoreError;

/// Rays or points per chunk between two checks for Ctrl-C.
pub const CHUNK: usize = 1 << 20;

/// A core error on its way to Python: `InvalidInput` → `ValueError`, `Interrupted` →
/// `KeyboardInterrupt`.
pub struct Error(pub CoreError);

impl From<CoreError> for Error {
    fn from(e: CoreError) -> Self {
        Error(e)
    }
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e.0 {
            CoreError::InvalidInput { .. } => PyValueError::new_err(e.0.to_string()),
            CoreError::Interrupted => PyKeyboardInterrupt::new_err("interrupted"),
        }
    }
}

/// An (N, 3) float64 array as points: borrowed straight from numpy's memory when C-contiguous
/// (no copy; the borrow is read-only and outlives any `py.detach` that uses it), copied otherwise.
pub fn rows3<'a>(a: &'a PyReadonlyArray2<f64>, name: &'static str) -> Result<Cow<'a, [[f64; 3]]>, Error> {
    let shape = a.shape();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(CoreError::invalid(name, format!("expected shape (N, 3), got {shape:?}")).into());
    }
    if let Ok(flat) = a.as_slice() {
        let (rows, rest) = flat.as_chunks::<3>();
        debug_assert!(rest.is_empty());
        return Ok(Cow::Borrowed(rows));
    }
    Ok(Cow::Owned(a.as_array().rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect()))
}

/// A 3×3 float64 array.
pub fn mat3(a: &PyReadonlyArray2<f64>, name: &'static str) -> Result<[[f64; 3]; 3], Error> {
    let v = a.as_array();
    if v.shape() != [3, 3] {
        return Err(CoreError::invalid(name, "expected a 3x3 matrix").into());
    }
    Ok([[v[[0, 0]], v[[0, 1]], v[[0, 2]]], [v[[1, 0]], v[[1, 1]], v[[1, 2]]], [v[[2, 0]], v[[2, 1]], v[[2, 2]]]])
}

/// Points back to an (N, 3) array.
pub fn to_array2(v: Vec<[f64; 3]>) -> Array2<f64> {
    let n = v.len();
    let flat: Vec<f64> = v.into_iter().flatten().collect();
    Array2::from_shape_vec((n, 3), flat).expect("n×3")
}

/// Three numbers as a point.
pub fn vec3(v: Vec<f64>, name: &'static str) -> Result<[f64; 3], Error> {
    if v.len() != 3 {
        return Err(CoreError::invalid(name, "expected 3 numbers").into());
    }
    Ok([v[0], v[1], v[2]])
}
