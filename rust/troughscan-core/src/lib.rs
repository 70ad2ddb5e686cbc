//! troughscan-core: the heavy kernels of troughscan, in pure Rust (no Python).
//!
//! - [`mesh`]: an indexed triangle mesh, validated.
//! - [`bvh`]: a bounding-volume hierarchy over it; nearest-hit ray casting for arbitrary rays.
//! - [`grid_cast`]: ray casting of a whole scanner grid from one centre by rasterising the mesh in
//!   the scanner's (elevation, azimuth) grid — the structure of a scan makes this far faster than
//!   one BVH walk per ray.
//! - [`scanner`]: the physics of a phase-shift terrestrial laser scanner (noise, mixed pixels,
//!   specular artifacts, multipath, dropouts) applied to the cast grid.
//! - [`kdtree`]: a static KD-tree, exact k-nearest neighbours with a distance bound.
//! - [`normals`]: PCA normals from k nearest neighbours; [`scan_grid`]: the scan's row/column
//!   grid as a neighbourhood (fast normals, the paper's mild low-pass filter).
//! - [`icp`]: point-to-point / point-to-plane ICP with robust kernels, the normal equations the
//!   multi-view refinement assembles, Kabsch/Umeyama for picked point pairs.
//! - [`topology`]: edge adjacency, open boundary and orientation consistency of a surface.
//! - [`closest`]: closest points on a mesh with feature and sign (angle-weighted pseudo-normals).
//! - [`bestfit`]: rigid best-fit of a cloud to a reference mesh (point-to-surface RMS).
//! - [`rng`]: counter-based random numbers, so results never depend on the number of threads.
//!
//! Units: metres and radians; float64 throughout.

pub mod bestfit;
pub mod bvh;
pub mod closest;
pub mod error;
pub mod geom;
pub mod grid_cast;
pub mod icp;
pub mod kdtree;
pub mod mesh;
pub mod normals;
pub mod rng;
pub mod scan_grid;
pub mod scanner;
pub mod topology;

pub use error::CoreError;
