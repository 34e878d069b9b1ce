//! Geometry of the SPD manifold $\mathcal S^m_{++}$ (paper, section 4).
//!
//! * Cholesky vector (eq. 1): $X = A^\top A$ with $A$ upper-triangular, vectorised row by row.
//! * Mandel vector (eq. 5): diagonal first, then $\sqrt2\times$ the off-diagonals by offset,
//!   so that $\|\mathrm{vec}(S)\|_2 = \|S\|_F$.
//! * $\mathrm{Log}_P(Q) = P^{1/2}\,\mathrm{logm}(P^{-1/2} Q P^{-1/2})\,P^{1/2}$ and
//!   $\mathrm{Exp}_P(H) = P^{1/2}\,\mathrm{expm}(P^{-1/2} H P^{-1/2})\,P^{1/2}$ (eqs. 2–3),
//!   base point first.
//!
//! Symmetric eigen-decompositions of 2×2 and 3×3 matrices use an allocation-free cyclic
//! Jacobi method (exact to rounding); larger matrices use nalgebra's `SymmetricEigen`.
//!
//! Layout: `eigen` (the eigen-solvers and spectral functions), `vectors` (the Cholesky and
//! Mandel vectorisations), this module (the geometry: checks, log/exp maps, Karcher mean,
//! distances).

mod eigen;
#[cfg(test)]
mod tests;
mod vectors;

use nalgebra::{DMatrix, DVector};

use crate::error::{check_result, Error, Result};
pub(crate) use eigen::*;
pub use eigen::{sym_apply, sym_eig, sym_eigenvalues, symmetrize};
pub use vectors::{chol_unvec, chol_vec, mandel, matrix_dim, unmandel, vec_dim};

/// Step size (affine-invariant) below which the Karcher mean iteration stops.
pub const KARCHER_TOLERANCE: f64 = 1e-10;
/// Iterations after which the Karcher mean reports non-convergence.
pub const KARCHER_MAX_ITER: usize = 200;

/// Relative tolerance on `max|A - Aᵀ| / max|A|` below which a matrix counts as symmetric.
pub const SYMMETRY_TOLERANCE: f64 = 1e-8;
/// A symmetric matrix counts as SPD when its smallest eigenvalue exceeds this fraction of its
/// spectral radius (eigenvalues at rounding level count as zero); see [`check_spd`].
pub const SPD_RELATIVE_FLOOR: f64 = 1e-14;

/// Distances between SPD matrices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// $\|\mathrm{logm} A - \mathrm{logm} B\|_F$.
    LogEuclidean,
    /// $\sqrt{\sum_i \log^2 \lambda_i(A^{-1}B)}$.
    AffineInvariant,
    /// Jensen–Bregman log-det divergence $\sqrt{\log\det\frac{A+B}{2} - \frac12\log\det(AB)}$.
    Jbld,
    /// The squared JBLD, the manipulability cost of eq. 19.
    JbldSquared,
}

impl Metric {
    /// Parses `"log_euclidean"`, `"affine_invariant"`, `"jbld"`, `"jbld_squared"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "log_euclidean" => Ok(Metric::LogEuclidean),
            "affine_invariant" => Ok(Metric::AffineInvariant),
            "jbld" => Ok(Metric::Jbld),
            "jbld_squared" => Ok(Metric::JbldSquared),
            other => Err(Error::param(
                "metric",
                format!("unknown metric {other:?}; use \"log_euclidean\", \"affine_invariant\", \"jbld\" or \"jbld_squared\""),
            )),
        }
    }
}

fn congruence(s: &DMatrix<f64>, a: &DMatrix<f64>) -> DMatrix<f64> {
    symmetrize(&(s * a * s))
}

/// Checks `a` is square, finite and symmetric; `index` names it in errors.
pub fn check_symmetric(a: &DMatrix<f64>, index: usize) -> Result<()> {
    if a.nrows() != a.ncols() || a.nrows() == 0 {
        return Err(Error::shape(
            format!("matrix {index}"),
            "(m, m) with m >= 1",
            format!("({}, {})", a.nrows(), a.ncols()),
        ));
    }
    if let Some(pos) = a.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            what: format!("matrix {index}"),
            index: pos,
        });
    }
    let scale = a.amax().max(f64::MIN_POSITIVE);
    let asym = (a - a.transpose()).amax();
    if asym > SYMMETRY_TOLERANCE * scale {
        return Err(Error::NotSymmetric {
            index,
            asymmetry: asym,
        });
    }
    Ok(())
}

