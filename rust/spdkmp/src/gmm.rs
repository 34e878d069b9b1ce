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
use crate::numerics::{exp_or_zero, LN_2PI};
use crate::rng::SplitMix64;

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

/// Per-component quantities reused across samples: with $\Sigma = LL^\top$, the
/// whitening $y = L^{-1}x - L^{-1}\mu$ (row-major lower triangle of $L^{-1}$).
struct Factored {
    log_weight: f64,
    inv_l: Vec<f64>,
    inv_l_mean: Vec<f64>,
    log_norm: f64,
}

fn factor_components(model: &Gmm) -> Result<Vec<Factored>> {
    let d = model.means[0].len();
    model
        .covariances
        .iter()
        .enumerate()
        .map(|(g, cov)| {
            let collapsed = || {
                Error::convergence(
                    "GMM",
                    format!(
                        "component {g} collapsed: its covariance is not positive definite; \
                         raise reg_covar or use fewer components"
                    ),
                )
            };
            let chol = Cholesky::new(cov.clone()).ok_or_else(collapsed)?;
            let l = chol.l();
            let log_det: f64 = 2.0 * l.diagonal().iter().map(|x| x.ln()).sum::<f64>();
            let inv = l
                .solve_lower_triangular(&DMatrix::identity(d, d))
                .ok_or_else(collapsed)?;
            let inv_mean = &inv * &model.means[g];
            if !log_det.is_finite() || inv.iter().any(|v| !v.is_finite()) {
                return Err(collapsed());
            }
            Ok(Factored {
                log_weight: model.weights[g].ln(),
                inv_l: (0..d * d).map(|k| inv[(k / d, k % d)]).collect(),
                inv_l_mean: inv_mean.iter().copied().collect(),
                log_norm: -0.5 * (d as f64 * LN_2PI + log_det),
            })
        })
        .collect()
}

/// Log-density of `x` under one factored component.
#[inline]
fn log_gauss(c: &Factored, x: &[f64]) -> f64 {
    let d = x.len();
    let mut q = 0.0;
    for a in 0..d {
        let row = &c.inv_l[a * d..a * d + a + 1];
        let y = row.iter().zip(x).map(|(p, xi)| p * xi).sum::<f64>() - c.inv_l_mean[a];
        q += y * y;
    }
    c.log_norm - 0.5 * q
}

/// E-step: responsibilities (`G×N`, column per sample) and the mean log-likelihood.
/// With `exponentiate`, the result holds probabilities instead of their logarithms.
fn e_step_dyn(xt: &DMatrix<f64>, comps: &[Factored], exponentiate: bool) -> (DMatrix<f64>, f64) {
    let (d, n) = xt.shape();
    let g = comps.len();
    let mut resp = DMatrix::zeros(g, n);
    let mut total = 0.0;
    for (x, col) in xt
        .as_slice()
        .chunks_exact(d)
        .zip(resp.as_mut_slice().chunks_exact_mut(g))
    {
        let mut max = f64::NEG_INFINITY;
        for (v, c) in col.iter_mut().zip(comps) {
            *v = c.log_weight + log_gauss(c, x);
            max = max.max(*v);
        }
        let mut sum = 0.0;
        for v in col.iter_mut() {
            *v = exp_or_zero(*v - max);
            sum += *v;
        }
        let lse = max + sum.ln();
        let inv = 1.0 / sum;
        for v in col.iter_mut() {
            *v = if exponentiate {
                *v * inv
            } else {
                (*v * inv).ln()
            };
        }
        total += lse;
    }
    (resp, total / n as f64)
}

/// M-step from responsibilities `G×N` (not logs): two passes over the data, all components
/// at once (means first, then centred second moments, as scikit-learn computes them).
fn m_step_dyn(xt: &DMatrix<f64>, resp: &DMatrix<f64>, reg: f64) -> Gmm {
    let d = xt.nrows();
    let g = resp.nrows();
    let mut nk = vec![0.0; g];
    let mut sums = vec![0.0; g * d];
    let samples = || {
        xt.as_slice()
            .chunks_exact(d)
            .zip(resp.as_slice().chunks_exact(g))
    };
    for (x, r) in samples() {
        for k in 0..g {
            nk[k] += r[k];
            for (s, xi) in sums[k * d..(k + 1) * d].iter_mut().zip(x) {
                *s += r[k] * xi;
            }
        }
    }
    // scikit-learn adds 10·eps so that empty components stay finite.
    for v in nk.iter_mut() {
        *v += 10.0 * f64::EPSILON;
    }
    let means: Vec<f64> = (0..g * d).map(|i| sums[i] / nk[i / d]).collect();
    let mut second = vec![0.0; g * d * d];
    let mut diff = vec![0.0; d];
    for (x, r) in samples() {
        for k in 0..g {
            let rk = r[k];
            if rk == 0.0 {
                continue;
            }
            for ((df, xi), m) in diff.iter_mut().zip(x).zip(&means[k * d..(k + 1) * d]) {
                *df = xi - m;
            }
            let acc = &mut second[k * d * d..(k + 1) * d * d];
            for a in 0..d {
                let ra = rk * diff[a];
                for (v, db) in acc[a * d + a..(a + 1) * d].iter_mut().zip(&diff[a..]) {
                    *v += ra * db;
                }
            }
        }
    }
    let total: f64 = nk.iter().sum();
    Gmm {
        weights: nk.iter().map(|v| v / total).collect(),
        means: (0..g)
            .map(|k| DVector::from_column_slice(&means[k * d..(k + 1) * d]))
            .collect(),
        covariances: (0..g)
            .map(|k| {
                let acc = &second[k * d * d..(k + 1) * d * d];
                DMatrix::from_fn(d, d, |a, b| {
                    let v = if a <= b {
                        acc[a * d + b]
                    } else {
                        acc[b * d + a]
                    } / nk[k];
                    if a == b {
                        v + reg
                    } else {
                        v
                    }
                })
            })
            .collect(),
    }
}

