//! Registration kernels: `KdTree`, `IcpTarget` (points with normals, a tree, a grid: ICP, normal equations,
//! residuals), scan-grid normals and low-pass filter, point-pair alignment. Private: the Python
//! classes in `troughscan.kdtree`, `troughscan.icp` and `troughscan.registration` own defaults and
//! validation.

use std::sync::Arc;

use numpy::ndarray::Array1;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use rayon::prelude::*;

use troughscan_core::geom::kabsch;
use troughscan_core::registration::icp::{self, Icp, IcpParams, Kernel, Method, Status, System};
use troughscan_core::registration::kdtree;
use troughscan_core::registration::normals::{knn_normals, PcaNormal};
use troughscan_core::registration::quadric;
use troughscan_core::registration::scan_grid::check_half_window;
use troughscan_core::registration::scan_grid::ScanGrid;
use troughscan_core::registration::target::{Association, Target};
use troughscan_core::{memory, CoreError};

use crate::convert::{m6_array, points_array, rigid, rigid_array, rows3, shaped, slice1, vec3};
use crate::errors::{guard, Error, CHUNK};

type Arrays<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

fn method(name: &str) -> Result<Method, Error> {
    match name {
        "point_to_plane" => Ok(Method::PointToPlane),
        "point_to_point" => Ok(Method::PointToPoint),
        _ => {
            Err(CoreError::invalid("method", format!("expected 'point_to_plane' or 'point_to_point', got {name:?}"))
                .into())
        }
    }
}

fn association(name: &str) -> Result<Association, Error> {
    match name {
        "kdtree" => Ok(Association::KdTree),
        "grid" => Ok(Association::Grid),
        _ => Err(CoreError::invalid("association", format!("expected 'grid' or 'kdtree', got {name:?}")).into()),
    }
}

fn kernel(name: &str) -> Result<Kernel, Error> {
    match name {
        "l2" | "none" => Ok(Kernel::L2),
        "huber" => Ok(Kernel::Huber),
        "tukey" => Ok(Kernel::Tukey),
        "cauchy" => Ok(Kernel::Cauchy),
        _ => {
            Err(CoreError::invalid("kernel", format!("expected 'tukey', 'huber', 'cauchy' or 'l2', got {name:?}"))
                .into())
        }
    }
}

fn normals_out(py: Python<'_>, n: Vec<PcaNormal>) -> PyResult<Arrays<'_>> {
    let variation: Vec<f64> = n.iter().map(|x| x.variation).collect();
    let offset: Vec<f64> = n.iter().map(|x| x.offset).collect();
    let normal: Vec<[f64; 3]> = n.into_iter().map(|x| x.normal).collect();
    Ok((
        points_array(normal)?.into_pyarray(py),
        Array1::from(variation).into_pyarray(py),
        Array1::from(offset).into_pyarray(py),
    ))
}

/// A static KD-tree over (N, 3) float64 points. See `troughscan.KdTree`.
#[pyclass(module = "troughscan._core", frozen, name = "KdTree")]
pub struct PyKdTree {
    tree: Arc<kdtree::KdTree>,
}

#[pymethods]
impl PyKdTree {
    #[new]
    fn new(py: Python<'_>, points: PyReadonlyArray2<f64>) -> PyResult<Self> {
        guard("KdTree.new", || {
            let p = rows3(&points, "points")?;
            let tree = py.detach(|| kdtree::KdTree::build(&p)).map_err(Error)?;
            Ok(PyKdTree { tree: Arc::new(tree) })
        })
    }

    fn __len__(&self) -> usize {
        self.tree.len()
    }

    fn nbytes(&self) -> usize {
        self.tree.nbytes()
    }

    fn center(&self) -> Vec<f64> {
        self.tree.center().to_vec()
    }

    /// (distances (N, k), indices (N, k)); inf / -1 beyond max_distance.
    fn query<'py>(
        &self, py: Python<'py>, points: PyReadonlyArray2<f64>, k: usize, max_distance: f64,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<i64>>)> {
        guard("KdTree.query", || {
            let q = rows3(&points, "points")?;
            let n = q.len();
            // k within the tree and the (n, k) result within memory, before anything is allocated.
            self.tree.check_query(n, k, max_distance).map_err(Error)?;
            let what = "KD-tree query results";
            let mut dist = memory::filled(n * k, f64::INFINITY, what).map_err(Error)?;
            let mut idx = memory::filled(n * k, -1i64, what).map_err(Error)?;
            for ((chunk, d), i) in q.chunks(CHUNK).zip(dist.chunks_mut(CHUNK * k)).zip(idx.chunks_mut(CHUNK * k)) {
                py.detach(|| self.tree.query_into(chunk, k, max_distance, d, i)).map_err(Error)?;
                py.check_signals()?;
            }
            let dist = shaped((n, k), dist, "k")?;
            let idx = shaped((n, k), idx, "k")?;
            Ok((dist.into_pyarray(py), idx.into_pyarray(py)))
        })
    }

    /// PCA normals of the tree's own points (given again, in the same order) from k neighbours.
    #[pyo3(signature = (points, k, max_radius, viewpoint=None))]
    fn knn_normals<'py>(
        &self, py: Python<'py>, points: PyReadonlyArray2<f64>, k: usize, max_radius: f64, viewpoint: Option<Vec<f64>>,
    ) -> PyResult<Arrays<'py>> {
        guard("KdTree.knn_normals", || {
            let p = rows3(&points, "points")?;
            if p.len() != self.tree.len() {
                return Err(Error(CoreError::invalid("points", "must be the points the tree was built on")).into());
            }
            if !(max_radius > 0.0) {
                return Err(Error(CoreError::invalid("max_radius", "must be > 0")).into());
            }
            if k == 0 {
                return Err(Error(CoreError::invalid("k", "must be >= 1")).into());
            }
            let vp = viewpoint.map(|v| vec3(v, "viewpoint")).transpose()?;
            let n = py.detach(|| knn_normals(&self.tree, &p, k, max_radius, vp));
            normals_out(py, n)
        })
    }
}