/// Checks `a` is symmetric positive definite: $\lambda_{min} > 10^{-14}\rho(A)$
/// ([`SPD_RELATIVE_FLOOR`], ρ the spectral radius; eigenvalues at rounding level of the
/// largest count as zero). [`nearest_spd`] returns matrices that pass. `index` names `a` in
/// errors.
pub fn check_spd(a: &DMatrix<f64>, index: usize) -> Result<()> {
    spd_eig(a, index).map(|_| ())
}

/// [`check_spd`] that keeps its decomposition `(λ, V)`, for the callers that need it next
/// (one decomposition instead of two).
fn spd_eig(a: &DMatrix<f64>, index: usize) -> Result<(DVector<f64>, DMatrix<f64>)> {
    check_symmetric(a, index)?;
    let (w, v) = sym_eig(a);
    let mut sorted: Vec<f64> = w.iter().copied().collect();
    sorted.sort_by(f64::total_cmp);
    let min = sorted[0];
    let radius = sorted.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if min.is_nan() || min <= SPD_RELATIVE_FLOOR * radius {
        return Err(Error::NotSpd {
            index,
            min_eigenvalue: min,
        });
    }
    Ok((w, v))
}

/// `true` when `a` is square, finite, symmetric and positive definite.
pub fn is_spd(a: &DMatrix<f64>) -> bool {
    check_spd(a, 0).is_ok()
}

/// Nearest SPD matrix in the Frobenius norm with eigenvalues at least `min_eigenvalue`
/// (symmetrise, then clip the eigenvalues; Higham 1988 for the symmetric case).
/// An explicit, opt-in projection: no other function calls it.
pub fn nearest_spd(a: &DMatrix<f64>, min_eigenvalue: f64) -> Result<DMatrix<f64>> {
    if !(min_eigenvalue > 0.0 && min_eigenvalue.is_finite()) {
        return Err(Error::param(
            "min_eigenvalue",
            format!("must be a positive finite number, got {min_eigenvalue}"),
        ));
    }
    if a.nrows() != a.ncols() || a.nrows() == 0 {
        return Err(Error::shape(
            "matrix",
            "(m, m) with m >= 1",
            format!("({}, {})", a.nrows(), a.ncols()),
        ));
    }
    crate::error::check_finite("matrix", a.iter())?;
    let sym = symmetrize(a);
    let (w, v) = sym_eig(&sym);
    // Floor relative to the result's spectral radius with a 2× margin over check_spd's rule,
    // so that the projection always passes the check despite rounding.
    let top = w.iter().fold(min_eigenvalue, |m, x| m.max(*x));
    let floor = min_eigenvalue.max(2.0 * SPD_RELATIVE_FLOOR * top);
    let out = from_eig(&w, &v, |x| x.max(floor));
    check_result("nearest_spd", out.iter())?;
    Ok(symmetrize(&out))
}

/// Matrix square root and inverse square root of an SPD matrix.
pub fn sqrtm(a: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    check_spd(a, 0)?;
    finite_result("sqrtm", sym_apply(a, f64::sqrt))
}

fn finite_result(what: &str, m: DMatrix<f64>) -> Result<DMatrix<f64>> {
    check_result(what, m.iter())?;
    Ok(m)
}

/// Principal matrix logarithm of an SPD matrix.
pub fn logm(a: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    check_spd(a, 0)?;
    finite_result("logm", sym_apply(a, f64::ln))
}

/// Matrix exponential of a symmetric matrix (always SPD).
pub fn expm_sym(a: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    check_symmetric(a, 0)?;
    finite_result("expm", sym_apply(a, f64::exp))
}

// ---------------------------------------------------------------------------------------------
// Riemannian maps.

/// $P^{1/2}$ and $P^{-1/2}$ of an SPD matrix from its decomposition.
fn sqrt_and_inv_sqrt(w: &DVector<f64>, v: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    (
        from_eig(w, v, f64::sqrt),
        from_eig(w, v, |x| 1.0 / x.sqrt()),
    )
}

