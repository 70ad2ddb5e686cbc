//! Inspection of a cloud against the reference surface: the rigid best-fit that minimises the
//! point-to-surface RMS ([`bestfit`]).

pub mod bestfit;
