"""Plain NumPy/SciPy implementations written straight from the paper's equations.

Independent of the Rust core: the tests cross-check the core against these, and the
benchmark times them side by side with it.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def sym_fn(x: F64, f) -> F64:  # type: ignore[no-untyped-def]
    """V f(Λ) Vᵀ for a batch of symmetric matrices (..., m, m)."""
    w, v = np.linalg.eigh(x)
    return (v * f(w)[..., None, :]) @ np.swapaxes(v, -1, -2)


def karcher_mean(xs: F64, tol: float = 1e-10, max_iter: int = 100) -> tuple[F64, int]:
    """Affine-invariant mean, vectorised over the batch (same scheme as the core)."""
    mean = sym_fn(sym_fn(xs, np.log).mean(axis=0), np.exp)
    for it in range(1, max_iter + 1):
        w, v = np.linalg.eigh(mean)
        s = (v * np.sqrt(w)) @ v.T
        si = (v / np.sqrt(w)) @ v.T
        h = sym_fn(si @ xs @ si, np.log).mean(axis=0)
        mean = s @ sym_fn(h, np.exp) @ s
        if np.linalg.norm(h) < tol:
            return mean, it
    raise RuntimeError("no convergence")


def gmr(
    weights: F64, means: F64, covs: F64, inputs: F64, i_in: list[int], i_out: list[int]
) -> tuple[F64, F64]:
    """Eqs. 7–10 plus moment matching, vectorised over queries and components."""
    x = np.atleast_2d(inputs)
    mu_i = means[:, i_in]
    mu_o = means[:, i_out]
    s_ii = covs[:, i_in][:, :, i_in]
    s_oi = covs[:, i_out][:, :, i_in]
    s_oo = covs[:, i_out][:, :, i_out]
    inv = np.linalg.inv(s_ii)
    diff = x[:, None, :] - mu_i[None]  # (Q, G, b)
    maha = np.einsum("qgi,gij,qgj->qg", diff, inv, diff)
    _, logdet = np.linalg.slogdet(s_ii)
    logp = np.log(weights) - 0.5 * (maha + logdet + len(i_in) * np.log(2 * np.pi))
    logp -= logp.max(axis=1, keepdims=True)
    h = np.exp(logp)
    h /= h.sum(axis=1, keepdims=True)
    gain = s_oi @ inv  # (G, o, b)
    mu_g = mu_o[None] + np.einsum("goi,qgi->qgo", gain, diff)
    cov_g = s_oo - gain @ np.swapaxes(s_oi, 1, 2)
    mean = np.einsum("qg,qgo->qo", h, mu_g)
    second = np.einsum("qg,gab->qab", h, cov_g) + np.einsum("qg,qga,qgb->qab", h, mu_g, mu_g)
    return mean, second - mean[:, :, None] * mean[:, None, :]


def kernel(a: F64, b: F64, sigma_f2: float, r: float) -> F64:
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return sigma_f2 * np.exp(-r * d2)


class NumpyKmp:
    """KMP (eq. 11 and the λc covariance) with a full Cholesky solve of (K + λΣ)."""

    def __init__(
        self,
        inputs: F64,
        means: F64,
        covs: F64,
        sigma_f2: float,
        r: float,
        lam: float,
        lambda_c: float | None = None,
    ) -> None:
        self.inputs = np.atleast_2d(inputs)
        self.means = means
        self.covs = covs
        self.sigma_f2, self.r, self.lam = sigma_f2, r, lam
        self.lambda_c = lam if lambda_c is None else lambda_c
        self._fit()

    def _system(self, lam: float) -> F64:
        _n_points, n = self.means.shape
        k = np.kron(kernel(self.inputs, self.inputs, self.sigma_f2, self.r), np.eye(n))
        k += lam * sla.block_diag(*self.covs)
        return k

    def _fit(self) -> None:
        self.factor = sla.cho_factor(self._system(self.lam), lower=True)
        self.alpha = sla.cho_solve(self.factor, self.means.reshape(-1))

    def add_points(self, inputs: F64, means: F64, covs: F64) -> None:
        """Appends points (eq. 15) and refits the whole system."""
        self.inputs = np.vstack([self.inputs, np.atleast_2d(inputs)])
        self.means = np.vstack([self.means, means])
        self.covs = np.concatenate([self.covs, covs])
        self._fit()

    def predict(self, queries: F64) -> F64:
        n = self.means.shape[1]
        ks = kernel(np.atleast_2d(queries), self.inputs, self.sigma_f2, self.r)
        return ks @ self.alpha.reshape(-1, n)

    def predict_cov(self, queries: F64) -> F64:
        q = np.atleast_2d(queries)
        n_points, n = self.means.shape
        fac = sla.cho_factor(self._system(self.lambda_c), lower=True)
        out = np.empty((len(q), n, n))
        for t, x in enumerate(q):
            ks = np.kron(kernel(x[None], self.inputs, self.sigma_f2, self.r), np.eye(n))
            out[t] = (n_points / self.lambda_c) * (
                self.sigma_f2 * np.eye(n) - ks @ sla.cho_solve(fac, ks.T)
            )
        return out
