//! The one error type of the core; the binding crate maps each variant to its Python exception.

use std::fmt;

/// What happened when a kernel refused its input or an iterative solver stopped without a
/// trustworthy answer.
#[derive(Debug, Clone, PartialEq)]
pub enum CoreError {
    /// An argument is invalid; `arg` names it.
    InvalidInput { arg: &'static str, msg: String },
    /// An iterative solver stopped short of an answer (too few correspondences, singular normal
    /// equations): `iterations` run, `fitness` (fraction of the points with a correspondence, 0..1)
    /// and `rmse` (RMS of their residuals, m) of the last pass, and why.
    NotConverged {
        iterations: usize,
        fitness: f64,
        rmse: f64,
        reason: String,
    },
    /// An iterative solver ran away from its start: the pose left its bounds, or the points left
    /// the gate. Diagnostics as for [`CoreError::NotConverged`].
    Diverged {
        iterations: usize,
        fitness: f64,
        rmse: f64,
        reason: String,
    },
    /// The caller asked the work to stop (Ctrl-C).
    Interrupted,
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
            CoreError::NotConverged {
                iterations,
                fitness,
                rmse,
                reason,
            }
            | CoreError::Diverged {
                iterations,
                fitness,
                rmse,
                reason,
            } => {
                write!(
                    f,
                    "{reason} (iterations={iterations}, fitness={fitness:.4}, inlier_rmse={rmse:.4} m)"
                )
            }
            CoreError::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for CoreError {}
