//! Typed errors of the core. Every fallible public function returns [`Result`].

use thiserror::Error;

/// All ways a computation of the core can fail on bad input or bad numerics.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// A matrix that must be symmetric positive definite is not.
    #[error(
        "matrix {index} is not symmetric positive definite (smallest eigenvalue {min_eigenvalue:.3e}); \
         pass an SPD matrix or project it first with nearest_spd"
    )]
    NotSpd { index: usize, min_eigenvalue: f64 },

    /// A matrix that must be symmetric is not (beyond a relative tolerance).
    #[error(
        "matrix {index} is not symmetric (max |A - A^T| = {asymmetry:.3e}); \
         symmetrise it with (A + A^T) / 2"
    )]
    NotSymmetric { index: usize, asymmetry: f64 },

    /// An array has the wrong shape.
    #[error("{what}: expected shape {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },

    /// NaN or infinity in an input.
    #[error(
        "{what} contains a non-finite value (NaN or inf) at index {index}; clean the data first"
    )]
    NonFinite { what: String, index: usize },

    /// A parameter outside its valid range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter { name: String, reason: String },

    /// An iterative method did not converge, or a model degenerated.
    #[error("{what} failed: {reason}")]
    Convergence { what: String, reason: String },

    /// A saved skill file is corrupt or of an incompatible version.
    #[error("skill file: {0}")]
    Format(String),

    /// A problem too large to allocate (checked before allocating).
    #[error(
        "{what}: {size} exceeds the limit of {limit}; use fewer (reference) points, e.g. a \
         coarser reference grid"
    )]
    TooLarge {
        what: String,
        size: usize,
        limit: usize,
    },

    /// A result that is not representable (infinite or NaN) although the inputs were finite.
    #[error(
        "{what}: the result is not representable in double precision (it would be inf or NaN); \
         scale the inputs down"
    )]
    Overflow { what: String },
}

/// Shorthand for `std::result::Result<T, Error>`.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn shape(
        what: impl Into<String>,
        expected: impl Into<String>,
        got: impl Into<String>,
    ) -> Self {
        Error::Shape {
            what: what.into(),
            expected: expected.into(),
            got: got.into(),
        }
    }

    pub fn param(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidParameter {
            name: name.into(),
            reason: reason.into(),
        }
    }

    pub fn convergence(what: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Convergence {
            what: what.into(),
            reason: reason.into(),
        }
    }

    pub fn non_finite(what: impl Into<String>, index: usize) -> Self {
        Error::NonFinite {
            what: what.into(),
            index,
        }
    }
}

/// Checks that a computed result is finite: an overflow is an error, never a NaN or an inf
/// returned to the caller.
pub(crate) fn check_result<'a>(
    what: &str,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<()> {
    if values.into_iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::Overflow { what: what.into() })
    }
}

/// Checks every value of `values` is finite.
pub(crate) fn check_finite<'a>(
    what: &str,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<()> {
    for (index, v) in values.into_iter().enumerate() {
        if !v.is_finite() {
            return Err(Error::NonFinite {
                what: what.to_string(),
                index,
            });
        }
    }
    Ok(())
}
