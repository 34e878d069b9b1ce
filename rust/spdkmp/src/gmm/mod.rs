//! Gaussian mixture models with full covariances, fitted by expectation–maximisation
//! (paper, eq. 6).
//!
//! E-step: $\log r_{ig} = \log\pi_g + \log\mathcal N(x_i\mid\mu_g,\Sigma_g) - \log\sum_j(\cdot)$
//! with log-sum-exp. M-step: $N_g = \sum_i r_{ig}$, $\pi_g = N_g/N$,
//! $\mu_g = \frac1{N_g}\sum_i r_{ig}x_i$,
//! $\Sigma_g = \frac1{N_g}\sum_i r_{ig}(x_i-\mu_g)(x_i-\mu_g)^\top + \epsilon I$.
//! The iteration scheme (and so the fitted parameters, given the same start) follows
//! scikit-learn's `GaussianMixture`: the log-likelihood recorded for an iteration is the mean
//! per-sample log-likelihood of the parameters entering it.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, Error, Result};

mod em;
mod init;
#[cfg(test)]
mod tests;

use em::{e_step, em, factor_components, m_step};
use init::{equal_bins_responsibilities, kmeans_responsibilities};

/// A Gaussian mixture: weights $\pi_g$, means $\mu_g$ and full covariances $\Sigma_g$.
#[derive(Debug, Clone, PartialEq)]
pub struct Gmm {
    /// Mixing weights, shape `[G]`, summing to 1.
    pub weights: Vec<f64>,
    /// Component means, `G` vectors of dimension `D`.
    pub means: Vec<DVector<f64>>,
    /// Component covariances, `G` SPD matrices `D×D`.
    pub covariances: Vec<DMatrix<f64>>,
}

/// How EM is initialised.
/// Serialised as in the API (`"kmeans++"`, `"equal_bins"`); files of format 1 that spelled
/// the Rust names (`"KMeansPlusPlus"`, `"EqualBins"`) still load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GmmInit {
    /// k-means++ seeding followed by Lloyd iterations (seeded).
    #[serde(rename = "kmeans++", alias = "KMeansPlusPlus")]
    KMeansPlusPlus,
    /// Equal-size bins along the first dimension (the input, e.g. time), as in pbdlib's
    /// `init_GMM_timeBased`; deterministic.
    #[serde(rename = "equal_bins", alias = "EqualBins")]
    EqualBins,
}

impl GmmInit {
    /// Parses `"equal_bins"` or `"kmeans++"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "equal_bins" => Ok(Self::EqualBins),
            "kmeans++" => Ok(Self::KMeansPlusPlus),
            other => Err(Error::param(
                "init",
                format!("unknown initialisation {other:?}; use \"equal_bins\" or \"kmeans++\""),
            )),
        }
    }
    /// The API spelling.
    pub fn name(&self) -> &'static str {
        match self {
            Self::EqualBins => "equal_bins",
            Self::KMeansPlusPlus => "kmeans++",
        }
    }
}

/// Validated parameters of an EM fit (linfa-style builder with seeded defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmmParams {
    pub n_components: usize,
    pub max_iter: usize,
    pub tol: f64,
    pub reg_covar: f64,
    pub init: GmmInit,
    pub seed: u64,
}

/// A fitted model with its EM trace.
#[derive(Debug, Clone)]
pub struct GmmFit {
    pub model: Gmm,
    /// Mean per-sample log-likelihood at the start of every iteration.
    pub log_likelihood: Vec<f64>,
    /// Iterations run.
    pub n_iter: usize,
    /// Whether the change of the log-likelihood fell below `tol`.
    pub converged: bool,
}

impl GmmParams {
    /// Defaults: 100 iterations, `tol = 1e-6`, `reg_covar = 1e-6`, equal-bins initialisation, seed 0.
    pub fn new(n_components: usize) -> Self {
        Self {
            n_components,
            max_iter: 100,
            tol: 1e-6,
            reg_covar: 1e-6,
            init: GmmInit::EqualBins,
            seed: 0,
        }
    }
    pub fn max_iter(mut self, v: usize) -> Self {
        self.max_iter = v;
        self
    }
    pub fn tol(mut self, v: f64) -> Self {
        self.tol = v;
        self
    }
    pub fn reg_covar(mut self, v: f64) -> Self {
        self.reg_covar = v;
        self
    }
    pub fn init(mut self, v: GmmInit) -> Self {
        self.init = v;
        self
    }
    pub fn seed(mut self, v: u64) -> Self {
        self.seed = v;
        self
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.n_components == 0 {
            return Err(Error::param("n_components", "must be at least 1"));
        }
        if self.max_iter == 0 {
            return Err(Error::param("max_iter", "must be at least 1"));
        }
        if !(self.tol >= 0.0 && self.tol.is_finite()) {
            return Err(Error::param(
                "tol",
                format!("must be >= 0 and finite, got {}", self.tol),
            ));
        }
        if !(self.reg_covar >= 0.0 && self.reg_covar.is_finite()) {
            return Err(Error::param(
                "reg_covar",
                format!("must be >= 0 and finite, got {}", self.reg_covar),
            ));
        }
        Ok(())
    }

