//! KMP hyperparameters: the kernel's variance and scale, where inserted points go, and the
//! validated builder [`KmpParams`].

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The kernel variance $\sigma_f^2$.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum KernelVariance {
    /// A fixed value (the paper uses 1).
    Fixed(f64),
    /// The mean squared reference output, floored at 1e-12: keeps $\sigma_f^2$ on the scale of
    /// the data so that $\lambda\Sigma$ does not dominate and shrink the mean towards 0.
    MeanSquaredOutput,
}

/// The kernel precision $r$ of $\exp(-r\|\Delta\xi\|^2)$.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum KernelScale {
    /// A fixed value.
    Fixed(f64),
    /// $r = 1/(2\ell^2)$ with length scale $\ell = 5\times$ the mean distance between
    /// consecutive reference inputs.
    FromSpacing,
}

/// Where inserted points go. Serialised as in the API (`"append"`, `"replace_nearest"`);
/// the Rust names of format-1 files still load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum InsertMode {
    /// Append to the reference (eq. 15); block-extends the factor.
    #[serde(rename = "append", alias = "Append")]
    Append,
    /// Replace the reference point whose input is nearest (refactors the system).
    #[serde(rename = "replace_nearest", alias = "ReplaceNearest")]
    ReplaceNearest,
}

impl InsertMode {
    /// Parses `"append"` or `"replace_nearest"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "append" => Ok(Self::Append),
            "replace_nearest" => Ok(Self::ReplaceNearest),
            other => Err(Error::param(
                "insert_mode",
                format!("unknown mode {other:?}; use \"append\" or \"replace_nearest\""),
            )),
        }
    }
    /// The API spelling.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Append => "append",
            Self::ReplaceNearest => "replace_nearest",
        }
    }
}

/// Validated KMP hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KmpParams {
    pub sigma_f2: KernelVariance,
    pub r: KernelScale,
    pub lambda: f64,
    pub lambda_c: f64,
    pub insert_mode: InsertMode,
}

impl Default for KmpParams {
    fn default() -> Self {
        Self::new()
    }
}

impl KmpParams {
    /// Safe defaults: data-scaled $\sigma_f^2$, spacing-scaled $r$, $\lambda = \lambda_c = 1$, append.
    pub fn new() -> Self {
        Self {
            sigma_f2: KernelVariance::MeanSquaredOutput,
            r: KernelScale::FromSpacing,
            lambda: 1.0,
            lambda_c: 1.0,
            insert_mode: InsertMode::Append,
        }
    }
    /// The paper's settings: $\sigma_f^2 = 1$, the given $r$, $\lambda = 1$.
    pub fn paper(r: f64) -> Self {
        Self::new()
            .sigma_f2(KernelVariance::Fixed(1.0))
            .r(KernelScale::Fixed(r))
    }
    pub fn sigma_f2(mut self, v: KernelVariance) -> Self {
        self.sigma_f2 = v;
        self
    }
    pub fn r(mut self, v: KernelScale) -> Self {
        self.r = v;
        self
    }
    pub fn lambda(mut self, v: f64) -> Self {
        self.lambda = v;
        self
    }
    pub fn lambda_c(mut self, v: f64) -> Self {
        self.lambda_c = v;
        self
    }
    pub fn insert_mode(mut self, v: InsertMode) -> Self {
        self.insert_mode = v;
        self
    }

    pub fn validate(&self) -> Result<()> {
        // Normal, not subnormal: N/λc and λΣ must stay representable.
        let positive = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() && v.is_normal() {
                Ok(())
            } else {
                Err(Error::param(
                    name,
                    format!("must be a positive, finite, normal number, got {v}"),
                ))
            }
        };
        if let KernelVariance::Fixed(v) = self.sigma_f2 {
            positive("sigma_f2", v)?;
        }
        if let KernelScale::Fixed(v) = self.r {
            positive("r", v)?;
        }
        positive("lambda", self.lambda)?;
        positive("lambda_c", self.lambda_c)
    }
}

/// The largest dense KMP system (rows = outputs × points, prior and inserted) that is
/// allocated: its 32768² doubles take 8 GiB. Larger problems are a [`Error::TooLarge`]
/// before any allocation, not an abort of the process.
pub const MAX_SYSTEM_ROWS: usize = 32_768;

pub(super) fn check_system_size(points: usize, n: usize) -> Result<()> {
    let rows = points.saturating_mul(n);
    if rows > MAX_SYSTEM_ROWS {
        return Err(Error::TooLarge {
            what: format!("a KMP system of {points} points with {n} outputs"),
            size: rows,
            limit: MAX_SYSTEM_ROWS,
        });
    }
    Ok(())
}
