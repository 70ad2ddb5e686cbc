//! Registration of scans: a static KD-tree ([`kdtree`]), PCA normals ([`normals`]), the scan's
//! row/column grid as a neighbourhood ([`scan_grid`]) and its fitted directions ([`grid_angles`]), the registration target ([`target`]) with
//! projective association on a target scan's grid ([`grid_index`]), the quadric-patch planes of its
//! final pass ([`quadric`]), and ICP ([`icp`]).

pub mod grid_angles;
pub mod grid_index;
pub mod icp;
pub mod kdtree;
pub mod normals;
pub mod quadric;
pub mod scan_grid;
pub mod target;
