//! numpy ⇄ core conversions shared by every binding module: points, small matrices, rigid
//! transforms, shaped output arrays. Every check names the argument it refuses.

use std::borrow::Cow;

use numpy::ndarray::Array2;
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};

use troughscan_core::geom::{Rigid, M3, M6};
use troughscan_core::CoreError;

use crate::errors::Error;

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
pub fn mat3(a: &PyReadonlyArray2<f64>, name: &'static str) -> Result<M3, Error> {
    let v = a.as_array();
    if v.shape() != [3, 3] {
        return Err(CoreError::invalid(name, "expected a 3x3 matrix").into());
    }
    Ok(std::array::from_fn(|i| std::array::from_fn(|j| v[[i, j]])))
}

/// A 4×4 float64 array of finite numbers (a homogeneous transform, row-major).
pub fn mat4(a: &PyReadonlyArray2<f64>, name: &'static str) -> Result<[[f64; 4]; 4], Error> {
    let v = a.as_array();
    if v.shape() != [4, 4] {
        return Err(CoreError::invalid(name, "expected a 4x4 matrix").into());
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(CoreError::invalid(name, "contains NaN or inf").into());
    }
    Ok(std::array::from_fn(|i| std::array::from_fn(|j| v[[i, j]])))
}

/// A 4×4 float64 array as a rigid transform (its rotation block taken as given).
pub fn rigid(a: &PyReadonlyArray2<f64>, name: &'static str) -> Result<Rigid, Error> {
    Ok(Rigid::from_m4(&mat4(a, name)?))
}

/// Three numbers as a point.
pub fn vec3(v: Vec<f64>, name: &'static str) -> Result<[f64; 3], Error> {
    match v[..] {
        [x, y, z] => Ok([x, y, z]),
        _ => Err(CoreError::invalid(name, format!("expected 3 numbers, got {}", v.len())).into()),
    }
}

/// A contiguous 1-D array as a slice.
pub fn slice1<'a, T: numpy::Element>(
    a: &'a PyReadonlyArray1<'a, T>, name: &'static str, what: &str,
) -> Result<&'a [T], Error> {
    a.as_slice().map_err(|_| CoreError::invalid(name, format!("must be contiguous {what}")).into())
}

/// `(rows, cols)` values, row-major, as an array (`name`: what a wrong length would be blamed on).
pub fn shaped<T>(shape: (usize, usize), v: Vec<T>, name: &'static str) -> Result<Array2<T>, Error> {
    let n = v.len();
    Array2::from_shape_vec(shape, v)
        .map_err(|_| CoreError::invalid(name, format!("{n} values do not fill shape {shape:?}")).into())
}

/// Points as an (N, 3) array.
pub fn points_array(v: Vec<[f64; 3]>) -> Result<Array2<f64>, Error> {
    let n = v.len();
    shaped((n, 3), v.into_iter().flatten().collect(), "points")
}

/// A rigid transform as its 4×4 homogeneous matrix.
pub fn rigid_array(r: &Rigid) -> Array2<f64> {
    let m = r.to_m4();
    Array2::from_shape_fn((4, 4), |(i, j)| m[i][j])
}

/// A 6×6 matrix as an array.
pub fn m6_array(m: &M6) -> Array2<f64> {
    Array2::from_shape_fn((6, 6), |(i, j)| m[i][j])
}

/// Rows of six as a (k, 6) array.
pub fn rows6_array(v: &[[f64; 6]]) -> Array2<f64> {
    Array2::from_shape_fn((v.len(), 6), |(i, j)| v[i][j])
}
