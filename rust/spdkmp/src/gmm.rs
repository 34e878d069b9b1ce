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

use nalgebra::{Cholesky, DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, Error, Result};
use crate::rng::SplitMix64;

const LN_2PI: f64 = 1.837_877_066_409_345_5;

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GmmInit {
    /// k-means++ seeding followed by Lloyd iterations (seeded).
    KMeansPlusPlus,
    /// Equal-size bins along the first dimension (the input, e.g. time), as in pbdlib's
    /// `init_GMM_timeBased`; deterministic.
    EqualBins,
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

/// Per-component quantities reused across samples.
struct Factored {
    log_weight: f64,
    mean: DVector<f64>,
    chol_l: DMatrix<f64>,
    log_norm: f64,
}

fn factor_components(model: &Gmm) -> Result<Vec<Factored>> {
    let d = model.means[0].len();
    model
        .covariances
        .iter()
        .enumerate()
        .map(|(g, cov)| {
            let chol = Cholesky::new(cov.clone()).ok_or_else(|| {
                Error::convergence(
                    "GMM",
                    format!(
                        "component {g} collapsed: its covariance is not positive definite; \
                         raise reg_covar or use fewer components"
                    ),
                )
            })?;
            let l = chol.l();
            let log_det: f64 = 2.0 * l.diagonal().iter().map(|x| x.ln()).sum::<f64>();
            Ok(Factored {
                log_weight: model.weights[g].ln(),
                mean: model.means[g].clone(),
                chol_l: l,
                log_norm: -0.5 * (d as f64 * LN_2PI + log_det),
            })
        })
        .collect()
}

/// Log-density of `x` under one factored component (forward substitution, no inverse).
fn log_gauss(c: &Factored, x: &[f64], work: &mut [f64]) -> f64 {
    let d = work.len();
    let l = &c.chol_l;
    let mut q = 0.0;
    for i in 0..d {
        let mut s = x[i] - c.mean[i];
        for (j, wj) in work.iter().enumerate().take(i) {
            s -= l[(i, j)] * wj;
        }
        let y = s / l[(i, i)];
        work[i] = y;
        q += y * y;
    }
    c.log_norm - 0.5 * q
}

/// E-step: log-responsibilities (`G×N`) and the mean log-likelihood.
fn e_step(xt: &DMatrix<f64>, comps: &[Factored]) -> (DMatrix<f64>, f64) {
    let (d, n) = xt.shape();
    let g = comps.len();
    let mut log_resp = DMatrix::zeros(g, n);
    let mut work = vec![0.0; d];
    let mut total = 0.0;
    for i in 0..n {
        let x = xt.column(i);
        let xs = x.as_slice();
        let mut max = f64::NEG_INFINITY;
        for (k, c) in comps.iter().enumerate() {
            let v = c.log_weight + log_gauss(c, xs, &mut work);
            log_resp[(k, i)] = v;
            max = max.max(v);
        }
        let lse = max
            + (0..g)
                .map(|k| (log_resp[(k, i)] - max).exp())
                .sum::<f64>()
                .ln();
        for k in 0..g {
            log_resp[(k, i)] -= lse;
        }
        total += lse;
    }
    (log_resp, total / n as f64)
}

/// M-step from responsibilities `G×N` (not logs).
fn m_step(xt: &DMatrix<f64>, resp: &DMatrix<f64>, reg: f64) -> Gmm {
    let (d, n) = xt.shape();
    let g = resp.nrows();
    let mut weights = Vec::with_capacity(g);
    let mut means = Vec::with_capacity(g);
    let mut covariances = Vec::with_capacity(g);
    for k in 0..g {
        // scikit-learn adds 10·eps so that empty components stay finite.
        let nk: f64 = resp.row(k).iter().sum::<f64>() + 10.0 * f64::EPSILON;
        let mut mu = DVector::zeros(d);
        for i in 0..n {
            mu.axpy(resp[(k, i)], &xt.column(i), 1.0);
        }
        mu /= nk;
        let mut cov = DMatrix::zeros(d, d);
        let mut diff = DVector::zeros(d);
        for i in 0..n {
            let r = resp[(k, i)];
            if r == 0.0 {
                continue;
            }
            diff.copy_from(&xt.column(i));
            diff -= &mu;
            cov.ger(r, &diff, &diff, 1.0);
        }
        cov /= nk;
        for j in 0..d {
            cov[(j, j)] += reg;
        }
        weights.push(nk / n as f64);
        means.push(mu);
        covariances.push(crate::spd::symmetrize(&cov));
    }
    let total: f64 = weights.iter().sum();
    for w in &mut weights {
        *w /= total;
    }
    Gmm {
        weights,
        means,
        covariances,
    }
}

fn em(xt: &DMatrix<f64>, mut model: Gmm, params: &GmmParams) -> Result<GmmFit> {
    let mut history = Vec::with_capacity(params.max_iter);
    let mut converged = false;
    let mut prev = f64::NEG_INFINITY;
    let mut n_iter = 0;
    for _ in 0..params.max_iter {
        n_iter += 1;
        let comps = factor_components(&model)?;
        let (mut log_resp, ll) = e_step(xt, &comps);
        if !ll.is_finite() {
            return Err(Error::convergence(
                "GMM",
                "the log-likelihood became non-finite; check the data scale or raise reg_covar",
            ));
        }
        history.push(ll);
        log_resp.apply(|v| *v = v.exp());
        model = m_step(xt, &log_resp, params.reg_covar);
        if (ll - prev).abs() < params.tol {
            converged = true;
            break;
        }
        prev = ll;
    }
    // The final parameters must be usable.
    factor_components(&model)?;
    Ok(GmmFit {
        model,
        log_likelihood: history,
        n_iter,
        converged,
    })
}

fn equal_bins_responsibilities(data: &DMatrix<f64>, g: usize) -> DMatrix<f64> {
    let n = data.nrows();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| data[(a, 0)].total_cmp(&data[(b, 0)]).then(a.cmp(&b)));
    let mut resp = DMatrix::zeros(g, n);
    for (rank, &i) in order.iter().enumerate() {
        resp[((rank * g) / n, i)] = 1.0;
    }
    resp
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn kmeans_responsibilities(xt: &DMatrix<f64>, g: usize, seed: u64) -> DMatrix<f64> {
    let (d, n) = xt.shape();
    let mut rng = SplitMix64::new(seed);
    let col = |i: usize| xt.column(i).iter().copied().collect::<Vec<f64>>();
    let mut centers: Vec<Vec<f64>> = vec![col(rng.below(n))];
    let mut best: Vec<f64> = (0..n)
        .map(|i| sq_dist(xt.column(i).as_slice(), &centers[0]))
        .collect();
    while centers.len() < g {
        let total: f64 = best.iter().sum();
        let pick = if total > 0.0 {
            let target = rng.next_f64() * total;
            let mut acc = 0.0;
            let mut chosen = n - 1;
            for (i, b) in best.iter().enumerate() {
                acc += b;
                if acc > target {
                    chosen = i;
                    break;
                }
            }
            chosen
        } else {
            rng.below(n)
        };
        centers.push(col(pick));
        let c = centers.last().expect("just pushed");
        for (i, b) in best.iter_mut().enumerate() {
            *b = b.min(sq_dist(xt.column(i).as_slice(), c));
        }
    }
    let mut labels = vec![0usize; n];
    for _ in 0..50 {
        let mut changed = false;
        for (i, label) in labels.iter_mut().enumerate() {
            let x = xt.column(i);
            let (k, _) = centers
                .iter()
                .enumerate()
                .map(|(k, c)| (k, sq_dist(x.as_slice(), c)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("at least one center");
            if *label != k {
                *label = k;
                changed = true;
            }
        }
        let mut sums = vec![vec![0.0; d]; g];
        let mut counts = vec![0usize; g];
        for (i, &k) in labels.iter().enumerate() {
            counts[k] += 1;
            for (s, x) in sums[k].iter_mut().zip(xt.column(i).iter()) {
                *s += x;
            }
        }
        for k in 0..g {
            if counts[k] > 0 {
                centers[k] = sums[k].iter().map(|s| s / counts[k] as f64).collect();
            }
        }
        if !changed {
            break;
        }
    }
    let mut resp = DMatrix::zeros(g, n);
    for (i, &k) in labels.iter().enumerate() {
        resp[(k, i)] = 1.0;
    }
    resp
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
        Ok(e_step(&data.transpose(), &comps).1)
    }

    /// Posterior responsibilities `[N, G]`.
    pub fn predict_proba(&self, data: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        self.check_input(data)?;
        let comps = factor_components(self)?;
        let (mut lr, _) = e_step(&data.transpose(), &comps);
        lr.apply(|v| *v = v.exp());
        Ok(lr.transpose())
    }

    fn check_input(&self, data: &DMatrix<f64>) -> Result<()> {
        if data.ncols() != self.dim() {
            return Err(Error::shape(
                "data",
                format!("(N, {})", self.dim()),
                format!("{:?}", data.shape()),
            ));
        }
        check_finite("data", data.iter())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_blobs() -> DMatrix<f64> {
        let mut rng = SplitMix64::new(7);
        DMatrix::from_fn(200, 2, |i, _| {
            let c = if i < 100 { -3.0 } else { 3.0 };
            c + (rng.next_f64() - 0.5)
        })
    }

    #[test]
    fn separates_two_blobs() {
        let fit = GmmParams::new(2)
            .init(GmmInit::KMeansPlusPlus)
            .seed(3)
            .fit(&two_blobs())
            .unwrap();
        let mut m: Vec<f64> = fit.model.means.iter().map(|m| m[0]).collect();
        m.sort_by(f64::total_cmp);
        assert!((m[0] + 3.0).abs() < 0.2 && (m[1] - 3.0).abs() < 0.2);
        assert!(fit.converged);
    }

    #[test]
    fn same_seed_same_model() {
        let p = GmmParams::new(3).init(GmmInit::KMeansPlusPlus).seed(11);
        assert_eq!(
            p.fit(&two_blobs()).unwrap().model,
            p.fit(&two_blobs()).unwrap().model
        );
    }

    #[test]
    fn errors() {
        let data = two_blobs();
        assert!(matches!(
            GmmParams::new(0).fit(&data),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            GmmParams::new(300).fit(&data),
            Err(Error::InvalidParameter { .. })
        ));
        let mut bad = data.clone();
        bad[(5, 1)] = f64::NAN;
        assert!(matches!(
            GmmParams::new(2).fit(&bad),
            Err(Error::NonFinite { .. })
        ));
        // All samples equal and no regularisation: the covariance collapses.
        let flat = DMatrix::from_element(10, 2, 1.0);
        assert!(matches!(
            GmmParams::new(1).reg_covar(0.0).fit(&flat),
            Err(Error::Convergence { .. })
        ));
    }
}