/// An SPD base point with $P^{1/2}$ and $P^{-1/2}$ factored once, for repeated log/exp maps
/// at the same point (a Riemannian skill maps every sample at its Karcher mean).
#[derive(Debug, Clone, PartialEq)]
pub struct BasePoint {
    p: DMatrix<f64>,
    sqrt: DMatrix<f64>,
    inv_sqrt: DMatrix<f64>,
}

impl BasePoint {
    /// Factors `p`; fails unless it is SPD.
    pub fn new(p: &DMatrix<f64>) -> Result<Self> {
        let (w, v) = spd_eig(p, 0)?;
        let (sqrt, inv_sqrt) = sqrt_and_inv_sqrt(&w, &v);
        check_result(
            "the square roots of the base point",
            sqrt.iter().chain(inv_sqrt.iter()),
        )?;
        Ok(Self {
            p: p.clone(),
            sqrt,
            inv_sqrt,
        })
    }

    /// The base point $P$.
    pub fn point(&self) -> &DMatrix<f64> {
        &self.p
    }

    /// $\mathrm{Log}_P(Q)$ (eq. 3); `q` is checked as matrix 1.
    pub fn log(&self, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        check_spd(q, 1)?;
        same_dims(&self.p, q)?;
        let inner = sym_apply(&congruence(&self.inv_sqrt, q), f64::ln);
        finite_result("log_map", congruence(&self.sqrt, &inner))
    }

    /// $\mathrm{Exp}_P(H)$ (eq. 2), SPD for any symmetric `h` (checked as matrix 1).
    pub fn exp(&self, h: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        check_symmetric(h, 1)?;
        same_dims(&self.p, h)?;
        let inner = sym_apply(&congruence(&self.inv_sqrt, h), f64::exp);
        finite_result("exp_map", congruence(&self.sqrt, &inner))
    }
}

/// Logarithmic map (eq. 3), base point first: the tangent vector at `p` pointing to `q`.
pub fn log_map(p: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    BasePoint::new(p)?.log(q)
}

/// Exponential map (eq. 2), base point first; the result is SPD for any symmetric `h`.
pub fn exp_map(p: &DMatrix<f64>, h: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    BasePoint::new(p)?.exp(h)
}

/// A point given by bounded tangent coordinates at `p`:
/// $K = P^{1/2}\exp(\mathrm{clip}(S))\,P^{1/2} = \mathrm{Exp}_P(P^{1/2} S P^{1/2})$ with
/// $S = \mathrm{unmandel}(c\,v)$ and the eigenvalues of $S$ clipped to
/// $\pm$`max_log_ratio`. SPD for every finite `v`, `p` itself at `v = 0`, and the eigenvalues
/// of $K$ lie in $[\lambda_{min}(P)e^{-\rho}, \lambda_{max}(P)e^{\rho}]$ (ρ = `max_log_ratio`).
pub fn bounded_exp_map(
    p: &DMatrix<f64>,
    v: &DVector<f64>,
    scale: f64,
    max_log_ratio: f64,
) -> Result<DMatrix<f64>> {
    for (name, x) in [("scale", scale), ("max_log_ratio", max_log_ratio)] {
        if !(x > 0.0 && x.is_finite()) {
            return Err(Error::param(
                name,
                format!("must be positive and finite, got {x}"),
            ));
        }
    }
    let (w, basis) = spd_eig(p, 0)?;
    crate::error::check_finite("tangent coordinates", v.iter())?;
    let tangent = unmandel(&(v * scale))?;
    same_dims(p, &tangent)?;
    let s = from_eig(&w, &basis, f64::sqrt);
    let e = sym_apply(&tangent, |w| w.clamp(-max_log_ratio, max_log_ratio).exp());
    finite_result("bounded_exp_map", congruence(&s, &e))
}

/// Checks an eigenvalue range `0 < low < high < ∞`.
pub fn check_eigenvalue_range(low: f64, high: f64) -> Result<()> {
    if !(low > 0.0 && low < high && high.is_finite()) {
        return Err(Error::param(
            "eigenvalue range",
            format!("needs 0 < low < high < inf, got ({low}, {high})"),
        ));
    }
    Ok(())
}

