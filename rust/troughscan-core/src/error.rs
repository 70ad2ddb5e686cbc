//! The one error type of the core; the binding crate maps it to Python exceptions.

use std::fmt;

/// Why a kernel refused its input or stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum CoreError {
    /// An argument is invalid; `arg` names it.
    InvalidInput { arg: &'static str, msg: String },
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
            CoreError::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for CoreError {}