/// A registration target: points with optional normals and local-plane offsets, a KD-tree (built
/// when first needed unless given) and an optional scanner grid.
#[pyclass(module = "troughscan._core", frozen)]
pub struct IcpTarget {
    target: Target,
}

/// The Gauss–Newton system of one correspondence pass (see `IcpTarget.normal_equations`): for the
/// increment `δ = [ω (rad), v (m)]` of a left perturbation in the target frame.
#[pyclass(module = "troughscan._core", frozen, get_all)]
pub struct NormalEquations {
    /// (6, 6) Σ w JᵀJ (robust weights).
    h: Py<PyArray2<f64>>,
    /// (6,) Σ w Jᵀ r.
    g: Py<PyArray1<f64>>,
    /// (6, 6) Σ JᵀJ with unit weights.
    information: Py<PyArray2<f64>>,
    count: usize,
    sum_r2: f64,
    sum_r: f64,
    scale: f64,
}

impl NormalEquations {
    fn new(py: Python<'_>, s: &System) -> Self {
        NormalEquations {
            h: m6_array(&s.lsq.h).into_pyarray(py).unbind(),
            g: Array1::from(s.lsq.g.to_vec()).into_pyarray(py).unbind(),
            information: m6_array(&s.information.h).into_pyarray(py).unbind(),
            count: s.lsq.count,
            sum_r2: s.lsq.sum_r2,
            sum_r: s.lsq.sum_r,
            scale: s.scale,
        }
    }
}

/// The end of an ICP run (see `IcpTarget.icp`): the pose, how the run ended and the system of its
/// last pass.
#[pyclass(module = "troughscan._core", frozen, get_all)]
pub struct IcpOutcome {
    /// (4, 4) the estimated transform.
    T_target_source: Py<PyArray2<f64>>,
    /// "converged", "max_iterations", "too_few_correspondences", "degenerate" or "diverged".
    status: &'static str,
    iterations: usize,
    num_source: usize,
    /// (3,) the centre the rotation is expressed about (target frame, m).
    rotation_center: Vec<f64>,
    /// The normal equations of the last pass.
    system: Py<NormalEquations>,
}

fn status_name(s: Status) -> &'static str {
    match s {
        Status::Running => "running",
        Status::Converged => "converged",
        Status::MaxIterations => "max_iterations",
        Status::TooFewCorrespondences => "too_few_correspondences",
        Status::Degenerate => "degenerate",
        Status::Diverged => "diverged",
    }
}

