//! The scanner simulation: the scanner's parameters as typed values built in Python with keyword
//! arguments (materials, error model, grid), the scene of a campaign (`ScanScene`: a `MeshIndex`,
//! its part labels and materials), and `simulate_scan`, which casts the grid against the scene and
//! applies the scanner physics. See `troughscan.scanner`.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use rayon::prelude::*;
use troughscan_core::mesh::raycast::RayIndex;
use troughscan_core::CoreError;

use troughscan_core::scanner::grid_cast::{cast_grid, GridSpec};
use troughscan_core::scanner::physics::{self, Beam, ErrorModel, Material, Multipath, Scene, Specular};

use crate::convert::{mat3, shaped, slice1, vec3};
use crate::errors::{guard, Error};
use crate::mesh_index::MeshIndex;

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ScanSpecular>()?;
    m.add_class::<ScanMaterial>()?;
    m.add_class::<ScanBeam>()?;
    m.add_class::<ScanMultipath>()?;
    m.add_class::<ScannerErrorModel>()?;
    m.add_class::<ScanGrid>()?;
    m.add_class::<ScanScene>()?;
    m.add_class::<SimulatedScan>()?;
    m.add_function(wrap_pyfunction!(simulate_scan, m)?)?;
    Ok(())
}

/// A keyword argument as a `T`; of the wrong type it is `InputError(name, …)`, as every other
/// refused value (pyo3's own conversion error would be a `TypeError`).
fn arg<'py, T: FromPyObjectOwned<'py>>(v: &Bound<'py, PyAny>, name: &'static str) -> PyResult<T> {
    v.extract::<T>().map_err(|e| {
        let e: PyErr = e.into();
        Error(CoreError::invalid(name, e.to_string())).into()
    })
}

/// An optional keyword argument (`None`: absent) as a `T`.
fn opt_arg<'py, T: FromPyObjectOwned<'py>>(v: Option<&Bound<'py, PyAny>>, name: &'static str) -> PyResult<Option<T>> {
    match v {
        Some(v) if !v.is_none() => arg(v, name).map(Some),
        _ => Ok(None),
    }
}

/// Near-normal specular artifacts of a material: within `half_angle` (rad) of normal incidence the
/// range gains `bias·(1 − θ/half_angle) + sigma·N(0, 1)` (m).
#[pyclass(module = "troughscan._core", frozen)]
pub struct ScanSpecular(Specular);

#[pymethods]
impl ScanSpecular {
    #[new]
    #[pyo3(signature = (*, half_angle, bias, sigma))]
    fn new(half_angle: &Bound<'_, PyAny>, bias: &Bound<'_, PyAny>, sigma: &Bound<'_, PyAny>) -> PyResult<Self> {
        guard("ScanSpecular.new", || {
            Ok(ScanSpecular(Specular {
                half_angle: arg(half_angle, "half_angle")?,
                bias: arg(bias, "bias")?,
                sigma: arg(sigma, "sigma")?,
            }))
        })
    }
}

/// How one part of the scene returns the beam: diffuse reflectance (0 returns nothing), the factor
/// on the ranging noise and optional specular artifacts.
#[pyclass(module = "troughscan._core", frozen)]
pub struct ScanMaterial(Material);

#[pymethods]
impl ScanMaterial {
    #[new]
    #[pyo3(signature = (*, reflectance, noise_factor, specular = None))]
    fn new(
        reflectance: &Bound<'_, PyAny>, noise_factor: &Bound<'_, PyAny>, specular: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        guard("ScanMaterial.new", || {
            Ok(ScanMaterial(Material {
                reflectance: arg(reflectance, "reflectance")?,
                noise_factor: arg(noise_factor, "noise_factor")?,
                specular: opt_arg::<PyRef<'_, ScanSpecular>>(specular, "specular")?.map(|s| s.0),
            }))
        })
    }
}

/// Most sub-beams a mixed pixel is sampled with (each is one more ray cast per edge pixel).
const MAX_BEAM_SAMPLES: usize = 4096;

/// The beam footprint and the mixed pixels it makes at depth edges (m, rad).
#[pyclass(module = "troughscan._core", frozen)]
pub struct ScanBeam(Beam);

#[pymethods]
impl ScanBeam {
    #[new]
    #[pyo3(signature = (*, exit_diameter, divergence, samples, edge_threshold, modulation_wavelength))]
    fn new(
        exit_diameter: &Bound<'_, PyAny>, divergence: &Bound<'_, PyAny>, samples: &Bound<'_, PyAny>,
        edge_threshold: &Bound<'_, PyAny>, modulation_wavelength: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        guard("ScanBeam.new", || {
            let samples: usize = arg(samples, "samples")?;
            if !(1..=MAX_BEAM_SAMPLES).contains(&samples) {
                return Err(Error(CoreError::invalid(
                    "samples",
                    format!("must be between 1 and {MAX_BEAM_SAMPLES} sub-beams, got {samples}"),
                ))
                .into());
            }
            Ok(ScanBeam(Beam {
                exit_diameter: arg(exit_diameter, "exit_diameter")?,
                divergence: arg(divergence, "divergence")?,
                samples,
                edge_threshold: arg(edge_threshold, "edge_threshold")?,
                modulation_wavelength: arg(modulation_wavelength, "modulation_wavelength")?,
            }))
        })
    }
}

