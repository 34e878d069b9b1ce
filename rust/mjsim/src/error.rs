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

    /// An input array has the wrong length.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },

    /// NaN or infinity in an input.
    #[error("{what} contains a non-finite value at step {step}")]
    NonFinite { what: String, step: usize },

    /// A parameter outside its valid range.
    #[error("invalid parameter `{name}`: {reason}")]
    Parameter { name: String, reason: String },

    /// MuJoCo reported an error inside a native call (its default handler would have exited
    /// the process); the data is left as MuJoCo left it: reset it before reusing it.
    #[error("MuJoCo error: {0}; reset the simulation (mj_resetData) before using it again")]
    Simulation(String),

    /// An iteration (the IK) left the finite numbers or did not converge.
    #[error("{what} did not converge: {reason}")]
    Convergence { what: String, reason: String },

    /// Another thread is running a native call on the same `mjData`.
    #[error(
        "this MjData is being stepped by another thread; an environment or simulation is not \
         thread-safe: give each thread its own"
    )]
    InUse,
}

/// Shorthand for `std::result::Result<T, SimError>`.
pub type Result<T> = std::result::Result<T, SimError>;