#[pymethods]
impl IcpTarget {
    #[new]
    /// `points` (target frame) and, when already built on them, their `tree`; without one the
    /// KD-tree is built when first needed. `grid`: (row, col, grid_shape, wrap, half_window) of a
    /// target scan in its scanner frame, for projective association.
    #[pyo3(signature = (points, normals=None, offsets=None, grid=None, tree=None))]
    fn new(
        py: Python<'_>, points: PyReadonlyArray2<f64>, normals: Option<PyReadonlyArray2<f64>>,
        offsets: Option<PyReadonlyArray1<f64>>,
        grid: Option<(PyReadonlyArray1<i32>, PyReadonlyArray1<i32>, (usize, usize), bool, usize)>,
        tree: Option<&PyKdTree>,
    ) -> PyResult<Self> {
        guard("IcpTarget.new", || {
            let p = rows3(&points, "points")?;
            let n = match &normals {
                Some(a) => Some(rows3(a, "normals")?),
                None => None,
            };
            let o = match &offsets {
                Some(a) => Some(slice1(a, "offsets", "float64")?),
                None => None,
            };
            let target = match tree {
                Some(t) if t.tree.len() != p.len() => {
                    return Err(Error(CoreError::invalid(
                        "tree",
                        format!("built on {} points, not the {} given", t.tree.len(), p.len()),
                    ))
                    .into())
                }
                Some(t) => {
                    let tree = t.tree.clone();
                    py.detach(|| Target::new(tree, n.as_deref(), o)).map_err(Error)?
                }
                None => py.detach(|| Target::from_points(&p, n.as_deref(), o)).map_err(Error)?,
            };
            let target = match &grid {
                None => target,
                Some((row, col, (nr, nc), wrap, half)) => {
                    let (r, c) = grid_slices(row, col)?;
                    py.detach(|| target.with_grid(r, c, *nr, *nc, *wrap, *half)).map_err(Error)?
                }
            };
            Ok(IcpTarget { target })
        })
    }

