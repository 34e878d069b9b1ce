//! Reference points $\{\xi_t, \mu_t, \Sigma_t\}$: the prior's (GMR's output) and the
//! inserted start/via/end points.

use nalgebra::DMatrix;

use crate::error::{check_finite, Error, Result};

/// Reference points: inputs `[N, b]`, means `[N, n]`, covariances `N × (n×n)`.
#[derive(Debug, Clone, PartialEq)]
pub struct RefPoints {
    pub inputs: DMatrix<f64>,
    pub means: DMatrix<f64>,
    pub covariances: Vec<DMatrix<f64>>,
}

impl RefPoints {
    pub fn len(&self) -> usize {
        self.inputs.nrows()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub(super) fn empty(b: usize, n: usize) -> Self {
        Self {
            inputs: DMatrix::zeros(0, b),
            means: DMatrix::zeros(0, n),
            covariances: Vec::new(),
        }
    }

    /// Checks shapes against `(b, n)`, finiteness and symmetric PSD covariances.
    pub fn validate(&self, what: &str, b: Option<usize>, n: Option<usize>) -> Result<()> {
        let k = self.inputs.nrows();
        let (bb, nn) = (self.inputs.ncols(), self.means.ncols());
        if b.is_some_and(|b| b != bb) || n.is_some_and(|n| n != nn) || self.means.nrows() != k {
            return Err(Error::shape(
                format!("{what} inputs/means"),
                format!(
                    "inputs (k, {}) and means (k, {})",
                    b.map_or("b".into(), |v| v.to_string()),
                    n.map_or("n".into(), |v| v.to_string())
                ),
                format!(
                    "inputs {:?} and means {:?}",
                    self.inputs.shape(),
                    self.means.shape()
                ),
            ));
        }
        if self.covariances.len() != k {
            return Err(Error::shape(
                format!("{what} covariances"),
                format!("({k}, {nn}, {nn})"),
                format!("{} matrices", self.covariances.len()),
            ));
        }
        check_finite(&format!("{what} inputs"), self.inputs.iter())?;
        check_finite(&format!("{what} means"), self.means.iter())?;
        for (i, c) in self.covariances.iter().enumerate() {
            if c.shape() != (nn, nn) {
                return Err(Error::shape(
                    format!("{what} covariance {i}"),
                    format!("({nn}, {nn})"),
                    format!("{:?}", c.shape()),
                ));
            }
            crate::spd::check_symmetric(c, i)?;
            let min = crate::spd::sym_eigenvalues(c)[0];
            if min < -1e-10 * c.amax().max(1.0) {
                return Err(Error::NotSpd {
                    index: i,
                    min_eigenvalue: min,
                });
            }
        }
        Ok(())
    }
}
