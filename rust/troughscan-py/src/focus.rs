//! The strip focus's kernels: the orthogonal fit's foot points and the alignment budget's pass over the
//! cloud. Private: the Python module
//! `troughscan.focus.budget` owns the model, its defaults and validation.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use troughscan_core::focus::budget::{absorbed_motion_rhs, FocalModel};
use troughscan_core::focus::parabola::parabola_feet;

use crate::convert::{rows3, slice1, vec3};
use crate::errors::{guard, Error};

/// `(shell points, Σ Jᵢ dᵢ (6,))` of the absorption model over the cloud's points within `band` of
/// the design's rear surface (collector frame, m); `f(z)` from the knots.
#[pyfunction]
#[pyo3(signature = (cloud, nominal_focal_length, rear_offset, band, z_knots, f_knots, rotation_center))]
#[pyo3(name = "absorbed_motion_rhs")]
fn absorbed_motion_rhs_py<'py>(
    py: Python<'py>, cloud: PyReadonlyArray2<f64>, nominal_focal_length: f64, rear_offset: f64, band: f64,
    z_knots: PyReadonlyArray1<f64>, f_knots: PyReadonlyArray1<f64>, rotation_center: Vec<f64>,
) -> PyResult<(u64, Bound<'py, PyArray1<f64>>)> {
    guard("absorbed_motion_rhs", || {
        let p = rows3(&cloud, "cloud")?;
        let model = FocalModel {
            focal_length: nominal_focal_length,
            rear_offset,
            band,
            z_knots: slice1(&z_knots, "z_knots", "float64")?,
            f_knots: slice1(&f_knots, "f_knots", "float64")?,
        };
        let c = vec3(rotation_center, "rotation_center")?;
        let s = py.detach(|| absorbed_motion_rhs(&p, &model, c)).map_err(Error)?;
        Ok((s.points, Array1::from(s.jtd.to_vec()).into_pyarray(py)))
    })
}

/// `(s, n_x)`: each point's foot on the parabola `x = a·s² + b·s + c` (Newton from `start`) and the
/// x component of the unit normal there.
#[pyfunction]
fn parabola_foot<'py>(
    py: Python<'py>, y: PyReadonlyArray1<f64>, x: PyReadonlyArray1<f64>, theta: Vec<f64>, start: PyReadonlyArray1<f64>,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
    guard("parabola_foot", || {
        let (y, x, start) =
            (slice1(&y, "y", "float64")?, slice1(&x, "x", "float64")?, slice1(&start, "start", "float64")?);
        let t = vec3(theta, "theta")?;
        let (s, nx) = py.detach(|| parabola_feet(y, x, t, start)).map_err(Error)?;
        Ok((Array1::from(s).into_pyarray(py), Array1::from(nx).into_pyarray(py)))
    })
}

pub fn register(m: &Bound<PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(absorbed_motion_rhs_py, m)?)?;
    m.add_function(wrap_pyfunction!(parabola_foot, m)?)?;
    Ok(())
}