    /// A target scan thinned to every `stride`-th grid row and column, with grid normals and
    /// projective association (see `Target::from_scan_grid`). Returns (target, index into the
    /// given points (int64), row, col, grid_shape, wrap, num_finite) of the thinned scan.
    #[staticmethod]
    #[pyo3(signature = (points, row, col, grid_shape, wrap, stride, normal_half, max_range_jump, window))]
    fn from_scan_grid<'py>(
        py: Python<'py>, points: PyReadonlyArray2<f64>, row: PyReadonlyArray1<i32>, col: PyReadonlyArray1<i32>,
        grid_shape: (usize, usize), wrap: Option<bool>, stride: usize, normal_half: usize, max_range_jump: f64,
        window: usize,
    ) -> PyResult<(
        Self,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<i32>>,
        Bound<'py, PyArray1<i32>>,
        (usize, usize),
        bool,
        usize,
    )> {
        guard("IcpTarget.from_scan_grid", || {
            let p = rows3(&points, "points")?;
            let (r, c) = grid_slices(&row, &col)?;
            let (nr, nc) = grid_shape;
            let (target, sub) = py
                .detach(|| Target::from_scan_grid(&p, r, c, nr, nc, wrap, stride, normal_half, max_range_jump, window))
                .map_err(Error)?;
            let index = Array1::from(sub.index.iter().map(|&i| i as i64).collect::<Vec<_>>()).into_pyarray(py);
            let (rows, cols) = (Array1::from(sub.rows).into_pyarray(py), Array1::from(sub.cols).into_pyarray(py));
            Ok((IcpTarget { target }, index, rows, cols, (sub.nrows, sub.ncols), sub.wrap, sub.num_finite))
        })
    }

    /// The target's points (target frame), in their original order (a copy).
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        guard(
            "IcpTarget.points",
            || Ok(points_array(py.detach(|| self.target.points().into_owned()))?.into_pyarray(py)),
        )
    }

    /// The normals (zero rows: none) and the local-plane offsets, in the points' order, or None.
    fn normals<'py>(
        &self, py: Python<'py>,
    ) -> PyResult<Option<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)>> {
        guard("IcpTarget.normals", || {
            let Some(n) = self.target.normals() else {
                return Ok(None);
            };
            let n = n.into_owned();
            let o = self.target.offsets().map(|v| v.into_owned()).unwrap_or_else(|| vec![0.0; n.len()]);
            Ok(Some((points_array(n)?.into_pyarray(py), Array1::from(o).into_pyarray(py))))
        })
    }

    fn center(&self) -> Vec<f64> {
        self.target.center().to_vec()
    }

    /// The target's KD-tree (built now when it was not yet).
    fn kdtree(&self, py: Python<'_>) -> PyResult<PyKdTree> {
        guard("IcpTarget.kdtree", || Ok(PyKdTree { tree: py.detach(|| self.target.tree()) }))
    }

    /// (el_top, del, az0, daz) fitted to the target grid (rad), or None.
    fn grid_angles(&self) -> Option<(f64, f64, f64, f64)> {
        self.target.grid().map(|g| (g.angles.el_top, g.angles.del, g.angles.az0, g.angles.daz))
    }

    /// Run ICP; returns its `IcpOutcome` (pose, status, iterations, last system, rotation centre).
    #[pyo3(signature = (source, init, method, max_correspondence_distance, max_iterations, rotation_eps,
                        translation_eps, kernel, kernel_scale, min_correspondences, max_translation, max_rotation,
                        association="kdtree", coarse_stride=1))]
    fn icp<'py>(
        &self, py: Python<'py>, source: PyReadonlyArray2<f64>, init: PyReadonlyArray2<f64>, method: &str,
        max_correspondence_distance: f64, max_iterations: usize, rotation_eps: f64, translation_eps: f64, kernel: &str,
        kernel_scale: Option<f64>, min_correspondences: usize, max_translation: f64, max_rotation: f64,
        association: &str, coarse_stride: usize,
    ) -> PyResult<IcpOutcome> {
        guard("IcpTarget.icp", || {
            let src = rows3(&source, "source")?;
            let init = rigid(&init, "init")?;
            let params = IcpParams {
                method: self::method(method)?,
                max_correspondence_distance,
                max_iterations,
                rotation_eps,
                translation_eps,
                kernel: self::kernel(kernel)?,
                kernel_scale,
                min_correspondences,
                max_translation,
                max_rotation,
                association: self::association(association)?,
                coarse_stride: coarse_stride.max(1),
            };
            if max_iterations == 0 {
                return Err(Error(CoreError::invalid("max_iterations", "must be >= 1")).into());
            }
            let mut run = py.detach(|| Icp::new(&src, &self.target, &init, params)).map_err(Error)?;
            loop {
                let st = py.detach(|| run.step());
                py.check_signals()?;
                if st != Status::Running {
                    break;
                }
            }
            Ok(IcpOutcome {
                T_target_source: rigid_array(&run.t_target_source()).into_pyarray(py).unbind(),
                status: status_name(run.status),
                iterations: run.iterations,
                num_source: run.num_source(),
                rotation_center: run.rotation_center().to_vec(),
                system: Py::new(py, NormalEquations::new(py, &run.last))?,
            })
        })
    }

    /// The Gauss–Newton system of `source` mapped by `T_target_source` (one correspondence pass).
    #[pyo3(signature = (source, T_target_source, method, max_correspondence_distance, kernel, kernel_scale=None,
                        association="kdtree"))]
    fn normal_equations<'py>(
        &self, py: Python<'py>, source: PyReadonlyArray2<f64>, T_target_source: PyReadonlyArray2<f64>, method: &str,
        max_correspondence_distance: f64, kernel: &str, kernel_scale: Option<f64>, association: &str,
    ) -> PyResult<NormalEquations> {
        guard("IcpTarget.normal_equations", || {
            let src = rows3(&source, "source")?;
            let m = rigid(&T_target_source, "T_target_source")?;
            let (meth, kern, assoc) = (self::method(method)?, self::kernel(kernel)?, self::association(association)?);
            if meth == Method::PointToPlane && !self.target.has_normals() {
                return Err(Error(CoreError::invalid("target", "point-to-plane needs target normals")).into());
            }
            let s = py.detach(|| {
                icp::normal_equations(
                    &src,
                    &m,
                    &self.target,
                    meth,
                    max_correspondence_distance,
                    kern,
                    kernel_scale,
                    assoc,
                )
            });
            Ok(NormalEquations::new(py, &s))
        })
    }

    /// Signed residuals (NaN where unmatched), target indices (-1) and distances to them (inf) of
    /// `source` under the transform.
    #[pyo3(signature = (source, T_target_source, method, max_distance, association="kdtree"))]
    fn residuals<'py>(
        &self, py: Python<'py>, source: PyReadonlyArray2<f64>, T_target_source: PyReadonlyArray2<f64>, method: &str,
        max_distance: f64, association: &str,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<f64>>)> {
        guard("IcpTarget.residuals", || {
            let src = rows3(&source, "source")?;
            let m = rigid(&T_target_source, "T_target_source")?;
            let (meth, assoc) = (self::method(method)?, self::association(association)?);
            if meth == Method::PointToPlane && !self.target.has_normals() {
                return Err(Error(CoreError::invalid("target", "point-to-plane needs target normals")).into());
            }
            let (r, i, d) = py.detach(|| icp::residuals(&src, &m, &self.target, meth, max_distance, assoc));
            Ok((Array1::from(r).into_pyarray(py), Array1::from(i).into_pyarray(py), Array1::from(d).into_pyarray(py)))
        })
    }
}

