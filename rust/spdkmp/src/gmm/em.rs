//! Expectation–maximisation: the factored components, the E- and M-steps (a generic and
//! fixed-dimension kernels) and the iteration.

use nalgebra::{Cholesky, DMatrix, DVector};

use super::{Gmm, GmmFit, GmmParams};
use crate::error::{Error, Result};
use crate::numerics::{exp_or_zero, LN_2PI};

/// Per-component quantities reused across samples: with $\Sigma = LL^\top$, the
/// whitening $y = L^{-1}x - L^{-1}\mu$ (row-major lower triangle of $L^{-1}$).
pub(super) struct Factored {
    log_weight: f64,
    inv_l: Vec<f64>,
    inv_l_mean: Vec<f64>,
    log_norm: f64,
}

pub(super) fn factor_components(model: &Gmm) -> Result<Vec<Factored>> {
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

pub(super) fn e_step(
    xt: &DMatrix<f64>,
    comps: &[Factored],
    exponentiate: bool,
) -> (DMatrix<f64>, f64) {
    dispatch!(
        xt.nrows(),
        e_step_fixed,
        e_step_dyn(xt, comps, exponentiate),
        (xt, comps, exponentiate)
    )
}

pub(super) fn m_step(xt: &DMatrix<f64>, resp: &DMatrix<f64>, reg: f64) -> Gmm {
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

pub(super) fn em(xt: &DMatrix<f64>, mut model: Gmm, params: &GmmParams) -> Result<GmmFit> {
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
