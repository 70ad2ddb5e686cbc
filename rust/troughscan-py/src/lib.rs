//! The thin pyo3 layer: numpy in, numpy out, core errors mapped to Python exceptions, the GIL
//! released around every parallel kernel. No algorithm lives here: one module per kernel family,
//! the conversions in [`convert`], the error mapping in [`errors`].

// A binding's arguments, their names and its returned tuples are its Python signature
// (`T_target_source` is a frame name, not a Rust constant).
#![allow(clippy::too_many_arguments, clippy::type_complexity, non_snake_case)]

use pyo3::prelude::*;

mod compare;
mod convert;
mod errors;
mod focus;
mod inspection;
mod mesh_index;
mod optics;
mod registration;
mod scanner;
mod surface;
mod transforms;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::import(m.py())?;
    m.add_class::<mesh_index::MeshIndex>()?;
    scanner::register(m)?;
    registration::register(m)?;
    inspection::register(m)?;
    focus::register(m)?;
    optics::register(m)?;
    transforms::register(m)?;
    surface::register(m)?;
    compare::register(m)?;
    m.add_function(wrap_pyfunction!(errors::_panic_check, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
