//! `MeshIndex`: the BVH of a triangle mesh, its ray casting and the scanner simulation.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use troughscan_core::mesh::bvh::Bvh;
use troughscan_core::mesh::Mesh;
use troughscan_core::scanner::grid_cast::{cast_grid, GridSpec, NO_HIT};
use troughscan_core::scanner::physics::{self, Beam, ErrorModel, Material, Multipath, Scene, Specular};
use troughscan_core::CoreError;

use crate::convert::{mat3, points_array, rows3, shaped, slice1, vec3};
use crate::errors::{Error, CHUNK};

/// One simulated scan (see `MeshIndex.simulate_scan`): the measured points (scanner frame) on
/// their grid cells, and the truth behind each.
#[pyclass(module = "troughscan._core", frozen, get_all)]
pub struct SimulatedScan {
    points: Py<PyArray2<f64>>,
    row: Py<PyArray1<i32>>,
    col: Py<PyArray1<i32>>,
    intensity: Py<PyArray1<f32>>,
    true_point: Py<PyArray2<f64>>,
    triangle: Py<PyArray1<i64>>,
    incidence: Py<PyArray1<f64>>,
    true_range: Py<PyArray1<f64>>,
    flags: Py<PyArray1<u8>>,
}

/// A triangle mesh with its BVH (float64). See `troughscan.MeshIndex`.
#[pyclass(module = "troughscan._core", frozen)]
pub struct MeshIndex {
    pub bvh: Bvh,
}

#[pymethods]
impl MeshIndex {
    #[new]
    fn new(py: Python<'_>, vertices: PyReadonlyArray2<f64>, triangles: PyReadonlyArray2<i64>) -> PyResult<Self> {
        let v = rows3(&vertices, "vertices")?.into_owned();
        let t = triangles.as_array();
        if t.ncols() != 3 {
            return Err(Error(CoreError::invalid("triangles", "expected shape (M, 3)")).into());
        }
        let mut tris = Vec::with_capacity(t.nrows());
        for (i, r) in t.rows().into_iter().enumerate() {
            let mut tri = [0u32; 3];
            for k in 0..3 {
                if r[k] < 0 || r[k] > u32::MAX as i64 {
                    return Err(
                        Error(CoreError::invalid("triangles", format!("triangle {i} has index {}", r[k]))).into()
                    );
                }
                tri[k] = r[k] as u32;
            }
            tris.push(tri);
        }
        let mesh = Mesh::new(v, tris).map_err(Error)?;
        let bvh = py.detach(|| Bvh::build(mesh)).map_err(Error)?;
        Ok(MeshIndex { bvh })
    }

    fn nbytes(&self) -> usize {
        self.bvh.nbytes()
    }

    /// (t, triangle, normal) of the nearest hit of each ray; inf / -1 / 0 on a miss.
    fn cast_rays<'py>(
        &self, py: Python<'py>, origins: PyReadonlyArray2<f64>, directions: PyReadonlyArray2<f64>, t_max: f64,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f64>>)> {
        let o = rows3(&origins, "origins")?;
        let d = rows3(&directions, "directions")?;
        if o.len() != d.len() {
            return Err(Error(CoreError::invalid("directions", "length differs from origins")).into());
        }
        let n = o.len();
        let mut t = Vec::with_capacity(n);
        let mut tri = Vec::with_capacity(n);
        let mut normal = Vec::with_capacity(n);
        let mut start = 0;
        while start < n {
            let end = (start + CHUNK).min(n);
            let hits = py.detach(|| self.bvh.cast_many(&o[start..end], &d[start..end], t_max));
            for h in hits {
                match h {
                    Some(h) => {
                        t.push(h.t);
                        tri.push(h.triangle as i64);
                        normal.push(self.bvh.mesh.face_normal(h.triangle as usize));
                    }
                    None => {
                        t.push(f64::INFINITY);
                        tri.push(-1);
                        normal.push([0.0; 3]);
                    }
                }
            }
            py.check_signals()?;
            start = end;
        }
        Ok((
            Array1::from(t).into_pyarray(py),
            Array1::from(tri).into_pyarray(py),
            points_array(normal)?.into_pyarray(py),
        ))
    }

    /// Cast a scanner grid: returns (t, triangle) as (rows, cols) arrays; inf / -1 on a miss.
    fn cast_grid<'py>(
        &self, py: Python<'py>, origin: Vec<f64>, r_world_scan: PyReadonlyArray2<f64>, el_top: f64, del: f64,
        nrows: usize, az0: f64, daz: f64, ncols: usize,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<i64>>)> {
        let origin = vec3(origin, "origin")?;
        let rot = mat3(&r_world_scan, "r_world_scan")?;
        let spec = GridSpec { el_top, del, nrows, az0, daz, ncols };
        let hits = py.detach(|| cast_grid(&self.bvh.mesh, origin, &rot, &spec)).map_err(Error)?;
        let (t, triangle) = py.detach(|| hits.into_row_major());
        let tri: Vec<i64> = triangle.into_iter().map(|k| if k == NO_HIT { -1 } else { k as i64 }).collect();
        let t = shaped((nrows, ncols), t, "grid")?;
        let tri = shaped((nrows, ncols), tri, "grid")?;
        Ok((t.into_pyarray(py), tri.into_pyarray(py)))
    }

    /// Simulate one scan: cast the grid and apply the scanner physics.
    fn simulate_scan<'py>(
        &self, py: Python<'py>, parts: PyReadonlyArray1<u8>, materials: &Bound<'py, PyAny>, origin: Vec<f64>,
        r_world_scan: PyReadonlyArray2<f64>, grid: (f64, f64, usize, f64, f64, usize), model: &Bound<'py, PyDict>,
        seed: u64, scan_id: u64,
    ) -> PyResult<SimulatedScan> {
        let origin = vec3(origin, "origin")?;
        let rot = mat3(&r_world_scan, "r_world_scan")?;
        let spec = GridSpec { el_top: grid.0, del: grid.1, nrows: grid.2, az0: grid.3, daz: grid.4, ncols: grid.5 };
        let parts = slice1(&parts, "parts", "uint8")?.to_vec();
        let materials = parse_materials(materials)?;
        let model = parse_model(model)?;
        let sim = py
            .detach(|| {
                let hits = cast_grid(&self.bvh.mesh, origin, &rot, &spec)?;
                let scene = Scene { bvh: &self.bvh, parts: &parts, materials: &materials };
                physics::simulate(&scene, &hits, &spec, origin, &rot, &model, seed, scan_id)
            })
            .map_err(Error)?;
        let n = sim.row.len();
        let flat = |v: Vec<f64>| shaped((n, 3), v, "points");
        let tri: Vec<i64> = sim.triangle.into_iter().map(|k| k as i64).collect();
        Ok(SimulatedScan {
            points: flat(sim.points)?.into_pyarray(py).unbind(),
            row: Array1::from(sim.row).into_pyarray(py).unbind(),
            col: Array1::from(sim.col).into_pyarray(py).unbind(),
            intensity: Array1::from(sim.intensity).into_pyarray(py).unbind(),
            true_point: flat(sim.true_point)?.into_pyarray(py).unbind(),
            triangle: Array1::from(tri).into_pyarray(py).unbind(),
            incidence: Array1::from(sim.incidence).into_pyarray(py).unbind(),
            true_range: Array1::from(sim.true_range).into_pyarray(py).unbind(),
            flags: Array1::from(sim.flags).into_pyarray(py).unbind(),
        })
    }
}

