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

use nalgebra::{Cholesky, DMatrix, DVector};

use crate::error::{check_finite, Error, Result};
use crate::gmm::Gmm;

/// GMR output at `Q` inputs.
#[derive(Debug, Clone)]
pub struct GmrPrediction {
    /// Conditional means, `[Q, O]`.
    pub means: DMatrix<f64>,
    /// Conditional covariances, `Q` matrices `O×O`.
    pub covariances: Vec<DMatrix<f64>>,
}

struct Conditioned {
    log_weight_norm: f64,
    mean_in: DVector<f64>,
    chol_in: DMatrix<f64>,
    mean_out: DVector<f64>,
    gain: DMatrix<f64>,
    cov: DMatrix<f64>,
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
    (0..model.n_components())
        .map(|g| {
            let mu = &model.means[g];
            let s = &model.covariances[g];
            let s_ii = DMatrix::from_fn(b, b, |i, j| s[(in_dims[i], in_dims[j])]);
            let s_oi = DMatrix::from_fn(out_dims.len(), b, |i, j| s[(out_dims[i], in_dims[j])]);
            let s_oo = DMatrix::from_fn(out_dims.len(), out_dims.len(), |i, j| {
                s[(out_dims[i], out_dims[j])]
            });
            let chol = Cholesky::new(s_ii).ok_or(Error::NotSpd {
                index: g,
                min_eigenvalue: f64::NAN,
            })?;
            // gain = Σ_OI Σ_I⁻¹ = (Σ_I⁻¹ Σ_IO)ᵀ, by two triangular solves.
            let gain = chol.solve(&s_oi.transpose()).transpose();
            let cov = crate::spd::symmetrize(&(s_oo - &gain * s_oi.transpose()));
            let l = chol.l();
            let log_det: f64 = 2.0 * l.diagonal().iter().map(|x| x.ln()).sum::<f64>();
            Ok(Conditioned {
                log_weight_norm: model.weights[g].ln()
                    - 0.5 * (b as f64 * 1.837_877_066_409_345_5 + log_det),
                mean_in: DVector::from_fn(b, |i, _| mu[in_dims[i]]),
                chol_in: l,
                mean_out: DVector::from_fn(out_dims.len(), |i, _| mu[out_dims[i]]),
                gain,
                cov,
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
    let g = comps.len();
    let mut means = DMatrix::zeros(q, o);
    let mut covariances = Vec::with_capacity(q);
    let mut logh = vec![0.0; g];
    let mut diff = vec![0.0; b];
    for t in 0..q {
        for (k, c) in comps.iter().enumerate() {
            // Forward substitution for the Mahalanobis term.
            let mut quad = 0.0;
            for i in 0..b {
                let mut s = inputs[(t, i)] - c.mean_in[i];
                for (j, dj) in diff.iter().enumerate().take(i) {
                    s -= c.chol_in[(i, j)] * dj;
                }
                diff[i] = s / c.chol_in[(i, i)];
                quad += diff[i] * diff[i];
            }
            logh[k] = c.log_weight_norm - 0.5 * quad;
        }
        let max = logh.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for v in logh.iter_mut() {
            *v = (*v - max).exp();
            sum += *v;
        }
        let mut mean = DVector::zeros(o);
        let mut cov = DMatrix::zeros(o, o);
        for (k, c) in comps.iter().enumerate() {
            let h = logh[k] / sum;
            let x = DVector::from_fn(b, |i, _| inputs[(t, i)] - c.mean_in[i]);
            let mu_k = &c.mean_out + &c.gain * x;
            mean.axpy(h, &mu_k, 1.0);
            cov += (&c.cov + &mu_k * mu_k.transpose()) * h;
        }
        cov -= &mean * mean.transpose();
        means.set_row(t, &mean.transpose());
        covariances.push(crate::spd::symmetrize(&cov));
    }
    Ok(GmrPrediction { means, covariances })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_gaussian_is_linear_regression() {
        let model = Gmm {
            weights: vec![1.0],
            means: vec![DVector::from_vec(vec![1.0, 2.0])],
            covariances: vec![DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 3.0])],
        };
        let p = gmr(&model, &DMatrix::from_row_slice(1, 1, &[3.0]), &[0], &[1]).unwrap();
        assert!((p.means[(0, 0)] - (2.0 + 0.5 * 2.0)).abs() < 1e-12);
        assert!((p.covariances[0][(0, 0)] - (3.0 - 0.5)).abs() < 1e-12);
    }
}
