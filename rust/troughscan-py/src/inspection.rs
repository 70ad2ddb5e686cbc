//! `SurfaceIndex`: closest points with sign and feature, surface topology and the rigid best-fit
//! of a cloud to a reference mesh. See `troughscan.inspection` and `troughscan.MeshIndex`.

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use rayon::prelude::*;

use troughscan_core::inspection::bestfit::{BestFit, BestFitParams, Iteration};
use troughscan_core::mesh::closest::{feature_of, ClosestHit, ClosestIndex, Feature, Region};
use troughscan_core::mesh::topology::{Topology, TopologyReport as CoreTopologyReport};
use troughscan_core::mesh::Mesh;

use crate::convert::{m6_array, mat4, rows3, rows6_array, shaped};
use crate::errors::{guard, Error, CHUNK};
use crate::mesh_index::{mesh_of, MeshIndex};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<SurfaceIndex>()?;
    m.add_class::<MeshTopology>()?;
    m.add_class::<TopologyReport>()?;
    m.add_class::<BestFitResult>()?;
    Ok(())
}

/// Counts of a surface's topology (see `SurfaceIndex.topology`).
#[pyclass(module = "troughscan._core", name = "TopologyReport", frozen, get_all)]
pub struct TopologyReport {
    triangles: usize,
    degenerate_triangles: usize,
    edges: usize,
    boundary_edges: usize,
    non_manifold_edges: usize,
    inconsistent_edges: usize,
}

impl From<CoreTopologyReport> for TopologyReport {
    fn from(r: CoreTopologyReport) -> Self {
        TopologyReport {
            triangles: r.triangles,
            degenerate_triangles: r.degenerate_triangles,
            edges: r.edges,
            boundary_edges: r.boundary_edges,
            non_manifold_edges: r.non_manifold_edges,
            inconsistent_edges: r.inconsistent_edges,
        }
    }
}

/// The edge adjacency of a triangle mesh alone (no hierarchy): its topology counts and the
/// orientation flips that make it consistent, as `SurfaceIndex` gives them.
#[pyclass(module = "troughscan._core", frozen)]
pub struct MeshTopology {
    mesh: Mesh,
    topology: Topology,
}

#[pymethods]
impl MeshTopology {
    #[new]
    fn new(py: Python<'_>, vertices: PyReadonlyArray2<f64>, triangles: PyReadonlyArray2<i64>) -> PyResult<Self> {
        guard("MeshTopology.new", || {
            let mesh = mesh_of(&vertices, &triangles)?;
            let topology = py.detach(|| Topology::build(&mesh)).map_err(Error)?;
            Ok(MeshTopology { mesh, topology })
        })
    }

    /// Counts of the surface topology.
    fn report(&self) -> TopologyReport {
        self.topology.report.into()
    }

    /// Which triangles to flip for a consistent orientation (bool per triangle).
    fn orientation_flips<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        guard("MeshTopology.orientation_flips", || {
            let flips = py.detach(|| self.topology.orientation_flips(&self.mesh)).map_err(Error)?;
            Ok(Array1::from(flips).into_pyarray(py))
        })
    }
}

/// The outcome of `SurfaceIndex.best_fit`: the transform, how the fit stopped, its per-iteration
/// history, the per-point closest hits and the normal matrix of its last exact step.
#[pyclass(module = "troughscan._core", name = "BestFit", frozen, get_all)]
pub struct BestFitResult {
    T_reference_cloud: Py<PyArray2<f64>>,
    converged: bool,
    iterations: usize,
    coarse_iterations: usize,
    history_inliers: Py<PyArray1<f64>>,
    history_in_gate: Py<PyArray1<f64>>,
    history_threshold: Py<PyArray1<f64>>,
    history_rms: Py<PyArray1<f64>>,
    history_mean: Py<PyArray1<f64>>,
    history_step: Py<PyArray1<f64>>,
    history_exact: Py<PyArray1<f64>>,
    history_fixed: Py<PyArray1<f64>>,
    signed_distance: Py<PyArray1<f64>>,
    triangle: Py<PyArray1<i64>>,
    feature: Py<PyArray1<i8>>,
    boundary: Py<PyArray1<bool>>,
    inlier: Py<PyArray1<bool>>,
    centre: Py<PyArray1<f64>>,
    radius: f64,
    normal_matrix: Py<PyArray2<f64>>,
    fixed_directions: Py<PyArray2<f64>>,
}