    fn check_data(&self, data: &DMatrix<f64>) -> Result<()> {
        self.validate()?;
        if data.ncols() == 0 {
            return Err(Error::shape(
                "data",
                "(N, D) with D >= 1",
                format!("{:?}", data.shape()),
            ));
        }
        check_finite("data", data.iter())?;
        if data.nrows() < self.n_components {
            return Err(Error::param(
                "n_components",
                format!(
                    "{} components need at least as many samples, got {}; use fewer components or more data",
                    self.n_components,
                    data.nrows()
                ),
            ));
        }
        Ok(())
    }

    /// Fits a mixture to `data` (shape `[N, D]`, one sample per row).
    pub fn fit(&self, data: &DMatrix<f64>) -> Result<GmmFit> {
        self.check_data(data)?;
        let xt = data.transpose();
        let resp = match self.init {
            GmmInit::EqualBins => equal_bins_responsibilities(data, self.n_components),
            GmmInit::KMeansPlusPlus => kmeans_responsibilities(&xt, self.n_components, self.seed),
        };
        let init = m_step(&xt, &resp, self.reg_covar);
        em(&xt, init, self)
    }

    /// Runs EM from the given initial model (used to cross-check against other implementations).
    pub fn fit_from(&self, data: &DMatrix<f64>, initial: Gmm) -> Result<GmmFit> {
        self.check_data(data)?;
        initial.validate(data.ncols())?;
        if initial.weights.len() != self.n_components {
            return Err(Error::shape(
                "initial weights",
                format!("[{}]", self.n_components),
                format!("[{}]", initial.weights.len()),
            ));
        }
        em(&data.transpose(), initial, self)
    }
}

impl Gmm {
    /// Number of components `G`.
    pub fn n_components(&self) -> usize {
        self.weights.len()
    }

    /// Dimension `D` of the data.
    pub fn dim(&self) -> usize {
        self.means.first().map_or(0, |m| m.len())
    }

    /// Checks shapes, finiteness, weights and SPD covariances.
    pub fn validate(&self, d: usize) -> Result<()> {
        let g = self.weights.len();
        if g == 0 || self.means.len() != g || self.covariances.len() != g {
            return Err(Error::shape(
                "GMM",
                "G >= 1 weights, means and covariances",
                format!(
                    "{} weights, {} means, {} covariances",
                    g,
                    self.means.len(),
                    self.covariances.len()
                ),
            ));
        }
        check_finite("weights", self.weights.iter())?;
        if self.weights.iter().any(|&w| w <= 0.0)
            || (self.weights.iter().sum::<f64>() - 1.0).abs() > 1e-6
        {
            return Err(Error::param("weights", "must be positive and sum to 1"));
        }
        for (k, (m, c)) in self.means.iter().zip(&self.covariances).enumerate() {
            if m.len() != d || c.shape() != (d, d) {
                return Err(Error::shape(
                    format!("component {k}"),
                    format!("mean [{d}] and covariance [{d}, {d}]"),
                    format!("mean [{}] and covariance {:?}", m.len(), c.shape()),
                ));
            }
            check_finite("means", m.iter())?;
            crate::spd::check_spd(c, k)?;
        }
        Ok(())
    }

    /// Mean per-sample log-likelihood of `data` (`[N, D]`).
    pub fn score(&self, data: &DMatrix<f64>) -> Result<f64> {
        self.check_input(data)?;
        let comps = factor_components(self)?;
        Ok(e_step(&data.transpose(), &comps, false).1)
    }

    /// Posterior responsibilities `[N, G]`.
    pub fn predict_proba(&self, data: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        self.check_input(data)?;
        let comps = factor_components(self)?;
        let proba = e_step(&data.transpose(), &comps, true).0.transpose();
        // A point ~1e154 away overflows every squared Mahalanobis distance to inf: no
        // component is nearer in double precision, and the normalisation would give NaN.
        if proba.iter().any(|v| !v.is_finite()) {
            return Err(Error::Overflow {
                what: "predict_proba of a point too far from every component (its squared \
                       Mahalanobis distances overflow)"
                    .into(),
            });
        }
        Ok(proba)
    }

    fn check_input(&self, data: &DMatrix<f64>) -> Result<()> {
        if data.ncols() != self.dim() || data.nrows() == 0 {
            return Err(Error::shape(
                "data",
                format!("(N, {}) with N >= 1", self.dim()),
                format!("{:?}", data.shape()),
            ));
        }
        check_finite("data", data.iter())
    }
}
