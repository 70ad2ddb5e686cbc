//! The ray tracer of the optics stage: a deviation grid prepared once as `TraceSurface` (its
//! interpolant and ray intersection exposed for the tests that compare them with Python's), and
//! `trace_intercept`, which traces sun rays over it to a receiver tube. See `troughscan.optics`.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use troughscan_core::optics::receiver::Receiver;
use troughscan_core::optics::sun::Sunshape;
use troughscan_core::optics::surface::{DeviationSurface, Intersection};
use troughscan_core::optics::{chunk_count, trace, validate, Tally, TraceSpec};
use troughscan_core::CoreError;

use crate::convert::{points_array, rows3, shaped, slice1, vec3};
use crate::errors::{guard, Error};

/// Chunks traced between two checks for Ctrl-C (4 M rays).
const CHUNKS_PER_CHECK: u64 = 64;

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<TraceSurface>()?;
    m.add_function(wrap_pyfunction!(trace_intercept, m)?)?;
    Ok(())
}

/// A `DeviationGrid` prepared for the tracer: node axes `y` (ny,), `z` (nz,), the fields
/// `(ny, nz)` (d, ∂d/∂y, ∂d/∂z and the cross derivative as `DeviationGrid.cross_derivative`).
#[pyclass(module = "troughscan._core", frozen)]
pub struct TraceSurface(DeviationSurface);

#[pymethods]
impl TraceSurface {
    #[new]
    #[pyo3(signature = (y, z, focal_length, deviation, slope_y, slope_z, cross))]
    fn new(
        y: PyReadonlyArray1<f64>, z: PyReadonlyArray1<f64>, focal_length: f64, deviation: PyReadonlyArray2<f64>,
        slope_y: PyReadonlyArray2<f64>, slope_z: PyReadonlyArray2<f64>, cross: PyReadonlyArray2<f64>,
    ) -> PyResult<Self> {
        guard("TraceSurface.new", || {
            let y = slice1(&y, "y", "float64")?;
            let z = slice1(&z, "z", "float64")?;
            let field = |a: &PyReadonlyArray2<f64>, name: &'static str| -> Result<Vec<f64>, Error> {
                if a.as_array().shape() != [y.len(), z.len()] {
                    return Err(CoreError::invalid(name, format!("expected shape ({}, {})", y.len(), z.len())).into());
                }
                Ok(a.as_array().iter().copied().collect())
            };
            let s = DeviationSurface::new(
                y,
                z,
                focal_length,
                &field(&deviation, "deviation")?,
                &field(&slope_y, "slope_y")?,
                &field(&slope_z, "slope_z")?,
                &field(&cross, "cross")?,
            )
            .map_err(Error)?;
            Ok(TraceSurface(s))
        })
    }

    /// `(d, ∂d/∂y, ∂d/∂z)` of the tracer's interpolant at the points `(y, z)` (m).
    fn evaluate<'py>(
        &self, py: Python<'py>, y: PyReadonlyArray1<f64>, z: PyReadonlyArray1<f64>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        guard("TraceSurface.evaluate", || {
            let y = slice1(&y, "y", "float64")?;
            let z = slice1(&z, "z", "float64")?;
            if y.len() != z.len() {
                return Err(Error(CoreError::invalid("z", "length differs from y")).into());
            }
            let (mut d, mut dy, mut dz) = (Vec::with_capacity(y.len()), Vec::with_capacity(y.len()), vec![]);
            for (&a, &b) in y.iter().zip(z) {
                let v = self.0.evaluate(a, b);
                d.push(v.0);
                dy.push(v.1);
                dz.push(v.2);
            }
            Ok((Array1::from(d).into_pyarray(py), Array1::from(dy).into_pyarray(py), Array1::from(dz).into_pyarray(py)))
        })
    }

    /// Intersect rays `origins + t·directions` (N, 3; directions toward the sun, normalised here)
    /// with the surface: `(points (N, 3), normals (N, 3), foot (N, 2) = (y, z), status (N,))`,
    /// status 0 hit, 1 off the mirror (NaN rows), 2 unconverged (NaN rows).
    fn intersect<'py>(
        &self, py: Python<'py>, origins: PyReadonlyArray2<f64>, directions: PyReadonlyArray2<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        guard("TraceSurface.intersect", || {
            let o = rows3(&origins, "origins")?;
            let d = rows3(&directions, "directions")?;
            if o.len() != d.len() {
                return Err(Error(CoreError::invalid("directions", "length differs from origins")).into());
            }
            let nan = [f64::NAN; 3];
            let (mut p, mut n, mut foot, mut status) = (vec![], vec![], vec![], vec![]);
            for (a, b) in o.iter().zip(d.iter()) {
                let u = troughscan_core::geom::normalize(*b);
                match self.0.intersect(*a, u) {
                    Intersection::Hit(h) => {
                        p.push(h.point);
                        n.push(h.normal);
                        foot.extend([h.y, h.z]);
                        status.push(0u8);
                    }
                    other => {
                        p.push(nan);
                        n.push(nan);
                        foot.extend([f64::NAN, f64::NAN]);
                        status.push(if matches!(other, Intersection::OffMirror) { 1 } else { 2 });
                    }
                }
            }
            let out = PyDict::new(py);
            let k = status.len();
            out.set_item("points", points_array(p)?.into_pyarray(py))?;
            out.set_item("normals", points_array(n)?.into_pyarray(py))?;
            out.set_item("foot", shaped((k, 2), foot, "foot")?.into_pyarray(py))?;
            out.set_item("status", Array1::from(status).into_pyarray(py))?;
            Ok(out)
        })
    }
}

