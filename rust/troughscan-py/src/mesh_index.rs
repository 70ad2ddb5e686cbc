//! `MeshIndex`: the BVH of a triangle mesh and its ray casting (the scanner simulation that casts
//! against it is in [`crate::scanner`]).

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;

use std::sync::OnceLock;

use troughscan_core::mesh::bvh::Bvh;
use troughscan_core::mesh::raycast::{check_rays, RayIndex};
use troughscan_core::mesh::Mesh;
use troughscan_core::scanner::grid_cast::{cast_grid_into, GridSpec};
use troughscan_core::{memory, CoreError};

use crate::convert::{mat3, rows3, shaped, vec3};
use crate::errors::{guard, Error, CHUNK};

/// A triangle mesh with its BVH (float64), and the 4-wide hierarchy of generic ray casting (made on
/// the first `cast_rays`). See `troughscan.MeshIndex`.
#[pyclass(module = "troughscan._core", frozen)]
pub struct MeshIndex {
    pub bvh: Bvh,
    rays: OnceLock<RayIndex>,
}

impl MeshIndex {
    pub fn from_bvh(bvh: Bvh) -> Self {
        MeshIndex { bvh, rays: OnceLock::new() }
    }
}

/// The core's mesh of `(N, 3)` float64 vertices and `(M, 3)` int64 vertex indices (checked).
pub fn mesh_of(vertices: &PyReadonlyArray2<f64>, triangles: &PyReadonlyArray2<i64>) -> Result<Mesh, Error> {
    let v = rows3(vertices, "vertices")?.into_owned();
    let t = triangles.as_array();
    if t.ncols() != 3 {
        return Err(Error(CoreError::invalid("triangles", "expected shape (M, 3)")));
    }
    let mut tris = Vec::with_capacity(t.nrows());
    for (i, r) in t.rows().into_iter().enumerate() {
        let mut tri = [0u32; 3];
        for k in 0..3 {
            if r[k] < 0 || r[k] > u32::MAX as i64 {
                return Err(Error(CoreError::invalid("triangles", format!("triangle {i} has index {}", r[k]))));
            }
            tri[k] = r[k] as u32;
        }
        tris.push(tri);
    }
    Mesh::new(v, tris).map_err(Error)
}

#[pymethods]
impl MeshIndex {
    #[new]
    fn new(py: Python<'_>, vertices: PyReadonlyArray2<f64>, triangles: PyReadonlyArray2<i64>) -> PyResult<Self> {
        guard("MeshIndex.new", || {
            let mesh = mesh_of(&vertices, &triangles)?;
            let bvh = py.detach(|| Bvh::build(mesh)).map_err(Error)?;
            Ok(MeshIndex::from_bvh(bvh))
        })
    }

    fn nbytes(&self) -> usize {
        self.bvh.nbytes() + self.rays.get().map_or(0, RayIndex::nbytes)
    }

    /// (t, triangle, normal) of the nearest hit of each ray; inf / -1 / 0 on a miss.
    fn cast_rays<'py>(
        &self, py: Python<'py>, origins: PyReadonlyArray2<f64>, directions: PyReadonlyArray2<f64>, t_max: f64,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f64>>)> {
        guard("MeshIndex.cast_rays", || {
            let o = rows3(&origins, "origins")?;
            let d = rows3(&directions, "directions")?;
            if o.len() != d.len() {
                return Err(Error(CoreError::invalid("directions", "length differs from origins")).into());
            }
            if !(t_max > 0.0) {
                return Err(
                    Error(CoreError::invalid("t_max", format!("must be > 0 (inf: unbounded), got {t_max}"))).into()
                );
            }
            py.detach(|| check_rays(&o, &d)).map_err(Error)?;
            let n = o.len();
            let index = match self.rays.get() {
                Some(index) => index,
                None => {
                    let built = py.detach(|| RayIndex::new(&self.bvh)).map_err(Error)?;
                    self.rays.get_or_init(|| built)
                }
            };
            // The outputs filled in place, chunk by chunk of the rays.
            let mut t = vec![f64::INFINITY; n];
            let mut tri = vec![-1i64; n];
            let mut normal = vec![0.0f64; 3 * n];
            let mut start = 0;
            while start < n {
                let end = (start + CHUNK).min(n);
                py.detach(|| {
                    let (normal, _) = normal[3 * start..3 * end].as_chunks_mut::<3>();
                    index.cast_many_into(
                        &self.bvh,
                        &o[start..end],
                        &d[start..end],
                        t_max,
                        &mut t[start..end],
                        &mut tri[start..end],
                        normal,
                    );
                });
                py.check_signals()?;
                start = end;
            }
            Ok((
                Array1::from(t).into_pyarray(py),
                Array1::from(tri).into_pyarray(py),
                shaped((n, 3), normal, "normal")?.into_pyarray(py),
            ))
        })
    }

    /// Cast a scanner grid: returns (t, triangle) as (rows, cols) arrays; inf / -1 on a miss.
    fn cast_grid<'py>(
        &self, py: Python<'py>, origin: Vec<f64>, r_world_scan: PyReadonlyArray2<f64>, el_top: f64, del: f64,
        nrows: usize, az0: f64, daz: f64, ncols: usize,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<i64>>)> {
        guard("MeshIndex.cast_grid", || {
            let origin = vec3(origin, "origin")?;
            let rot = mat3(&r_world_scan, "r_world_scan")?;
            let spec = GridSpec { el_top, del, nrows, az0, daz, ncols };
            spec.validate().map_err(Error)?;
            // the ranges (float64) and triangles (int64) the arrays returned hold, cast in place
            memory::check(nrows as u128 * ncols as u128 * 16, "the cast grid").map_err(Error)?;
            let mut t = vec![0.0f64; nrows * ncols];
            let mut tri = vec![0i64; nrows * ncols];
            py.detach(|| cast_grid_into(&self.bvh.mesh, origin, &rot, &spec, &mut t, &mut tri)).map_err(Error)?;
            let t = shaped((nrows, ncols), t, "grid")?;
            let tri = shaped((nrows, ncols), tri, "grid")?;
            Ok((t.into_pyarray(py), tri.into_pyarray(py)))
        })
    }
}
