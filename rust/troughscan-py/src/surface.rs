//! The surface model's kernels (`troughscan.surface`): binned deviation statistics of a cloud and
//! the dense algebra of the reduced-rank Gaussian process (Gram, evidence, posterior, grid
//! variance). Matrices cross as C-contiguous float64 arrays; the GIL is released around each
//! kernel.

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use troughscan_core::surface::bins::{bin_deviation, CellGrid};
use troughscan_core::surface::faer::{Mat, MatRef};
use troughscan_core::surface::hsgp;
use troughscan_core::CoreError;

use crate::convert::{rows3, shaped, slice1};
use crate::errors::{guard, Error};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(surface_bin, m)?)?;
    m.add_function(wrap_pyfunction!(surface_gram, m)?)?;
    m.add_function(wrap_pyfunction!(surface_evidence, m)?)?;
    m.add_function(wrap_pyfunction!(surface_grid_variance, m)?)?;
    m.add_function(wrap_pyfunction!(surface_posterior_samples, m)?)?;
    Ok(())
}

/// A C-contiguous 2-D float64 array as a faer view (row-major).
fn matref<'a>(a: &'a PyReadonlyArray2<'a, f64>, name: &'static str) -> Result<MatRef<'a, f64>, Error> {
    let shape = a.shape();
    let flat = a.as_slice().map_err(|_| Error(CoreError::invalid(name, "must be a C-contiguous float64 array")))?;
    Ok(MatRef::from_row_major_slice(flat, shape[0], shape[1]))
}

fn mat_array(m: &Mat<f64>) -> Array2<f64> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)])
}

/// Robust per-cell statistics of the reflective deviation `d = h + rear_offset` of `points`
/// (collector frame, m) over the `ny × nz` cells of size `dy × dz` from `(y0, z0)`:
/// `(received, kept, mean, sum_sq)`, each `(ny, nz)` (counts as int64; m, m²).
#[pyfunction]
#[pyo3(signature = (points, focal_length, rear_offset, y0, dy, ny, z0, dz, nz, gate, clip))]
fn surface_bin<'py>(
    py: Python<'py>, points: PyReadonlyArray2<'py, f64>, focal_length: f64, rear_offset: f64, y0: f64, dy: f64,
    ny: usize, z0: f64, dz: f64, nz: usize, gate: f64, clip: f64,
) -> PyResult<(
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
)> {
    guard("surface_bin", || {
        let p = rows3(&points, "points")?;
        let grid = CellGrid { y0, dy, ny, z0, dz, nz };
        let s = py.detach(|| bin_deviation(&p, focal_length, rear_offset, &grid, gate, clip)).map_err(Error)?;
        let ints = |v: Vec<u32>| shaped((ny, nz), v.into_iter().map(i64::from).collect(), "cells");
        Ok((
            ints(s.received)?.into_pyarray(py),
            ints(s.kept)?.into_pyarray(py),
            shaped((ny, nz), s.mean, "cells")?.into_pyarray(py),
            shaped((ny, nz), s.sum_sq, "cells")?.into_pyarray(py),
        ))
    })
}

/// `(G₀, r₀, q₀)` of the separable basis `phi_y ⊗ phi_z` with cell weights and values `(ny, nz)`.
#[pyfunction]
fn surface_gram<'py>(
    py: Python<'py>, phi_y: PyReadonlyArray2<'py, f64>, phi_z: PyReadonlyArray2<'py, f64>,
    weight: PyReadonlyArray2<'py, f64>, value: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, f64)> {
    guard("surface_gram", || {
        let (py_, pz) = (matref(&phi_y, "phi_y")?, matref(&phi_z, "phi_z")?);
        if weight.shape() != [py_.nrows(), pz.nrows()] || value.shape() != weight.shape() {
            return Err(Error(CoreError::invalid("weight", "weight and value must be (len(phi_y), len(phi_z))")).into());
        }
        let w = weight.as_slice().map_err(|_| Error(CoreError::invalid("weight", "must be C-contiguous")))?;
        let v = value.as_slice().map_err(|_| Error(CoreError::invalid("value", "must be C-contiguous")))?;
        let (g, r, q) = py.detach(|| hsgp::separable_gram(py_, pz, w, v)).map_err(Error)?;
        Ok((mat_array(&g).into_pyarray(py), Array1::from(r).into_pyarray(py), q))
    })
}

