//! The comparison's kernel (`troughscan.compare`): M3C2 cylinder statistics of a cloud at core
//! points along given normals. The GIL is released around the kernel.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use troughscan_core::compare::cylinders::cylinder_stats;

use crate::convert::rows3;
use crate::errors::{guard, Error};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(compare_cylinders, m)?)?;
    Ok(())
}

/// Per core point `(count, mean, median, std, iqr)` of the axial coordinates `(p − c)·n` (m) of the
/// points of `points` (N, 3; m) in the cylinder of radius `radius` and half depth `depth` (m) about
/// each of `core_points` (M, 3) along its unit `normals` (M, 3). NaN where undefined.
#[pyfunction]
fn compare_cylinders<'py>(
    py: Python<'py>, points: PyReadonlyArray2<'py, f64>, core_points: PyReadonlyArray2<'py, f64>,
    normals: PyReadonlyArray2<'py, f64>, radius: f64, depth: f64,
) -> PyResult<(
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
)> {
    guard("compare_cylinders", || {
        let p = rows3(&points, "points")?;
        let c = rows3(&core_points, "core_points")?;
        let n = rows3(&normals, "normals")?;
        let s = py.detach(|| cylinder_stats(&p, &c, &n, radius, depth)).map_err(Error)?;
        let count: Vec<i64> = s.count.into_iter().map(i64::from).collect();
        Ok((
            Array1::from(count).into_pyarray(py),
            Array1::from(s.mean).into_pyarray(py),
            Array1::from(s.median).into_pyarray(py),
            Array1::from(s.std).into_pyarray(py),
            Array1::from(s.iqr).into_pyarray(py),
        ))
    })
}
