//! The vectorisations of symmetric matrices: the Cholesky vector (eq. 1) and the Mandel
//! vector (eq. 5), with their inverses.

use nalgebra::{DMatrix, DVector};

use super::{check_spd, check_symmetric, sym_eigenvalues, symmetrize, SPD_RELATIVE_FLOOR};
use crate::error::{check_result, Error, Result};

/// Dimension $n = m(m+1)/2$ of the vectorised form of an `m×m` symmetric matrix.
pub fn vec_dim(m: usize) -> usize {
    m * (m + 1) / 2
}

/// Inverse of [`vec_dim`]; `None` when `n` is not triangular.
pub fn matrix_dim(n: usize) -> Option<usize> {
    let m = (((8 * n + 1) as f64).sqrt() as usize).saturating_sub(1) / 2;
    (m >= 1 && vec_dim(m) == n).then_some(m)
}

/// Cholesky vector (eq. 1): the upper triangle of $A$ (with $X = A^\top A$) row by row.
pub fn chol_vec(x: &DMatrix<f64>) -> Result<DVector<f64>> {
    check_symmetric(x, 0)?;
    let sym = symmetrize(x);
    // λ_min > floor·‖X‖_F ≥ floor·ρ(X) passes check_spd's rule: a shifted Cholesky decides
    // the usual case without an eigen-decomposition; the borderline ones ask check_spd.
    let fro = sym.norm();
    let shifted = &sym - DMatrix::identity(sym.nrows(), sym.nrows()) * (SPD_RELATIVE_FLOOR * fro);
    if nalgebra::Cholesky::new(shifted).is_none() {
        check_spd(x, 0)?;
    }
    let chol = nalgebra::Cholesky::new(sym).ok_or_else(|| Error::NotSpd {
        index: 0,
        min_eigenvalue: sym_eigenvalues(x)[0],
    })?;
    let l = chol.l();
    let m = x.nrows();
    let mut v = Vec::with_capacity(vec_dim(m));
    // A = Lᵀ, so A[i][j] (j >= i) = L[j][i].
    for i in 0..m {
        for j in i..m {
            v.push(l[(j, i)]);
        }
    }
    let v = DVector::from_vec(v);
    check_result("chol_vec", v.iter())?;
    Ok(v)
}

fn dim_of_vector(v: &DVector<f64>) -> Result<usize> {
    matrix_dim(v.len()).ok_or_else(|| {
        Error::shape(
            "vector",
            "length m(m+1)/2 (1, 3, 6, 10, ...)",
            format!("length {}", v.len()),
        )
    })
}

/// Inverse of [`chol_vec`]: $A^\top A$ from the row-wise upper triangle.
/// Any vector gives a symmetric positive semi-definite matrix; it is SPD when the diagonal
/// entries of $A$ are non-zero.
pub fn chol_unvec(v: &DVector<f64>) -> Result<DMatrix<f64>> {
    let m = dim_of_vector(v)?;
    crate::error::check_finite("vector", v.iter())?;
    let mut a = DMatrix::zeros(m, m);
    let mut k = 0;
    for i in 0..m {
        for j in i..m {
            a[(i, j)] = v[k];
            k += 1;
        }
    }
    Ok(symmetrize(&(a.transpose() * &a)))
}

/// Order of the Mandel entries: diagonal, then off-diagonals by offset.
fn mandel_order(m: usize) -> Vec<(usize, usize)> {
    let mut idx: Vec<(usize, usize)> = (0..m).map(|i| (i, i)).collect();
    for off in 1..m {
        for i in 0..(m - off) {
            idx.push((i, i + off));
        }
    }
    idx
}

/// Mandel vector (eq. 5) of a symmetric matrix.
pub fn mandel(s: &DMatrix<f64>) -> Result<DVector<f64>> {
    check_symmetric(s, 0)?;
    let m = s.nrows();
    Ok(DVector::from_iterator(
        vec_dim(m),
        mandel_order(m).into_iter().map(|(i, j)| {
            if i == j {
                s[(i, i)]
            } else {
                std::f64::consts::SQRT_2 * 0.5 * (s[(i, j)] + s[(j, i)])
            }
        }),
    ))
}

/// Inverse of [`mandel`].
pub fn unmandel(v: &DVector<f64>) -> Result<DMatrix<f64>> {
    let m = dim_of_vector(v)?;
    crate::error::check_finite("vector", v.iter())?;
    let mut s = DMatrix::zeros(m, m);
    for (k, (i, j)) in mandel_order(m).into_iter().enumerate() {
        if i == j {
            s[(i, i)] = v[k];
        } else {
            s[(i, j)] = v[k] / std::f64::consts::SQRT_2;
            s[(j, i)] = s[(i, j)];
        }
    }
    Ok(s)
}
