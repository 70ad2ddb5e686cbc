//! The one error type of the core; the binding crate maps each variant to its Python exception.

use std::fmt;

/// What happened when a kernel refused its input or an iterative solver stopped without a
/// trustworthy answer.
#[derive(Debug, Clone, PartialEq)]
pub enum CoreError {
    /// An argument is invalid; `arg` names it.
    InvalidInput { arg: &'static str, msg: String },
    /// An iterative solver stopped short of an answer (too few correspondences, singular normal
    /// equations).
    NotConverged(Stopped),
    /// An iterative solver ran away from its start: the pose left its bounds, or the points left
    /// the gate.
    Diverged(Stopped),
    /// The caller asked the work to stop (Ctrl-C).
    Interrupted,
    /// An allocation sized from the input would not fit in the memory available (see
    /// [`crate::memory`]): `needed` bytes for `what`, `available` when known.
    OutOfMemory { what: String, needed: u128, available: Option<u64> },
}

/// Where an iterative solver stood when it gave up.
#[derive(Debug, Clone, PartialEq)]
pub struct Stopped {
    /// Iterations run.
    pub iterations: usize,
    /// Fraction of the points with a correspondence at the last pass (0..1).
    pub fitness: f64,
    /// RMS of their residuals at the last pass (m; NaN without any).
    pub rmse: f64,
    /// Why, in a sentence.
    pub reason: String,
}

impl CoreError {
    pub fn invalid(arg: &'static str, msg: impl Into<String>) -> Self {
        CoreError::InvalidInput { arg, msg: msg.into() }
    }

    pub fn out_of_memory(what: &str, needed: u128, available: Option<u64>) -> Self {
        CoreError::OutOfMemory { what: what.to_string(), needed, available }
    }
}

/// Bytes as gigabytes with two decimals.
fn gb(bytes: u128) -> String {
    format!("{:.2} GB", bytes as f64 / 1e9)
}

impl fmt::Display for CoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CoreError::InvalidInput { arg, msg } => write!(f, "{arg}: {msg}"),
            CoreError::NotConverged(s) | CoreError::Diverged(s) => write!(
                f,
                "{} (iterations={}, fitness={:.4}, inlier_rmse={:.4} m)",
                s.reason, s.iterations, s.fitness, s.rmse
            ),
            CoreError::Interrupted => write!(f, "interrupted"),
            CoreError::OutOfMemory { what, needed, available } => match available {
                Some(a) => write!(f, "{what} needs {}, {} available", gb(*needed), gb(*a as u128)),
                None => write!(f, "{what} needs {}, more than can be allocated", gb(*needed)),
            },
        }
    }
}

impl std::error::Error for CoreError {}
