//! Typed errors of the native runner.

use thiserror::Error;

/// Every way the native runner refuses to run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// `libmujoco` could not be opened or lacks a symbol.
    #[error("cannot load MuJoCo from {path}: {reason}; install the pinned wheel (pip install mujoco==4.0.1)")]
    Library { path: String, reason: String },

    /// The loaded library is not the version whose headers the bindings came from.
    #[error(
        "MuJoCo version mismatch: the native runner was generated from the headers of {expected}, \
         the loaded library is {found}; install mujoco=={expected} (or regenerate \
         rust/mjsim/src/bindings.rs with scripts/gen_mujoco_bindings.sh)"
    )]
    Version { expected: String, found: String },

    /// The model lacks something the push-button runner needs.
    #[error("model is not a push-button scene: {0}")]
    Model(String),

    /// Bad input, in the core's vocabulary (shape, non-finite, parameter, convergence):
    /// one set of error kinds, and of Python exceptions, for the whole package.
    #[error(transparent)]
    Input(#[from] spdkmp::Error),

    /// MuJoCo reported an error inside a native call (its default handler would have exited
    /// the process); the data is left as MuJoCo left it: reset it before reusing it.
    #[error("MuJoCo error: {0}; reset the simulation (mj_resetData) before using it again")]
    Simulation(String),

    /// Another thread is running a native call on the same `mjData`.
    #[error(
        "this MjData is being stepped by another thread; an environment or simulation is not \
         thread-safe: give each thread its own"
    )]
    InUse,
}

impl SimError {
    pub fn shape(
        what: impl Into<String>,
        expected: impl Into<String>,
        got: impl Into<String>,
    ) -> Self {
        spdkmp::Error::shape(what, expected, got).into()
    }
    /// NaN or infinity in row `step` (a control step) of `what`.
    pub fn non_finite(what: &str, step: usize) -> Self {
        spdkmp::Error::non_finite(format!("{what} (index = control step)"), step).into()
    }
    pub fn parameter(name: impl Into<String>, reason: impl Into<String>) -> Self {
        spdkmp::Error::param(name, reason).into()
    }
    pub fn convergence(what: impl Into<String>, reason: impl Into<String>) -> Self {
        spdkmp::Error::convergence(what, reason).into()
    }
}

/// Shorthand for `std::result::Result<T, SimError>`.
pub type Result<T> = std::result::Result<T, SimError>;
