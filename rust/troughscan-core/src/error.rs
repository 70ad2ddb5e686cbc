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
        }
    }
}

impl std::error::Error for CoreError {}