/// A sunshape by name: "pillbox" (half-angle, rad), "gaussian" (σ per axis, rad), "table" (a radial
/// radiance profile `(angles rad, radiance)`, e.g. Buie's from `troughscan.optics.sun.buie_table`).
fn sunshape(name: &str, parameter: f64, table: Option<(Vec<f64>, Vec<f64>)>) -> Result<Sunshape, Error> {
    Ok(match (name, table) {
        ("pillbox", None) => Sunshape::pillbox(parameter)?,
        ("gaussian", None) => Sunshape::gaussian(parameter)?,
        ("table", Some((theta, radiance))) => Sunshape::tabulated(&theta, &radiance)?,
        ("table", None) => return Err(CoreError::invalid("sun", "a table sunshape needs sunshape_table").into()),
        (_, Some(_)) => return Err(CoreError::invalid("sun", "sunshape_table is only for the table sunshape").into()),
        _ => return Err(CoreError::invalid("sun", format!("unknown sunshape {name:?}")).into()),
    })
}

/// Trace `rays` sun rays (seed `seed`) over `surface` to the receiver tube and return the tallies
/// as a dict: counts (`drawn`, `on_mirror`, `blocked`, `hits`, `misses`, `end_losses`,
/// `unconverged`) and arrays (`strip_rays`, `strip_hits`, `band_rays`, `band_hits`, `flux`
/// (angle bins × axial bins)). The GIL is released while it runs; Ctrl-C is checked every 4 M rays.
#[pyfunction]
#[pyo3(signature = (surface, *, sun_vector, sunshape_name, sunshape_parameter, sunshape_table, slope_error, specularity_error, receiver_point,
    receiver_axis, receiver_radius, receiver_range, shading_radius, rays, seed, strips, bands,
    flux_angle_bins, flux_axial_bins))]
fn trace_intercept<'py>(
    py: Python<'py>, surface: PyRef<'py, TraceSurface>, sun_vector: Vec<f64>, sunshape_name: &str,
    sunshape_parameter: f64, sunshape_table: Option<(Vec<f64>, Vec<f64>)>, slope_error: f64, specularity_error: f64,
    receiver_point: Vec<f64>, receiver_axis: Vec<f64>, receiver_radius: f64, receiver_range: (f64, f64),
    shading_radius: Option<f64>, rays: u64, seed: u64, strips: usize, bands: usize, flux_angle_bins: usize,
    flux_axial_bins: usize,
) -> PyResult<Bound<'py, PyDict>> {
    guard("trace_intercept", || {
        let receiver = Receiver::new(
            vec3(receiver_point, "receiver_axis")?,
            vec3(receiver_axis, "receiver_axis")?,
            receiver_radius,
            receiver_range.0,
            receiver_range.1,
        )
        .map_err(Error)?;
        let spec = TraceSpec {
            sun: vec3(sun_vector, "sun")?,
            sunshape: sunshape(sunshape_name, sunshape_parameter, sunshape_table)?,
            slope_error,
            specularity_error,
            receiver,
            shading_radius,
            rays,
            seed,
            strips,
            bands,
            flux_angle_bins,
            flux_axial_bins,
        };
        validate(&spec).map_err(Error)?;
        let chunks = chunk_count(rays);
        let surf: &DeviationSurface = &surface.0;
        let mut total: Option<Tally> = None;
        let mut start = 0;
        while start < chunks {
            let end = (start + CHUNKS_PER_CHECK).min(chunks);
            let part = py.detach(|| trace(surf, &spec, start..end)).map_err(Error)?;
            match total.as_mut() {
                Some(t) => t.add(&part),
                None => total = Some(part),
            }
            py.check_signals()?;
            start = end;
        }
        let t = total.ok_or_else(|| Error(CoreError::invalid("rays", "must be at least 1")))?;
        let out = PyDict::new(py);
        for (k, v) in [
            ("drawn", t.drawn),
            ("on_mirror", t.on_mirror),
            ("blocked", t.blocked),
            ("hits", t.hits),
            ("misses", t.misses),
            ("end_losses", t.end_losses),
            ("unconverged", t.unconverged),
        ] {
            out.set_item(k, v)?;
        }
        for (k, v) in [
            ("strip_rays", t.strip_rays),
            ("strip_hits", t.strip_hits),
            ("band_rays", t.band_rays),
            ("band_hits", t.band_hits),
        ] {
            out.set_item(k, Array1::from(v).into_pyarray(py))?;
        }
        out.set_item("flux", shaped((flux_angle_bins, flux_axial_bins), t.flux, "flux")?.into_pyarray(py))?;
        Ok(out)
    })
}