/// Multipath at rib/shell corners: corner planes `(unit normal, offset)` (world frame), the band
/// `width` (m), the `probability` at the corner, the `max_excess` range (m) and the affected parts
/// (bit `p` of `part_mask` for part `p`).
#[pyclass(module = "troughscan._core", frozen)]
pub struct ScanMultipath(Multipath);

#[pymethods]
impl ScanMultipath {
    #[new]
    #[pyo3(signature = (*, planes, width, probability, max_excess, part_mask))]
    fn new(
        planes: &Bound<'_, PyAny>, width: &Bound<'_, PyAny>, probability: &Bound<'_, PyAny>,
        max_excess: &Bound<'_, PyAny>, part_mask: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        guard("ScanMultipath.new", || {
            let planes: Vec<(Vec<f64>, f64)> = arg(planes, "planes")?;
            let (width, probability) = (arg(width, "width")?, arg(probability, "probability")?);
            let (max_excess, part_mask) = (arg(max_excess, "max_excess")?, arg(part_mask, "part_mask")?);
            let mut p = Vec::with_capacity(planes.len());
            for (n, off) in planes {
                p.push((vec3(n, "planes")?, off));
            }
            Ok(ScanMultipath(Multipath { planes: p, width, probability, max_excess, part_mask }))
        })
    }
}

/// The error model of one scan (see `troughscan.scanner.ErrorModel`, whose `to_core` builds it).
#[pyclass(module = "troughscan._core", frozen)]
pub struct ScannerErrorModel(ErrorModel);

#[pymethods]
impl ScannerErrorModel {
    #[new]
    #[pyo3(signature = (
        *, range_noise, noise_a, noise_beta, quality, range_offset, angular_sigma, beam = None, specular,
        multipath = None, min_range, max_range, max_incidence
    ))]
    fn new(
        range_noise: &Bound<'_, PyAny>, noise_a: &Bound<'_, PyAny>, noise_beta: &Bound<'_, PyAny>,
        quality: &Bound<'_, PyAny>, range_offset: &Bound<'_, PyAny>, angular_sigma: &Bound<'_, PyAny>,
        beam: Option<&Bound<'_, PyAny>>, specular: &Bound<'_, PyAny>, multipath: Option<&Bound<'_, PyAny>>,
        min_range: &Bound<'_, PyAny>, max_range: &Bound<'_, PyAny>, max_incidence: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        guard("ScannerErrorModel.new", || {
            Ok(ScannerErrorModel(ErrorModel {
                range_noise: arg(range_noise, "range_noise")?,
                noise_a: arg(noise_a, "noise_a")?,
                noise_beta: arg(noise_beta, "noise_beta")?,
                quality: arg(quality, "quality")?,
                range_offset: arg(range_offset, "range_offset")?,
                angular_sigma: arg(angular_sigma, "angular_sigma")?,
                beam: opt_arg::<PyRef<'_, ScanBeam>>(beam, "beam")?.map(|b| b.0),
                specular: arg(specular, "specular")?,
                multipath: opt_arg::<PyRef<'_, ScanMultipath>>(multipath, "multipath")?.map(|m| m.0.clone()),
                min_range: arg(min_range, "min_range")?,
                max_range: arg(max_range, "max_range")?,
                max_incidence: arg(max_incidence, "max_incidence")?,
            }))
        })
    }
}

/// A scanner grid: row `i` looks at elevation `el_top − i·el_step`, column `j` at azimuth
/// `az0 + j·az_step` (rad).
#[pyclass(module = "troughscan._core", frozen)]
pub struct ScanGrid(GridSpec);

#[pymethods]
impl ScanGrid {
    #[new]
    #[pyo3(signature = (*, el_top, el_step, nrows, az0, az_step, ncols))]
    fn new(
        el_top: &Bound<'_, PyAny>, el_step: &Bound<'_, PyAny>, nrows: &Bound<'_, PyAny>, az0: &Bound<'_, PyAny>,
        az_step: &Bound<'_, PyAny>, ncols: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        guard("ScanGrid.new", || {
            Ok(ScanGrid(GridSpec {
                el_top: arg(el_top, "el_top")?,
                del: arg(el_step, "el_step")?,
                nrows: arg(nrows, "nrows")?,
                az0: arg(az0, "az0")?,
                daz: arg(az_step, "az_step")?,
                ncols: arg(ncols, "ncols")?,
            }))
        })
    }
}

