//! troughscan-core: the heavy kernels of troughscan, in pure Rust (no Python). One folder per
//! stage of the pipeline, and the geometry they share:
//!
//! - [`geom`]: 3-vectors and matrices, the one rigid transform ([`geom::Rigid`]), the Morton
//!   order, the 6×6 least-squares accumulator of the Gauss–Newton solvers, Kabsch/Umeyama for
//!   picked point pairs, the watertight ray–triangle test.
//! - [`mesh`]: an indexed triangle mesh, validated; its bounding-volume hierarchy (nearest-hit ray
//!   casting for arbitrary rays), topology (edge adjacency, open boundary, orientation) and closest
//!   points with feature and sign (angle-weighted pseudo-normals).
//! - [`scanner`]: ray casting of a whole scanner grid from one centre by rasterising the mesh in
//!   the scanner's (elevation, azimuth) grid (far faster than one BVH walk per ray); the physics
//!   of a phase-shift terrestrial laser scanner (noise, mixed pixels, specular artifacts,
//!   multipath, dropouts); counter-based random numbers, so results never depend on the number of
//!   threads.
//! - [`registration`]: a static KD-tree (exact k-nearest neighbours with a distance bound), PCA
//!   normals, the scan's row/column grid as a neighbourhood (fast normals, the paper's mild
//!   low-pass filter), the registration target with projective association on its grid, and
//!   point-to-point / point-to-plane ICP with robust kernels and the normal equations the
//!   multi-view refinement assembles.
//! - [`inspection`]: rigid best-fit of a cloud to a reference mesh (point-to-surface RMS).
//! - [`focus`]: the one pass over the cloud of the strip focus's alignment budget.
//! - [`optics`]: the Monte-Carlo ray tracer of sun rays on a measured reflector to the receiver
//!   tube (intercept factor).
//! - [`error`]: the one error type, [`CoreError`]; [`memory`]: allocations sized from user input,
//!   checked against the memory available instead of aborting.
//!
//! Units: metres and radians; float64 throughout.

// A unit test panics on a broken fixture: that is its failure report.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod compare;
pub mod error;
pub mod focus;
pub mod geom;
pub mod inspection;
pub mod memory;
pub mod mesh;
pub mod optics;
pub mod registration;
pub mod scanner;
pub mod surface;

pub use error::{CoreError, Stopped};