/// Dispatches to a fully unrolled kernel for D <= 8 (the loops over D are tiny; their
/// overhead dominates the dynamic version).
macro_rules! dispatch {
    ($d:expr, $fixed:ident, $dynamic:expr, ($($arg:expr),*)) => {
        match $d {
            1 => $fixed::<1>($($arg),*),
            2 => $fixed::<2>($($arg),*),
            3 => $fixed::<3>($($arg),*),
            4 => $fixed::<4>($($arg),*),
            5 => $fixed::<5>($($arg),*),
            6 => $fixed::<6>($($arg),*),
            7 => $fixed::<7>($($arg),*),
            8 => $fixed::<8>($($arg),*),
            _ => $dynamic,
        }
    };
}

fn e_step(xt: &DMatrix<f64>, comps: &[Factored], exponentiate: bool) -> (DMatrix<f64>, f64) {
    dispatch!(
        xt.nrows(),
        e_step_fixed,
        e_step_dyn(xt, comps, exponentiate),
        (xt, comps, exponentiate)
    )
}

fn m_step(xt: &DMatrix<f64>, resp: &DMatrix<f64>, reg: f64) -> Gmm {
    dispatch!(
        xt.nrows(),
        m_step_fixed,
        m_step_dyn(xt, resp, reg),
        (xt, resp, reg)
    )
}

fn e_step_fixed<const D: usize>(
    xt: &DMatrix<f64>,
    comps: &[Factored],
    exponentiate: bool,
) -> (DMatrix<f64>, f64) {
    let n = xt.ncols();
    let g = comps.len();
    let fixed: Vec<([[f64; D]; D], [f64; D], f64)> = comps
        .iter()
        .map(|c| {
            (
                std::array::from_fn(|a| std::array::from_fn(|b| c.inv_l[a * D + b])),
                std::array::from_fn(|a| c.inv_l_mean[a]),
                c.log_weight + c.log_norm,
            )
        })
        .collect();
    let mut resp = DMatrix::zeros(g, n);
    let mut total = 0.0;
    for (x, col) in xt
        .as_slice()
        .chunks_exact(D)
        .zip(resp.as_mut_slice().chunks_exact_mut(g))
    {
        let mut max = f64::NEG_INFINITY;
        for (v, (inv_l, inv_mean, offset)) in col.iter_mut().zip(&fixed) {
            let mut q = 0.0;
            for a in 0..D {
                let mut y = -inv_mean[a];
                for b in 0..=a {
                    y += inv_l[a][b] * x[b];
                }
                q += y * y;
            }
            *v = offset - 0.5 * q;
            max = max.max(*v);
        }
        let mut sum = 0.0;
        for v in col.iter_mut() {
            *v = exp_or_zero(*v - max);
            sum += *v;
        }
        total += max + sum.ln();
        let inv = 1.0 / sum;
        for v in col.iter_mut() {
            *v = if exponentiate {
                *v * inv
            } else {
                (*v * inv).ln()
            };
        }
    }
    (resp, total / n as f64)
}

fn m_step_fixed<const D: usize>(xt: &DMatrix<f64>, resp: &DMatrix<f64>, reg: f64) -> Gmm {
    let g = resp.nrows();
    let mut nk = vec![0.0; g];
    let mut sums = vec![[0.0; D]; g];
    let samples = || {
        xt.as_slice()
            .chunks_exact(D)
            .zip(resp.as_slice().chunks_exact(g))
    };
    for (x, r) in samples() {
        for k in 0..g {
            nk[k] += r[k];
            for a in 0..D {
                sums[k][a] += r[k] * x[a];
            }
        }
    }
    for v in nk.iter_mut() {
        *v += 10.0 * f64::EPSILON;
    }
    let means: Vec<[f64; D]> = (0..g)
        .map(|k| std::array::from_fn(|a| sums[k][a] / nk[k]))
        .collect();
    let mut second = vec![[[0.0; D]; D]; g];
    for (x, r) in samples() {
        for k in 0..g {
            let rk = r[k];
            let diff: [f64; D] = std::array::from_fn(|a| x[a] - means[k][a]);
            for a in 0..D {
                let ra = rk * diff[a];
                for b in a..D {
                    second[k][a][b] += ra * diff[b];
                }
            }
        }
    }
    let total: f64 = nk.iter().sum();
    Gmm {
        weights: nk.iter().map(|v| v / total).collect(),
        means: means
            .iter()
            .map(|m| DVector::from_column_slice(m))
            .collect(),
        covariances: (0..g)
            .map(|k| {
                DMatrix::from_fn(D, D, |a, b| {
                    let v = if a <= b {
                        second[k][a][b]
                    } else {
                        second[k][b][a]
                    } / nk[k];
                    if a == b {
                        v + reg
                    } else {
                        v
                    }
                })
            })
            .collect(),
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
        let (resp, ll) = e_step(xt, &comps, true);
        if !ll.is_finite() {
            return Err(Error::convergence(
                "GMM",
                "the log-likelihood became non-finite; check the data scale or raise reg_covar",
            ));
        }
        history.push(ll);
        model = m_step(xt, &resp, params.reg_covar);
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
