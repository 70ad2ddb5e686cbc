//! Large point arrays (parallel, GIL released): rigid transforms (the hot path of
//! `troughscan.transforms.apply`), region cuts and finiteness checks.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use rayon::prelude::*;

use crate::convert::{points_array, rigid, rows3, vec3};
use crate::errors::guard;

/// `T_to_from` (4×4, finite) applied to (N, 3) points: `R p + t`.
#[pyfunction]
fn apply_transform<'py>(
    py: Python<'py>, T_to_from: PyReadonlyArray2<f64>, points: PyReadonlyArray2<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("apply_transform", || {
        let m = rigid(&T_to_from, "T_to_from")?;
        let p = rows3(&points, "points")?;
        let out = py.detach(|| m.apply_many(&p));
        Ok(points_array(out)?.into_pyarray(py))
    })
}

/// Whether each point mapped by `T_to_from` lies in the box `lo ≤ p ≤ hi` (false for NaN).
#[pyfunction]
fn transformed_in_box<'py>(
    py: Python<'py>, T_to_from: PyReadonlyArray2<f64>, points: PyReadonlyArray2<f64>, lo: Vec<f64>, hi: Vec<f64>,
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    guard("transformed_in_box", || {
        let m = rigid(&T_to_from, "T_to_from")?;
        let p = rows3(&points, "points")?;
        let (lo, hi) = (vec3(lo, "lo")?, vec3(hi, "hi")?);
        let out = py.detach(|| m.in_box_many(&p, lo, hi));
        Ok(Array1::from(out).into_pyarray(py))
    })
}

/// Whether every coordinate of each (N, 3) point is finite.
#[pyfunction]
fn finite_rows<'py>(py: Python<'py>, points: PyReadonlyArray2<f64>) -> PyResult<Bound<'py, PyArray1<bool>>> {
    guard("finite_rows", || {
        let p = rows3(&points, "points")?;
        let out: Vec<bool> =
            py.detach(|| p.par_iter().map(|q| q[0].is_finite() && q[1].is_finite() && q[2].is_finite()).collect());
        Ok(Array1::from(out).into_pyarray(py))
    })
}

pub fn register(m: &Bound<PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(apply_transform, m)?)?;
    m.add_function(wrap_pyfunction!(transformed_in_box, m)?)?;
    m.add_function(wrap_pyfunction!(finite_rows, m)?)?;
    Ok(())
}
