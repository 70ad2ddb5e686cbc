//! The simulated terrestrial laser scanner: ray casting of its whole (elevation, azimuth) grid
//! from one centre ([`grid_cast`]), the measurement physics of a phase-shift scanner applied to
//! the cast grid ([`physics`]), and counter-based random numbers so that a scan never depends on
//! the number of threads ([`rng`]).

pub mod grid_cast;
pub mod physics;
pub mod rng;
