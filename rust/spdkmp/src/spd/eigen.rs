//! Symmetric eigen-decompositions: an allocation-free cyclic Jacobi solver for 2×2 and 3×3
//! matrices (exact to rounding) with its small-matrix helpers, and the dynamic-size
//! decomposition and spectral functions built on it (nalgebra's `SymmetricEigen` above 3×3).

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use super::SPD_RELATIVE_FLOOR;
use crate::error::{Error, Result};

// ---------------------------------------------------------------------------------------------
// Small fixed-size symmetric eigen-solver.

pub(super) type Small<const M: usize> = [[f64; M]; M];

/// Cyclic Jacobi eigen-decomposition of a symmetric `M×M` matrix: returns the eigenvalues and
/// the eigenvectors as columns of `V`, so that $A = V \mathrm{diag}(\lambda) V^\top$.
pub(crate) fn jacobi_eig<const M: usize>(a: Small<M>) -> ([f64; M], Small<M>) {
    // Exact power-of-two scaling: entries near 1e308 would overflow the sums of squares.
    let s = pow2_scale(a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs())));
    if s == 1.0 {
        return jacobi_eig_unscaled(a);
    }
    let scaled = a.map(|row| row.map(|v| v / s));
    let (w, v) = jacobi_eig_unscaled(scaled);
    (w.map(|x| x * s), v)
}