/// `d[key]` as a `T`; `InputError(key, …)` when missing or of the wrong type.
fn get<'py, T: FromPyObjectOwned<'py>>(d: &Bound<'py, PyDict>, key: &'static str) -> PyResult<T> {
    match d.get_item(key)? {
        Some(v) => v.extract::<T>().map_err(|e| {
            let e: PyErr = e.into();
            Error(CoreError::invalid(key, e.to_string())).into()
        }),
        None => Err(Error(CoreError::invalid(key, "missing")).into()),
    }
}

/// `d[key]` as a dict, `None` when missing or `None`.
fn opt_dict<'py>(d: &Bound<'py, PyDict>, key: &'static str) -> PyResult<Option<Bound<'py, PyDict>>> {
    match d.get_item(key)? {
        Some(v) if !v.is_none() => {
            Ok(Some(v.cast_into::<PyDict>().map_err(|_| Error(CoreError::invalid(key, "must be a dict or None")))?))
        }
        _ => Ok(None),
    }
}

/// Materials: a list of dicts {reflectance, noise_factor, specular: None | {half_angle, bias, sigma}}.
fn parse_materials(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Material>> {
    let mut out = Vec::new();
    for item in obj.try_iter()? {
        let d = item?
            .cast_into::<PyDict>()
            .map_err(|_| Error(CoreError::invalid("materials", "expected a list of dicts")))?;
        let specular = match opt_dict(&d, "specular")? {
            Some(s) => {
                Some(Specular { half_angle: get(&s, "half_angle")?, bias: get(&s, "bias")?, sigma: get(&s, "sigma")? })
            }
            None => None,
        };
        out.push(Material { reflectance: get(&d, "reflectance")?, noise_factor: get(&d, "noise_factor")?, specular });
    }
    Ok(out)
}

fn parse_model(d: &Bound<'_, PyDict>) -> PyResult<ErrorModel> {
    let beam = match opt_dict(d, "beam")? {
        Some(b) => Some(Beam {
            exit_diameter: get(&b, "exit_diameter")?,
            divergence: get(&b, "divergence")?,
            samples: get(&b, "samples")?,
            edge_threshold: get(&b, "edge_threshold")?,
            modulation_wavelength: get(&b, "modulation_wavelength")?,
        }),
        None => None,
    };
    let multipath = match opt_dict(d, "multipath")? {
        Some(m) => {
            let planes: Vec<(Vec<f64>, f64)> = get(&m, "planes")?;
            let mut p = Vec::with_capacity(planes.len());
            for (n, off) in planes {
                p.push((vec3(n, "multipath.planes")?, off));
            }
            Some(Multipath {
                planes: p,
                width: get(&m, "width")?,
                probability: get(&m, "probability")?,
                max_excess: get(&m, "max_excess")?,
                part_mask: get(&m, "part_mask")?,
            })
        }
        None => None,
    };
    Ok(ErrorModel {
        range_noise: get(d, "range_noise")?,
        noise_a: get(d, "noise_a")?,
        noise_beta: get(d, "noise_beta")?,
        quality: get(d, "quality")?,
        range_offset: get(d, "range_offset")?,
        angular_sigma: get(d, "angular_sigma")?,
        beam,
        specular: get(d, "specular")?,
        multipath,
        min_range: get(d, "min_range")?,
        max_range: get(d, "max_range")?,
        max_incidence: get(d, "max_incidence")?,
    })
}