/// Residuals of several point sets against one scan's surface on its own grid (scanner frame):
/// each `sources[k]` mapped by `transforms[k]` (`T_scan_source`), matched projectively on the grid
/// and measured to the 3×3 local plane there (evaluated only where asked; no search tree). One
/// `(residuals (NaN where unmatched), distances to the matched point (inf))` per source.
#[pyfunction]
#[pyo3(signature = (points, row, col, grid_shape, wrap, sources, transforms, max_distance, search_half=1, normal_half=1,
                    max_range_jump=0.05))]
fn grid_plane_residuals<'py>(
    py: Python<'py>, points: PyReadonlyArray2<f64>, row: PyReadonlyArray1<i32>, col: PyReadonlyArray1<i32>,
    grid_shape: (usize, usize), wrap: bool, sources: Vec<PyReadonlyArray2<'py, f64>>,
    transforms: Vec<PyReadonlyArray2<'py, f64>>, max_distance: f64, search_half: usize, normal_half: usize,
    max_range_jump: f64,
) -> PyResult<Vec<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)>> {
    guard("grid_plane_residuals", || {
        let p = rows3(&points, "points")?;
        if sources.len() != transforms.len() {
            return Err(Error(CoreError::invalid("transforms", "one transform per source")).into());
        }
        if !(max_distance > 0.0) || search_half > 8 || normal_half > 8 {
            return Err(Error(CoreError::invalid("max_distance", "must be > 0 (and the half windows <= 8)")).into());
        }
        let (r, c) = grid_slices(&row, &col)?;
        let (grid, angles) = py
            .detach(|| {
                if p.par_iter().any(|q| !(q[0].is_finite() && q[1].is_finite() && q[2].is_finite())) {
                    return Err(CoreError::invalid("points", "contains NaN or inf"));
                }
                let g = ScanGrid::new(&p, r, c, grid_shape.0, grid_shape.1, wrap)?;
                let a = g.angles()?;
                Ok((g, a))
            })
            .map_err(Error)?;
        let mut out = Vec::with_capacity(sources.len());
        for (s, t) in sources.iter().zip(&transforms) {
            let src = rows3(s, "sources")?;
            let m = rigid(t, "transforms")?;
            let (r, d) = py.detach(|| {
                grid.plane_residuals(
                    &angles,
                    &m.apply_many(&src),
                    search_half,
                    normal_half,
                    max_range_jump,
                    max_distance,
                )
            });
            out.push((Array1::from(r).into_pyarray(py), Array1::from(d).into_pyarray(py)));
            py.check_signals()?;
        }
        Ok(out)
    })
}

fn grid_slices<'a>(
    row: &'a PyReadonlyArray1<'a, i32>, col: &'a PyReadonlyArray1<'a, i32>,
) -> Result<(&'a [i32], &'a [i32]), Error> {
    Ok((slice1(row, "row", "int32")?, slice1(col, "col", "int32")?))
}

/// `f` of the scan grid of `points` (GIL released).
fn on_scan_grid<T: Send>(
    py: Python<'_>, (points, row, col): (PyReadonlyArray2<f64>, PyReadonlyArray1<i32>, PyReadonlyArray1<i32>),
    grid_shape: (usize, usize), wrap: bool, f: impl FnOnce(&ScanGrid) -> T + Send,
) -> PyResult<T> {
    let p = rows3(&points, "points")?;
    let (r, c) = grid_slices(&row, &col)?;
    let out = py.detach(|| ScanGrid::new(&p, r, c, grid_shape.0, grid_shape.1, wrap).map(|g| f(&g)));
    Ok(out.map_err(Error)?)
}

/// Normals from the scan's row/column grid window, facing the scanner: (normals, variation, offset).
#[pyfunction]
#[pyo3(signature = (points, row, col, grid_shape, half_window, max_range_jump, wrap))]
fn grid_normals<'py>(
    py: Python<'py>, points: PyReadonlyArray2<f64>, row: PyReadonlyArray1<i32>, col: PyReadonlyArray1<i32>,
    grid_shape: (usize, usize), half_window: usize, max_range_jump: f64, wrap: bool,
) -> PyResult<Arrays<'py>> {
    guard("grid_normals", || {
        check_half_window(half_window, "half_window").map_err(Error)?;
        let n = on_scan_grid(py, (points, row, col), grid_shape, wrap, |g| g.normals(half_window, max_range_jump))?;
        normals_out(py, n)
    })
}

