//! Gaussian mixture regression (paper, eqs. 7–10).
//!
//! For an input $\xi^I$ the conditional is the mixture
//! $\sum_g h_g(\xi^I)\,\mathcal N(\hat\mu_g(\xi^I), \hat\Sigma_g)$ with
//! $h_g \propto \pi_g\mathcal N(\xi^I\mid\mu^I_g,\Sigma^I_g)$,
//! $\hat\mu_g = \mu^O_g + \Sigma^{OI}_g(\Sigma^I_g)^{-1}(\xi^I-\mu^I_g)$ and
//! $\hat\Sigma_g = \Sigma^O_g - \Sigma^{OI}_g(\Sigma^I_g)^{-1}\Sigma^{IO}_g$.
//! It is moment-matched to one Gaussian:
//! $\hat\mu = \sum_g h_g\hat\mu_g$,
//! $\hat\Sigma = \sum_g h_g(\hat\Sigma_g + \hat\mu_g\hat\mu_g^\top) - \hat\mu\hat\mu^\top$.

use nalgebra::{Cholesky, DMatrix};

use crate::error::{check_finite, Error, Result};
use crate::gmm::Gmm;
use crate::numerics::{exp_or_zero, LN_2PI};

/// GMR output at `Q` inputs.
#[derive(Debug, Clone)]
pub struct GmrPrediction {
    /// Conditional means, `[Q, O]`.
    pub means: DMatrix<f64>,
    /// Conditional covariances, flat row-major `[Q, O, O]` (one buffer: no allocation per query).
    pub covariances: Vec<f64>,
}

impl GmrPrediction {
    /// Output dimension `O`.
    pub fn output_dim(&self) -> usize {
        self.means.ncols()
    }
    /// Covariance at query `t` as a matrix.
    pub fn covariance(&self, t: usize) -> DMatrix<f64> {
        let o = self.output_dim();
        DMatrix::from_row_slice(o, o, &self.covariances[t * o * o..(t + 1) * o * o])
    }
    /// All covariances as matrices.
    pub fn covariance_matrices(&self) -> Vec<DMatrix<f64>> {
        (0..self.means.nrows())
            .map(|t| self.covariance(t))
            .collect()
    }
}

/// One component conditioned on the inputs, in flat row-major buffers.
struct Conditioned {
    log_weight_norm: f64,
    mean_in: Vec<f64>,
    chol_in: Vec<f64>,
    inv_diag: Vec<f64>,
    mean_out: Vec<f64>,
    gain: Vec<f64>,
    cov: Vec<f64>,
}

fn check_dims(model: &Gmm, in_dims: &[usize], out_dims: &[usize]) -> Result<()> {
    let d = model.dim();
    if in_dims.is_empty() || out_dims.is_empty() {
        return Err(Error::param(
            "in_dims/out_dims",
            "both must name at least one dimension",
        ));
    }
    let mut seen = vec![false; d];
    for &i in in_dims.iter().chain(out_dims) {
        if i >= d {
            return Err(Error::param(
                "in_dims/out_dims",
                format!("dimension {i} is out of range for a {d}-dimensional GMM"),
            ));
        }
        if seen[i] {
            return Err(Error::param(
                "in_dims/out_dims",
                format!("dimension {i} is named twice"),
            ));
        }
        seen[i] = true;
    }
    Ok(())
}

fn condition(model: &Gmm, in_dims: &[usize], out_dims: &[usize]) -> Result<Vec<Conditioned>> {
    let b = in_dims.len();
    let o = out_dims.len();
    (0..model.n_components())
        .map(|g| {
            let mu = &model.means[g];
            let s = &model.covariances[g];
            let s_ii = DMatrix::from_fn(b, b, |i, j| s[(in_dims[i], in_dims[j])]);
            let s_oi = DMatrix::from_fn(o, b, |i, j| s[(out_dims[i], in_dims[j])]);
            let s_oo = DMatrix::from_fn(o, o, |i, j| s[(out_dims[i], out_dims[j])]);
            let chol = Cholesky::new(s_ii.clone()).ok_or_else(|| Error::NotSpd {
                index: g,
                min_eigenvalue: crate::spd::sym_eigenvalues(&s_ii)[0],
            })?;
            // gain = Σ_OI Σ_I⁻¹ = (Σ_I⁻¹ Σ_IO)ᵀ, by two triangular solves.
            let gain = chol.solve(&s_oi.transpose()).transpose();
            let cov = crate::spd::symmetrize(&(s_oo - &gain * s_oi.transpose()));
            let l = chol.l();
            let log_det: f64 = 2.0 * l.diagonal().iter().map(|x| x.ln()).sum::<f64>();
            Ok(Conditioned {
                log_weight_norm: model.weights[g].ln() - 0.5 * (b as f64 * LN_2PI + log_det),
                mean_in: in_dims.iter().map(|&i| mu[i]).collect(),
                chol_in: (0..b * b).map(|k| l[(k / b, k % b)]).collect(),
                inv_diag: (0..b).map(|i| 1.0 / l[(i, i)]).collect(),
                mean_out: out_dims.iter().map(|&i| mu[i]).collect(),
                gain: (0..o * b).map(|k| gain[(k / b, k % b)]).collect(),
                cov: (0..o * o).map(|k| cov[(k / o, k % o)]).collect(),
            })
        })
        .collect()
}