/// Saturates the eigenvalues of a symmetric matrix to `[low, high]`,
/// $V\,\mathrm{clip}(\Lambda, low, high)\,V^\top$ (one eigen-decomposition). Returns `None`
/// when every eigenvalue is inside already (the matrix is then used as it is). The result is
/// SPD whatever the input's eigenvalues were: saturation makes a profile safe to execute.
pub fn saturate_eigenvalues(a: &DMatrix<f64>, low: f64, high: f64) -> Result<Option<DMatrix<f64>>> {
    check_eigenvalue_range(low, high)?;
    check_symmetric(a, 0)?;
    let inside = |w: f64| (low..=high).contains(&w);
    match a.nrows() {
        3 => {
            let (w, v) = jacobi_eig::<3>(to_small::<3>(a));
            if w.iter().all(|&x| inside(x)) {
                return Ok(None);
            }
            Ok(Some(from_small(&small_from_eig(&w, &v, |x| {
                x.clamp(low, high)
            }))))
        }
        _ => {
            let (w, v) = sym_eig(a);
            if w.iter().all(|&x| inside(x)) {
                return Ok(None);
            }
            let m = a.nrows();
            let out = DMatrix::from_fn(m, m, |i, j| {
                (0..m)
                    .map(|k| v[(i, k)] * w[k].clamp(low, high) * v[(j, k)])
                    .sum()
            });
            Ok(Some(symmetrize(&out)))
        }
    }
}