/// The mild low-pass filter on the scan grid (points moved along their beams).
#[pyfunction]
#[pyo3(signature = (points, row, col, grid_shape, half_window, max_range_jump, wrap))]
fn grid_lowpass<'py>(
    py: Python<'py>, points: PyReadonlyArray2<f64>, row: PyReadonlyArray1<i32>, col: PyReadonlyArray1<i32>,
    grid_shape: (usize, usize), half_window: usize, max_range_jump: f64, wrap: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("grid_lowpass", || {
        check_half_window(half_window, "half_window").map_err(Error)?;
        let f = on_scan_grid(py, (points, row, col), grid_shape, wrap, |g| g.lowpass(half_window, max_range_jump))?;
        Ok(points_array(f)?.into_pyarray(py))
    })
}

/// The quadric-patch planes of a grid target's points (`troughscan_core::registration::quadric`):
/// `(normals, offsets)`, the given ones where no patch is fixed. `operators` (512, 3, 9) and `fits`
/// (512,) by window pattern.
#[pyfunction]
#[pyo3(signature = (points, row, col, grid_shape, wrap, normals, offsets, operators, fits, max_range_jump))]
fn grid_quadric_planes<'py>(
    py: Python<'py>, points: PyReadonlyArray2<f64>, row: PyReadonlyArray1<i32>, col: PyReadonlyArray1<i32>,
    grid_shape: (usize, usize), wrap: bool, normals: PyReadonlyArray2<f64>, offsets: PyReadonlyArray1<f64>,
    operators: PyReadonlyArray3<f64>, fits: PyReadonlyArray1<bool>, max_range_jump: f64,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)> {
    guard("grid_quadric_planes", || {
        let n = rows3(&normals, "normals")?;
        let off = slice1(&offsets, "offsets", "float64")?;
        let fits = slice1(&fits, "fits", "bool")?;
        if operators.shape() != [quadric::PATTERNS, 3, 9] {
            return Err(Error(CoreError::invalid(
                "operators",
                format!("expected shape (512, 3, 9), got {:?}", operators.shape()),
            ))
            .into());
        }
        let flat =
            operators.as_slice().map_err(|_| Error(CoreError::invalid("operators", "must be contiguous float64")))?;
        let ops: Vec<quadric::Operator> =
            flat.chunks_exact(27).map(|w| std::array::from_fn(|r| std::array::from_fn(|j| w[9 * r + j]))).collect();
        let (nrm, o) = on_scan_grid(py, (points, row, col), grid_shape, wrap, |g| {
            quadric::quadric_planes(g, &n, off, &ops, fits, max_range_jump)
        })?
        .map_err(Error)?;
        Ok((points_array(nrm)?.into_pyarray(py), Array1::from(o).into_pyarray(py)))
    })
}

/// Kabsch / Umeyama: (T_target_source 4x4, scale).
#[pyfunction]
fn align_point_pairs<'py>(
    py: Python<'py>, source_points: PyReadonlyArray2<f64>, target_points: PyReadonlyArray2<f64>, with_scale: bool,
) -> PyResult<(Bound<'py, PyArray2<f64>>, f64)> {
    guard("align_point_pairs", || {
        let s = rows3(&source_points, "source_points")?;
        let t = rows3(&target_points, "target_points")?;
        let (r, scale) = kabsch::align_point_pairs(&s, &t, with_scale).map_err(Error)?;
        let mut m = rigid_array(&r);
        for i in 0..3 {
            for j in 0..3 {
                m[[i, j]] *= scale;
            }
        }
        Ok((m.into_pyarray(py), scale))
    })
}

pub fn register(m: &Bound<PyModule>) -> PyResult<()> {
    m.add_class::<PyKdTree>()?;
    m.add_class::<IcpTarget>()?;
    m.add_class::<IcpOutcome>()?;
    m.add_class::<NormalEquations>()?;
    m.add_function(wrap_pyfunction!(grid_normals, m)?)?;
    m.add_function(wrap_pyfunction!(grid_plane_residuals, m)?)?;
    m.add_function(wrap_pyfunction!(grid_lowpass, m)?)?;
    m.add_function(wrap_pyfunction!(grid_quadric_planes, m)?)?;
    m.add_function(wrap_pyfunction!(align_point_pairs, m)?)?;
    Ok(())
}