/// A mesh prepared for closest-point queries (its BVH, pseudo-normals and topology).
#[pyclass(module = "troughscan._core", frozen)]
pub struct SurfaceIndex {
    index: ClosestIndex,
}

fn feature_code(h: &ClosestHit) -> i8 {
    region_code(h.region)
}

fn region_code(r: Region) -> i8 {
    match feature_of(r) {
        Feature::Face => 0,
        Feature::Edge => 1,
        Feature::Vertex => 2,
    }
}

/// Per-point columns of closest hits: (signed distance, triangle, feature, boundary); NaN / −1 /
/// −1 / false where there is none.
fn columns(hits: &[Option<ClosestHit>]) -> (Vec<f64>, Vec<i64>, Vec<i8>, Vec<bool>) {
    let n = hits.len();
    let (mut d, mut t, mut f, mut b) =
        (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    for h in hits {
        match h {
            Some(h) => {
                d.push(h.signed_distance);
                t.push(h.triangle as i64);
                f.push(feature_code(h));
                b.push(h.boundary);
            }
            None => {
                d.push(f64::NAN);
                t.push(-1);
                f.push(-1);
                b.push(false);
            }
        }
    }
    (d, t, f, b)
}

#[pymethods]
impl SurfaceIndex {
    #[new]
    fn new(py: Python<'_>, mesh_index: PyRef<'_, MeshIndex>) -> PyResult<Self> {
        guard("SurfaceIndex.new", || {
            let bvh = &mesh_index.bvh;
            let index = py.detach(|| ClosestIndex::new(bvh)).map_err(Error)?;
            Ok(SurfaceIndex { index })
        })
    }

    fn nbytes(&self) -> usize {
        self.index.nbytes()
    }

    /// Counts of the surface topology.
    fn topology(&self) -> TopologyReport {
        self.index.topology.report.into()
    }

    /// Which triangles to flip for a consistent orientation (bool per triangle).
    fn orientation_flips<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        guard("SurfaceIndex.orientation_flips", || {
            let idx = &self.index;
            let flips = py.detach(|| idx.topology.orientation_flips(&idx.mesh)).map_err(Error)?;
            Ok(Array1::from(flips).into_pyarray(py))
        })
    }

    /// (closest points (N,3), triangle (N,), signed distance (N,), feature (N,) int8, boundary (N,)).
    fn closest_points<'py>(
        &self, py: Python<'py>, points: PyReadonlyArray2<f64>, max_distance: f64,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<i8>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        guard("SurfaceIndex.closest_points", || {
            let p = rows3(&points, "points")?;
            let n = p.len();
            let mut hits = Vec::with_capacity(n);
            let mut start = 0;
            while start < n {
                let end = (start + CHUNK).min(n);
                let idx = &self.index;
                let chunk = &p[start..end];
                hits.extend(py.detach(|| idx.closest_many(chunk, max_distance)).map_err(Error)?);
                py.check_signals()?;
                start = end;
            }
            if n == 0 {
                // Still validate the arguments.
                self.index.closest_many(&[], max_distance).map_err(Error)?;
            }
            // Columns, converted in parallel by chunks.
            let parts: Vec<(Vec<f64>, (Vec<f64>, Vec<i64>, Vec<i8>, Vec<bool>))> = py.detach(|| {
                hits.par_chunks(1 << 16)
                    .map(|c| (c.iter().flat_map(|h| h.map_or([f64::NAN; 3], |h| h.point)).collect(), columns(c)))
                    .collect()
            });
            let (mut cp, mut d, mut t, mut f, mut b) = (
                Vec::with_capacity(3 * n),
                Vec::with_capacity(n),
                Vec::with_capacity(n),
                Vec::with_capacity(n),
                Vec::with_capacity(n),
            );
            for (c, (d1, t1, f1, b1)) in parts {
                cp.extend(c);
                d.extend(d1);
                t.extend(t1);
                f.extend(f1);
                b.extend(b1);
            }
            Ok((
                shaped((n, 3), cp, "points")?.into_pyarray(py),
                Array1::from(t).into_pyarray(py),
                Array1::from(d).into_pyarray(py),
                Array1::from(f).into_pyarray(py),
                Array1::from(b).into_pyarray(py),
            ))
        })
    }

    /// Rigid best-fit of `cloud` (N,3, cloud frame) starting from `init` = T_reference_cloud.
    /// Ctrl-C is honoured between iterations.
    #[pyo3(signature = (cloud, init, gate, max_iterations, tolerance, exclude_boundary, min_eigenvalue_ratio, trim_sigma, coarse_stride=1, coarse_tolerance=1e-4))]
    fn best_fit<'py>(
        &self, py: Python<'py>, cloud: PyReadonlyArray2<f64>, init: PyReadonlyArray2<f64>, gate: f64,
        max_iterations: usize, tolerance: f64, exclude_boundary: bool, min_eigenvalue_ratio: f64, trim_sigma: f64,
        coarse_stride: usize, coarse_tolerance: f64,
    ) -> PyResult<BestFitResult> {
        guard("SurfaceIndex.best_fit", || {
            let pts = rows3(&cloud, "cloud")?;
            let init = mat4(&init, "init")?;
            let params = BestFitParams {
                gate,
                max_iterations,
                tolerance,
                exclude_boundary,
                min_eigenvalue_ratio,
                trim_sigma,
                coarse_stride,
                coarse_tolerance,
            };
            let idx = &self.index;
            let mut fit = py.detach(|| BestFit::new(idx, &pts, init, params)).map_err(Error)?;
            drop(pts);
            loop {
                let more = py.detach(|| fit.iterate()).map_err(Error)?;
                py.check_signals()?;
                if !more {
                    break;
                }
            }
            let res = py.detach(|| fit.finish());
            let t = Array2::from_shape_fn((4, 4), |(i, j)| res.transform[i][j]);
            let hist = |f: &dyn Fn(&Iteration) -> f64| {
                Array1::from(res.history.iter().map(f).collect::<Vec<f64>>()).into_pyarray(py).unbind()
            };
            let pts = &res.points;
            let (d, tri, f, b): (Vec<f64>, Vec<i64>, Vec<i8>, Vec<bool>) = py.detach(|| {
                (
                    pts.par_iter().map(|r| r.signed_distance).collect(),
                    pts.par_iter().map(|r| if r.found() { r.triangle as i64 } else { -1 }).collect(),
                    pts.par_iter().map(|r| if r.found() { region_code(r.region) } else { -1 }).collect(),
                    pts.par_iter().map(|r| r.boundary).collect(),
                )
            });
            Ok(BestFitResult {
                T_reference_cloud: t.into_pyarray(py).unbind(),
                converged: res.converged,
                iterations: res.history.len(),
                coarse_iterations: res.coarse_iterations,
                history_inliers: hist(&|h| h.inliers as f64),
                history_in_gate: hist(&|h| h.in_gate as f64),
                history_threshold: hist(&|h| h.threshold),
                history_rms: hist(&|h| h.rms),
                history_mean: hist(&|h| h.mean),
                history_step: hist(&|h| h.step),
                history_exact: hist(&|h| h.exact as u8 as f64),
                history_fixed: hist(&|h| h.fixed as f64),
                signed_distance: Array1::from(d).into_pyarray(py).unbind(),
                triangle: Array1::from(tri).into_pyarray(py).unbind(),
                feature: Array1::from(f).into_pyarray(py).unbind(),
                boundary: Array1::from(b).into_pyarray(py).unbind(),
                inlier: Array1::from(res.inlier).into_pyarray(py).unbind(),
                centre: Array1::from(res.centre.to_vec()).into_pyarray(py).unbind(),
                radius: res.radius,
                normal_matrix: m6_array(&res.normal_matrix).into_pyarray(py).unbind(),
                fixed_directions: rows6_array(&res.fixed_directions).into_pyarray(py).unbind(),
            })
        })
    }
}