/// The scene of a campaign's scans: a `MeshIndex` (mesh frame), the part label of each triangle
/// (`parts`, indexing `materials`) and the 4-wide ray index the mixed pixels' sub-beams are cast
/// through, made once here for every scan (`simulate_scan`).
#[pyclass(module = "troughscan._core", frozen)]
pub struct ScanScene {
    index: Py<MeshIndex>,
    parts: Vec<u8>,
    materials: Vec<Material>,
    rays: RayIndex,
}

#[pymethods]
impl ScanScene {
    #[new]
    #[pyo3(signature = (mesh_index, parts, materials))]
    fn new(
        py: Python<'_>, mesh_index: Bound<'_, MeshIndex>, parts: PyReadonlyArray1<u8>,
        materials: Vec<PyRef<'_, ScanMaterial>>,
    ) -> PyResult<Self> {
        guard("ScanScene.new", || {
            let parts = slice1(&parts, "parts", "uint8")?.to_vec();
            let materials: Vec<Material> = materials.iter().map(|m| m.0.clone()).collect();
            let bvh = &mesh_index.get().bvh;
            physics::check_scene(bvh, &parts, &materials).map_err(Error)?;
            let rays = py.detach(|| RayIndex::new(bvh)).map_err(Error)?;
            Ok(ScanScene { index: mesh_index.unbind(), parts, materials, rays })
        })
    }
}

/// One simulated scan (see `simulate_scan`): the measured points (scanner frame) on their grid
/// cells, and the truth behind each (None when not asked for).
#[pyclass(module = "troughscan._core", frozen, get_all)]
pub struct SimulatedScan {
    points: Py<PyArray2<f64>>,
    row: Py<PyArray1<i32>>,
    col: Py<PyArray1<i32>>,
    intensity: Py<PyArray1<f32>>,
    true_point: Option<Py<PyArray2<f64>>>,
    triangle: Option<Py<PyArray1<i64>>>,
    incidence: Option<Py<PyArray1<f64>>>,
    true_range: Option<Py<PyArray1<f64>>>,
    flags: Option<Py<PyArray1<u8>>>,
}

/// Simulate one scan of `scene`: cast the grid from `origin` (mesh frame) with the scanner's
/// rotation `R_world_scan` and apply the scanner physics; the truth of each point too when `truth`.
/// The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (scene, origin, R_world_scan, grid, model, seed, scan_id, truth=true))]
// (the scan's inputs, each its own argument, as the Python signature shows them)
#[allow(clippy::too_many_arguments)]
fn simulate_scan<'py>(
    py: Python<'py>, scene: PyRef<'py, ScanScene>, origin: Vec<f64>, R_world_scan: PyReadonlyArray2<f64>,
    grid: PyRef<'py, ScanGrid>, model: PyRef<'py, ScannerErrorModel>, seed: u64, scan_id: u64, truth: bool,
) -> PyResult<SimulatedScan> {
    guard("simulate_scan", || {
        let origin = vec3(origin, "origin")?;
        let rot = mat3(&R_world_scan, "R_world_scan")?;
        let spec = &grid.0;
        let model = &model.0;
        let scene: &ScanScene = &scene;
        let bvh = &scene.index.get().bvh;
        let (sim, tri) = py
            .detach(|| {
                let hits = cast_grid(&bvh.mesh, origin, &rot, spec)?;
                let physics_scene = Scene { bvh, rays: &scene.rays, parts: &scene.parts, materials: &scene.materials };
                let mut sim =
                    physics::simulate(&physics_scene, &hits, spec, origin, &rot, model, seed, scan_id, truth)?;
                drop(hits);
                // (numpy indexes with int64)
                let tri: Vec<i64> = sim.triangle.par_iter().map(|&k| k as i64).collect();
                sim.triangle = Vec::new();
                Ok::<_, CoreError>((sim, tri))
            })
            .map_err(Error)?;
        let n = sim.row.len();
        let flat = |v: Vec<f64>| shaped((n, 3), v, "points");
        let (true_point, triangle, incidence, true_range, flags) = if truth {
            (
                Some(flat(sim.true_point)?.into_pyarray(py).unbind()),
                Some(Array1::from(tri).into_pyarray(py).unbind()),
                Some(Array1::from(sim.incidence).into_pyarray(py).unbind()),
                Some(Array1::from(sim.true_range).into_pyarray(py).unbind()),
                Some(Array1::from(sim.flags).into_pyarray(py).unbind()),
            )
        } else {
            (None, None, None, None, None)
        };
        Ok(SimulatedScan {
            points: flat(sim.points)?.into_pyarray(py).unbind(),
            row: Array1::from(sim.row).into_pyarray(py).unbind(),
            col: Array1::from(sim.col).into_pyarray(py).unbind(),
            intensity: Array1::from(sim.intensity).into_pyarray(py).unbind(),
            true_point,
            triangle,
            incidence,
            true_range,
            flags,
        })
    })
}