pub(super) fn jacobi_eig_unscaled<const M: usize>(mut a: Small<M>) -> ([f64; M], Small<M>) {
    let mut v = [[0.0; M]; M];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..32 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for i in 0..M {
            diag += a[i][i] * a[i][i];
            for j in (i + 1)..M {
                off += a[i][j] * a[i][j];
            }
        }
        if off <= 1e-32 * diag || off == 0.0 {
            break;
        }
        for p in 0..M {
            for q in (p + 1)..M {
                let apq = a[p][q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..M {
                    let akp = a[k][p];
                    let akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..M {
                    let apk = a[p][k];
                    let aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let vkp = row[p];
                    let vkq = row[q];
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut w = [0.0; M];
    for i in 0..M {
        w[i] = a[i][i];
    }
    (w, v)
}

/// $V \mathrm{diag}(f(\lambda)) V^\top$ for fixed-size matrices.
pub(crate) fn small_from_eig<const M: usize>(
    w: &[f64; M],
    v: &Small<M>,
    f: impl Fn(f64) -> f64,
) -> Small<M> {
    let fw: [f64; M] = std::array::from_fn(|i| f(w[i]));
    let mut out = [[0.0; M]; M];
    for i in 0..M {
        for j in i..M {
            let mut s = 0.0;
            for k in 0..M {
                s += v[i][k] * fw[k] * v[j][k];
            }
            out[i][j] = s;
            out[j][i] = s;
        }
    }
    out
}

pub(crate) fn small_mul<const M: usize>(a: &Small<M>, b: &Small<M>) -> Small<M> {
    let mut out = [[0.0; M]; M];
    for i in 0..M {
        for j in 0..M {
            let mut s = 0.0;
            for k in 0..M {
                s += a[i][k] * b[k][j];
            }
            out[i][j] = s;
        }
    }
    out
}

/// $S A S$ for symmetric `S` and `A`, symmetrised.
pub(crate) fn small_congruence<const M: usize>(s: &Small<M>, a: &Small<M>) -> Small<M> {
    let sa = small_mul(s, a);
    let mut out = small_mul(&sa, s);
    for i in 0..M {
        for j in (i + 1)..M {
            let m = 0.5 * (out[i][j] + out[j][i]);
            out[i][j] = m;
            out[j][i] = m;
        }
    }
    out
}

pub(crate) fn to_small<const M: usize>(a: &DMatrix<f64>) -> Small<M> {
    std::array::from_fn(|i| std::array::from_fn(|j| a[(i, j)]))
}

pub(crate) fn from_small<const M: usize>(a: &Small<M>) -> DMatrix<f64> {
    DMatrix::from_fn(M, M, |i, j| a[i][j])
}

/// $X = A^\top A$ from a Cholesky vector (eq. 1) of an `M×M` matrix, exactly symmetric.
pub(crate) fn chol_unvec_small<const M: usize>(v: &[f64]) -> Small<M> {
    let mut a = [[0.0; M]; M];
    let mut k = 0;
    for (i, row) in a.iter_mut().enumerate() {
        for x in row.iter_mut().skip(i) {
            *x = v[k];
            k += 1;
        }
    }
    let mut x = [[0.0; M]; M];
    for i in 0..M {
        for j in i..M {
            let s: f64 = (0..=i.min(j)).map(|k| a[k][i] * a[k][j]).sum();
            x[i][j] = s;
            x[j][i] = s;
        }
    }
    x
}

/// Whether $A - cI$ (`sign = 1`) or $cI - A$ (`sign = -1`) is positive definite, by an
/// unpivoted Cholesky factorisation: an exact test of $\lambda_{min}(A) > c$ (resp.
/// $\lambda_{max}(A) < c$) at a fraction of the cost of an eigen-decomposition.
pub(crate) fn shifted_is_pd<const M: usize>(a: &Small<M>, c: f64, sign: f64) -> bool {
    let mut l = [[0.0; M]; M];
    for j in 0..M {
        let d = sign * (a[j][j] - c) - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        l[j][j] = d;
        for i in (j + 1)..M {
            let s = sign * a[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            l[i][j] = s / d;
        }
    }
    true
}

/// Either checks that a symmetric `M×M` matrix is SPD (`range = None`, the rule of
/// [`check_spd`]) or saturates its eigenvalues to `range` (as [`saturate_eigenvalues`]); at
/// most one eigen-decomposition, none when shifted Cholesky tests already decide (the usual
/// case). Returns the matrix and whether it was saturated.
pub(crate) fn check_or_saturate_small<const M: usize>(
    x: Small<M>,
    range: Option<(f64, f64)>,
    index: usize,
) -> Result<(Small<M>, bool)> {
    match range {
        None => {
            // ‖A‖_F ≥ ρ(A): passing with the Frobenius norm passes check_spd's rule.
            let frobenius = x.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
            if shifted_is_pd(&x, SPD_RELATIVE_FLOOR * frobenius, 1.0) {
                return Ok((x, false));
            }
            let (w, _) = jacobi_eig(x);
            let min = w.iter().copied().fold(f64::INFINITY, f64::min);
            let radius = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if min.is_nan() || min <= SPD_RELATIVE_FLOOR * radius {
                return Err(Error::NotSpd {
                    index,
                    min_eigenvalue: min,
                });
            }
            Ok((x, false))
        }
        Some((low, high)) => {
            if shifted_is_pd(&x, low, 1.0) && shifted_is_pd(&x, high, -1.0) {
                return Ok((x, false));
            }
            let (w, v) = jacobi_eig(x);
            if w.iter().all(|&e| (low..=high).contains(&e)) {
                return Ok((x, false));
            }
            Ok((small_from_eig(&w, &v, |e| e.clamp(low, high)), true))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Dynamic-size helpers.

/// Symmetric eigen-decomposition `(λ, V)` with `A = V diag(λ) Vᵀ`; fast paths for m = 1, 2, 3.
pub fn sym_eig(a: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    // Work on A / 2^e with 2^e near max|a_ij| (exact): sums of squares of entries near the
    // top of the double range (1e308) would overflow to inf and turn the result into NaN.
    let s = pow2_scale(a.amax());
    if s != 1.0 && a.nrows() > 3 {
        let (w, v) = sym_eig_unscaled(&(a / s));
        return (w * s, v);
    }
    sym_eig_unscaled(a)
}

/// The power of two nearest below `x` (1 for 0, subnormal or non-finite `x`).
pub(super) fn pow2_scale(x: f64) -> f64 {
    if x.is_finite() && x.is_normal() {
        2f64.powi(x.log2().floor() as i32)
    } else {
        1.0
    }
}

pub(super) fn sym_eig_unscaled(a: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    match a.nrows() {
        1 => (DVector::from_element(1, a[(0, 0)]), DMatrix::identity(1, 1)),
        2 => {
            let (w, v) = jacobi_eig::<2>(to_small(a));
            (DVector::from_column_slice(&w), from_small(&v))
        }
        3 => {
            let (w, v) = jacobi_eig::<3>(to_small(a));
            (DVector::from_column_slice(&w), from_small(&v))
        }
        _ => {
            let e = SymmetricEigen::new(symmetrize(a));
            (e.eigenvalues, e.eigenvectors)
        }
    }
}

/// Eigenvalues of a symmetric matrix, ascending.
pub fn sym_eigenvalues(a: &DMatrix<f64>) -> Vec<f64> {
    let (w, _) = sym_eig(a);
    let mut w: Vec<f64> = w.iter().copied().collect();
    w.sort_by(f64::total_cmp);
    w
}

/// $V \mathrm{diag}(f(\lambda)) V^\top$ from a decomposition `(λ, V)`: the one place the
/// spectral functions (sqrt, log, exp, clipping) are rebuilt.
pub(super) fn from_eig(w: &DVector<f64>, v: &DMatrix<f64>, f: impl Fn(f64) -> f64) -> DMatrix<f64> {
    let m = v.nrows();
    let fw: Vec<f64> = w.iter().map(|&x| f(x)).collect();
    DMatrix::from_fn(m, m, |i, j| {
        (0..m).map(|k| v[(i, k)] * fw[k] * v[(j, k)]).sum()
    })
}

/// $V \mathrm{diag}(f(\lambda)) V^\top$ for a symmetric matrix.
pub fn sym_apply(a: &DMatrix<f64>, f: impl Fn(f64) -> f64) -> DMatrix<f64> {
    let (w, v) = sym_eig(a);
    from_eig(&w, &v, f)
}

/// $(A + A^\top)/2$.
pub fn symmetrize(a: &DMatrix<f64>) -> DMatrix<f64> {
    // Halves first: (a + aᵀ) would overflow for entries near the top of the double range,
    // and halving is exact, so the result is the same everywhere else.
    a * 0.5 + a.transpose() * 0.5
}