/// `(log p, ∂log p/∂prior, ∂log p/∂noise_var, fisher, mean, inverse factor)` of the cell values'
/// marginal likelihood. With `jacobian` (`∂prior/∂θ`, `p × M`) `fisher` is the Fisher information in
/// `(θ, log noise_var)` (`(p + 1) × (p + 1)`); with `posterior` the weights' posterior mean and the
/// inverse Cholesky factor `L⁻¹` of its precision; each else None.
#[pyfunction]
#[pyo3(signature = (gram, r, q, n_cells, sum_log_n, prior, noise_var, jacobian=None, posterior=false))]
fn surface_evidence<'py>(
    py: Python<'py>, gram: PyReadonlyArray2<'py, f64>, r: PyReadonlyArray1<'py, f64>, q: f64, n_cells: usize,
    sum_log_n: f64, prior: PyReadonlyArray1<'py, f64>, noise_var: f64, jacobian: Option<PyReadonlyArray2<'py, f64>>,
    posterior: bool,
) -> PyResult<EvidenceOut<'py>> {
    guard("surface_evidence", || {
        let g = matref(&gram, "gram")?;
        let (r, p) = (slice1(&r, "r", "float64")?, slice1(&prior, "prior", "float64")?);
        if jacobian.is_some() && posterior {
            return Err(Error(CoreError::invalid("posterior", "not with a jacobian")).into());
        }
        let (e, fisher, post) = match &jacobian {
            Some(jac) => {
                let jac = matref(jac, "jacobian")?;
                let (e, f) = py
                    .detach(|| hsgp::evidence_fisher(g, r, q, n_cells, sum_log_n, p, noise_var, jac))
                    .map_err(Error)?;
                (e, Some(mat_array(&f).into_pyarray(py)), None)
            }
            None => {
                let (e, post) = py
                    .detach(|| {
                        hsgp::posterior(g, r, p, noise_var)
                            .map(|post| (hsgp::evidence_of(&post, r, q, n_cells, sum_log_n, p, noise_var), post))
                    })
                    .map_err(Error)?;
                (e, None, posterior.then_some(post))
            }
        };
        let (mean, factor) = match post {
            Some(post) => {
                (Some(Array1::from(post.mean).into_pyarray(py)), Some(mat_array(&post.inv_factor).into_pyarray(py)))
            }
            None => (None, None),
        };
        Ok((e.log_likelihood, Array1::from(e.d_prior).into_pyarray(py), e.d_noise, fisher, mean, factor))
    })
}

/// What `surface_evidence` returns.
type EvidenceOut<'py> = (
    f64,
    Bound<'py, PyArray1<f64>>,
    f64,
    Option<Bound<'py, PyArray2<f64>>>,
    Option<Bound<'py, PyArray1<f64>>>,
    Option<Bound<'py, PyArray2<f64>>>,
);

/// `(ny, nz)` variance `Σ_k (φ_y R_k φ_zᵀ)²` of the separable functionals (`factor`: K × a·b).
#[pyfunction]
fn surface_grid_variance<'py>(
    py: Python<'py>, factor: PyReadonlyArray2<'py, f64>, phi_y: PyReadonlyArray2<'py, f64>,
    phi_z: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("surface_grid_variance", || {
        let (r, py_, pz) = (matref(&factor, "factor")?, matref(&phi_y, "phi_y")?, matref(&phi_z, "phi_z")?);
        let (ny, nz) = (py_.nrows(), pz.nrows());
        let v = py.detach(|| hsgp::separable_variance(r, py_, pz)).map_err(Error)?;
        Ok(shaped((ny, nz), v, "grid")?.into_pyarray(py))
    })
}

/// `(n, M)` posterior samples `w_k = mean + factorᵀ ε_k` of the weights, one per row of `eps` (`n × M`);
/// each sample is independent of the others drawn with it and of the number of threads.
#[pyfunction]
fn surface_posterior_samples<'py>(
    py: Python<'py>, mean: PyReadonlyArray1<'py, f64>, factor: PyReadonlyArray2<'py, f64>,
    eps: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("surface_posterior_samples", || {
        let mean = slice1(&mean, "mean", "float64")?;
        let f = matref(&factor, "factor")?;
        let (n, m) = (eps.shape()[0], eps.shape()[1]);
        if m != mean.len() {
            return Err(Error(CoreError::invalid("eps", format!("expected {} columns, got {m}", mean.len()))).into());
        }
        let e = eps.as_slice().map_err(|_| Error(CoreError::invalid("eps", "must be a C-contiguous float64 array")))?;
        let w = py.detach(|| hsgp::posterior_samples(mean, f, e)).map_err(Error)?;
        Ok(shaped((n, m), w, "samples")?.into_pyarray(py))
    })
}
