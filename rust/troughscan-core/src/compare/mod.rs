//! Comparing two campaigns (issue 16; Python: `troughscan.compare`): the per-core-point cylinder
//! statistics of M3C2 along given (design) normals over clouds of millions of points.
//!
//! - [`cylinders`]: one `(y, z)` binning of a cloud, then per core point the points of its
//!   cylinder and the count, mean, median, standard deviation and IQR of their distances along
//!   the normal.

pub mod cylinders;