/// Conditions `model` on `inputs` (`[Q, len(in_dims)]`) and returns the moment-matched
/// Gaussian over the dimensions `out_dims` at every input.
pub fn gmr(
    model: &Gmm,
    inputs: &DMatrix<f64>,
    in_dims: &[usize],
    out_dims: &[usize],
) -> Result<GmrPrediction> {
    check_dims(model, in_dims, out_dims)?;
    if inputs.ncols() != in_dims.len() {
        return Err(Error::shape(
            "inputs",
            format!("(Q, {})", in_dims.len()),
            format!("{:?}", inputs.shape()),
        ));
    }
    check_finite("inputs", inputs.iter())?;
    let comps = condition(model, in_dims, out_dims)?;
    let (q, b) = inputs.shape();
    let o = out_dims.len();
    if q == 0 {
        return Ok(GmrPrediction {
            means: DMatrix::zeros(0, o),
            covariances: Vec::new(),
        });
    }
    // Structure of arrays: every inner loop runs over the Q queries (contiguous, vectorisable).
    let x: Vec<&[f64]> = inputs.as_slice().chunks_exact(q.max(1)).take(b).collect();
    let mut logh: Vec<Vec<f64>> = Vec::with_capacity(comps.len());
    let mut white = vec![vec![0.0; q]; b];
    for c in &comps {
        let mut quad = vec![0.0; q];
        for i in 0..b {
            let (done, rest) = white.split_at_mut(i);
            let wi = &mut rest[0];
            for t in 0..q {
                let mut s = x[i][t] - c.mean_in[i];
                for (j, wj) in done.iter().enumerate() {
                    s -= c.chol_in[i * b + j] * wj[t];
                }
                wi[t] = s * c.inv_diag[i];
            }
            for (qt, w) in quad.iter_mut().zip(wi.iter()) {
                *qt += w * w;
            }
        }
        logh.push(quad.iter().map(|qt| c.log_weight_norm - 0.5 * qt).collect());
    }
    let mut max = vec![f64::NEG_INFINITY; q];
    for lh in &logh {
        for (m, v) in max.iter_mut().zip(lh) {
            *m = m.max(*v);
        }
    }
    // Far from every component all densities underflow (or the Mahalanobis distance
    // overflows): no weighting is defined there, and NaN is not an answer.
    if let Some(t) = max.iter().position(|m| !m.is_finite()) {
        return Err(Error::Overflow {
            what: format!(
                "GMR at input {t}, so far from every component that all their densities underflow"
            ),
        });
    }
    let mut sum = vec![0.0; q];
    for lh in logh.iter_mut() {
        for ((v, m), s) in lh.iter_mut().zip(&max).zip(sum.iter_mut()) {
            *v = exp_or_zero(*v - m);
            *s += *v;
        }
    }
    let mut mean = vec![vec![0.0; q]; o];
    let mut second = vec![vec![0.0; q]; o * o];
    let mut mu = vec![vec![0.0; q]; o];
    for (c, h) in comps.iter().zip(logh.iter_mut()) {
        for (v, s) in h.iter_mut().zip(&sum) {
            *v /= s;
        }
        for a in 0..o {
            let mua = &mut mu[a];
            mua.iter_mut().for_each(|v| *v = c.mean_out[a]);
            for i in 0..b {
                let g = c.gain[a * b + i];
                let mi = c.mean_in[i];
                for (v, xi) in mua.iter_mut().zip(x[i]) {
                    *v += g * (xi - mi);
                }
            }
            for ((m, hv), v) in mean[a].iter_mut().zip(h.iter()).zip(mua.iter()) {
                *m += hv * v;
            }
        }
        for a in 0..o {
            for bb in a..o {
                let cab = c.cov[a * o + bb];
                let acc = &mut second[a * o + bb];
                for t in 0..q {
                    acc[t] += h[t] * (cab + mu[a][t] * mu[bb][t]);
                }
            }
        }
    }
    let means = DMatrix::from_fn(q, o, |t, a| mean[a][t]);
    crate::error::check_result("GMR mean", means.iter())?;
    let mut covariances = vec![0.0; q * o * o];
    for (t, cov) in covariances.chunks_exact_mut(o * o).enumerate() {
        for a in 0..o {
            for bb in a..o {
                let v = second[a * o + bb][t] - mean[a][t] * mean[bb][t];
                cov[a * o + bb] = v;
                cov[bb * o + a] = v;
            }
        }
    }
    Ok(GmrPrediction { means, covariances })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn single_gaussian_is_linear_regression() {
        let model = Gmm {
            weights: vec![1.0],
            means: vec![DVector::from_vec(vec![1.0, 2.0])],
            covariances: vec![DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 3.0])],
        };
        let p = gmr(&model, &DMatrix::from_row_slice(1, 1, &[3.0]), &[0], &[1]).unwrap();
        assert!((p.means[(0, 0)] - (2.0 + 0.5 * 2.0)).abs() < 1e-12);
        assert!((p.covariance(0)[(0, 0)] - (3.0 - 0.5)).abs() < 1e-12);
    }
}