fn same_dims(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<()> {
    if a.shape() != b.shape() {
        return Err(Error::shape(
            "second matrix",
            format!("{:?} like the first", a.shape()),
            format!("{:?}", b.shape()),
        ));
    }
    Ok(())
}

/// Result of [`karcher_mean`].
#[derive(Debug, Clone)]
pub struct KarcherMean {
    /// The affine-invariant mean.
    pub mean: DMatrix<f64>,
    /// Fixed-point iterations used.
    pub iterations: usize,
    /// Frobenius norm of the last mean tangent step (below the tolerance).
    pub step_norm: f64,
}

/// Affine-invariant (Karcher) mean: iterate
/// $M \leftarrow \mathrm{Exp}_M(\frac1N\sum_i \mathrm{Log}_M X_i)$ until
/// $\|\frac1N\sum_i \mathrm{logm}(M^{-1/2} X_i M^{-1/2})\|_F <$ `tol`, starting from the
/// log-Euclidean mean. Fails with [`Error::Convergence`] after `max_iter` iterations.
pub fn karcher_mean(xs: &[DMatrix<f64>], tol: f64, max_iter: usize) -> Result<KarcherMean> {
    if xs.is_empty() {
        return Err(Error::shape("matrices", "(N, m, m) with N >= 1", "N = 0"));
    }
    if !(tol > 0.0 && tol.is_finite()) {
        return Err(Error::param(
            "tol",
            format!("must be positive and finite, got {tol}"),
        ));
    }
    if max_iter == 0 {
        return Err(Error::param("max_iter", "must be at least 1"));
    }
    let m = xs[0].nrows();
    for (i, x) in xs.iter().enumerate() {
        if x.shape() != (m, m) {
            return Err(Error::shape(
                format!("matrix {i}"),
                format!("({m}, {m}) like matrix 0"),
                format!("{:?}", x.shape()),
            ));
        }
        check_spd(x, i)?;
    }
    match m {
        2 => karcher_small::<2>(xs, tol, max_iter),
        3 => karcher_small::<3>(xs, tol, max_iter),
        _ => karcher_dyn(xs, tol, max_iter),
    }
}

fn karcher_failed(max_iter: usize, step: f64, tol: f64) -> Error {
    Error::convergence(
        "karcher_mean",
        format!("step norm {step:.3e} still above tol {tol:.1e} after {max_iter} iterations; raise max_iter or tol"),
    )
}

fn karcher_small<const M: usize>(
    xs: &[DMatrix<f64>],
    tol: f64,
    max_iter: usize,
) -> Result<KarcherMean> {
    let xs: Vec<Small<M>> = xs.iter().map(to_small::<M>).collect();
    let n = xs.len() as f64;
    // Log-Euclidean mean as the starting point.
    let mut acc = [[0.0; M]; M];
    for x in &xs {
        let (w, v) = jacobi_eig(*x);
        let l = small_from_eig(&w, &v, f64::ln);
        for i in 0..M {
            for j in 0..M {
                acc[i][j] += l[i][j] / n;
            }
        }
    }
    let (w, v) = jacobi_eig(acc);
    let mut mean = small_from_eig(&w, &v, f64::exp);
    let mut step = f64::INFINITY;
    for it in 1..=max_iter {
        let (w, v) = jacobi_eig(mean);
        let s = small_from_eig(&w, &v, f64::sqrt);
        let si = small_from_eig(&w, &v, |x| 1.0 / x.sqrt());
        let mut h = [[0.0; M]; M];
        for x in &xs {
            let (w, v) = jacobi_eig(small_congruence(&si, x));
            let l = small_from_eig(&w, &v, f64::ln);
            for i in 0..M {
                for j in 0..M {
                    h[i][j] += l[i][j] / n;
                }
            }
        }
        step = h.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
        let (w, v) = jacobi_eig(h);
        mean = small_congruence(&s, &small_from_eig(&w, &v, f64::exp));
        if step < tol {
            return Ok(KarcherMean {
                mean: from_small(&mean),
                iterations: it,
                step_norm: step,
            });
        }
    }
    Err(karcher_failed(max_iter, step, tol))
}

fn karcher_dyn(xs: &[DMatrix<f64>], tol: f64, max_iter: usize) -> Result<KarcherMean> {
    let n = xs.len() as f64;
    let m = xs[0].nrows();
    let mut acc = DMatrix::zeros(m, m);
    for x in xs {
        acc += sym_apply(x, f64::ln) / n;
    }
    let mut mean = sym_apply(&acc, f64::exp);
    let mut step = f64::INFINITY;
    for it in 1..=max_iter {
        let (w, v) = sym_eig(&mean);
        let (s, si) = sqrt_and_inv_sqrt(&w, &v);
        let mut h = DMatrix::zeros(m, m);
        for x in xs {
            h += sym_apply(&congruence(&si, x), f64::ln) / n;
        }
        step = h.norm();
        mean = congruence(&s, &sym_apply(&h, f64::exp));
        if step < tol {
            return Ok(KarcherMean {
                mean,
                iterations: it,
                step_norm: step,
            });
        }
    }
    Err(karcher_failed(max_iter, step, tol))
}

// ---------------------------------------------------------------------------------------------
// Distances.

fn log_det_spd(a: &DMatrix<f64>) -> Option<f64> {
    let c = nalgebra::Cholesky::new(a.clone())?;
    Some(2.0 * c.l().diagonal().iter().map(|d| d.ln()).sum::<f64>())
}

/// Distance between two SPD matrices under `metric`.
pub fn distance(a: &DMatrix<f64>, b: &DMatrix<f64>, metric: Metric) -> Result<f64> {
    let (wa, va) = spd_eig(a, 0)?;
    check_spd(b, 1)?;
    same_dims(a, b)?;
    Ok(match metric {
        Metric::LogEuclidean => (from_eig(&wa, &va, f64::ln) - sym_apply(b, f64::ln)).norm(),
        Metric::AffineInvariant => {
            let (_, si) = sqrt_and_inv_sqrt(&wa, &va);
            let (w, _) = sym_eig(&congruence(&si, b));
            w.iter().map(|l| l.ln().powi(2)).sum::<f64>().sqrt()
        }
        Metric::Jbld | Metric::JbldSquared => {
            let mid = symmetrize(&((a + b) * 0.5));
            let ld = |x: &DMatrix<f64>, i| {
                log_det_spd(x).ok_or(Error::NotSpd {
                    index: i,
                    min_eigenvalue: sym_eigenvalues(x)[0],
                })
            };
            let d2 = (ld(&mid, 0)? - 0.5 * (ld(a, 0)? + ld(b, 1)?)).max(0.0);
            if metric == Metric::Jbld {
                d2.sqrt()
            } else {
                d2
            }
        }
    })
}
