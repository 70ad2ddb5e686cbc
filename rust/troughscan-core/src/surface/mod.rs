//! The surface model's kernels (issue 13; Python: `troughscan.surface`): the reduction of a cloud
//! to binned sufficient statistics of the normal deviation, and the dense algebra of the
//! reduced-rank (Hilbert-space) Gaussian process fitted to them, in faer.
//!
//! - [`bins`]: surface coordinates `(y_s, z, h)` of each point on the design parabola `x = y²/(4f)`
//!   (the Newton foot point of `Collector.surface_coordinates`), the reflective deviation
//!   `d = h + rear_offset`, and per cell of a regular `(y, z)` grid the robust (median/MAD)
//!   in-cell rejection and the count, mean and sum of squared deviations of the kept points.
//! - [`hsgp`]: the Gram matrix `Σ_c w_c φ(c) φ(c)ᵀ` of a separable (Kronecker) basis over the
//!   cells, assembled by matrix products; the exact log marginal likelihood of the weights' model
//!   with its gradient with respect to the prior variances and the noise variance; the posterior
//!   (Cholesky factor and mean); the variance of separable linear functionals on a grid.
//!
//! Units: metres; the basis values are whatever the caller's basis is (the Python side builds it).

pub mod bins;
pub mod hsgp;

/// The dense linear algebra crate of these kernels, for their callers' matrices.
pub use faer;
