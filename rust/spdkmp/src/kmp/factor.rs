//! The factor of $K + \lambda\Sigma$ over prior and inserted points: the prior's Cholesky
//! factor (shared), its block extension by inserted points (from a stored $L^{-1}$ over the
//! cross block's reach, or by substitution), and the solves of α.

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, Par};
use nalgebra::DMatrix;
use std::sync::{Arc, OnceLock};

use super::kernel::{exp_nonpositive, row, squared_distance, OUT_OF_REACH_EXPONENT};
use super::parallel::par_for;
use super::reference::RefPoints;
use crate::error::{Error, Result};

/// The prior's factor $L$ ($LL^\top = K + \lambda\Sigma$ over the prior points), its band
/// ([`Band`]) and, formed on the first extension, $L^{-1}$ with the estimate of its error
/// (both lower triangular, `[nN, nN]`). Shared (`Arc`) by every adapted copy of a KMP, so
/// that a copy costs only its extension.
#[derive(Debug)]
pub(super) struct PriorSystem {
    pub(super) factor: Mat<f64>,
    pub(super) band: Option<Band>,
    pub(super) lower_inverse: OnceLock<LowerInverse>,
}

/// Entries of a column of $L$ below this fraction of the column's largest are left out of
/// the banded solve. Dropping them solves with an $\tilde L$ with
/// $\|\tilde L - L\| \le nN \cdot 10^{-20}\|L\|$, so α moves by at most
/// $\kappa(L)\, nN \cdot 10^{-20}$ relative: far below the solves' own rounding.
pub(super) const BAND_TOLERANCE: f64 = 1e-20;

/// The banded solve is used where it reads at most this fraction of the dense triangle's
/// entries (a prior along a path with the kernel's short reach reads ~40 %; inputs in no
/// order, or a long kernel, leave no band and keep faer's blocked solve).
pub(super) const BAND_MAX_FILL: f64 = 0.5;

/// The numerical band of a lower factor: each column's entries down to the last above
/// [`BAND_TOLERANCE`] of its largest, packed ([`PackedColumns`]). The kernel's short reach makes $K + \lambda\Sigma$,
/// and so $L$, numerically banded along a demonstrated path.
#[derive(Debug)]
pub(super) struct Band {
    pub(super) columns: PackedColumns,
}

impl Band {
    /// The band of `factor`, or `None` where it would read more than [`BAND_MAX_FILL`] of
    /// the triangle.
    pub(super) fn of(factor: &Mat<f64>) -> Option<Self> {
        let n = factor.nrows();
        let mut ends = Vec::with_capacity(n);
        let mut read = 0usize;
        for j in 0..n {
            let col = &column(factor, j)[j..];
            let largest = col.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let last = col
                .iter()
                .rposition(|v| v.abs() > BAND_TOLERANCE * largest)
                .unwrap_or(0);
            ends.push(j + last + 1);
            read += last + 1;
        }
        let triangle = n * (n + 1) / 2;
        ((read as f64) <= BAND_MAX_FILL * triangle as f64).then(|| Self {
            columns: PackedColumns::new(factor, &ends),
        })
    }
}

/// The entries $j \le i < e_j$ of each column $j$ of a lower-triangular matrix, stored one
/// column after another. The solves that read them stream through contiguous memory: the
/// push-button prior's band is 2.4 MB packed, against column segments spread over the
/// dense factor's 11.5 MB (one or two 4 KiB pages each), where the reads were bound by
/// memory and its page walks rather than by arithmetic.
#[derive(Debug)]
pub(super) struct PackedColumns {
    values: Vec<f64>,
    starts: Vec<usize>,
}

impl PackedColumns {
    /// Column `j` of `m` from its diagonal to `ends[j]` (exclusive), for every column.
    pub(super) fn new(m: &Mat<f64>, ends: &[usize]) -> Self {
        let mut starts = Vec::with_capacity(ends.len() + 1);
        starts.push(0);
        let mut values = Vec::with_capacity(ends.iter().enumerate().map(|(j, e)| e - j).sum());
        for (j, &end) in ends.iter().enumerate() {
            values.extend_from_slice(&column(m, j)[j..end]);
            starts.push(values.len());
        }
        Self { values, starts }
    }

    /// Column `j` from its diagonal on: `[L_jj, L_{j+1,j}, …]`.
    #[inline(always)]
    pub(super) fn column(&self, j: usize) -> &[f64] {
        &self.values[self.starts[j]..self.starts[j + 1]]
    }

    /// The number of columns (and of rows: the matrix is square).
    pub(super) fn ncols(&self) -> usize {
        self.starts.len() - 1
    }

    /// The entries stored, over all columns.
    #[cfg(test)]
    pub(super) fn stored(&self) -> usize {
        self.values.len()
    }
}

/// The contiguous column `j` of a faer matrix.
pub(super) fn column(m: &Mat<f64>, j: usize) -> &[f64] {
    m.col(j)
        .try_as_col_major()
        .expect("faer columns are contiguous")
        .as_slice()
}

/// The contiguous column `j` of a mutable faer view.
pub(super) fn column_mut(m: faer::MatMut<'_, f64>, j: usize) -> &mut [f64] {
    m.col_mut(j)
        .try_as_col_major_mut()
        .expect("faer columns are contiguous")
        .as_slice_mut()
}

/// $L^\top x = y$ in place over the band of $L$: from the last row up,
/// $x_j = (y_j - \sum_{j < i < e_j} L_{ij} x_i) / L_{jj}$, each sum a dot product of
/// contiguous slices, compiled for AVX2 through `pulp` where the CPU has it.
struct BandedUpperSolve<'a> {
    band: &'a Band,
    x: &'a mut [f64],
}

impl pulp::WithSimd for BandedUpperSolve<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        for j in (0..self.band.columns.ncols()).rev() {
            let col = self.band.columns.column(j);
            let (head, tail) = self.x.split_at_mut(j + 1);
            let sum = dot(&col[1..], &tail[..col.len() - 1]);
            head[j] = (head[j] - sum) / col[0];
        }
    }
}

/// $a \cdot b$ with eight running sums (they vectorise and hide the adds' latency).
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// $\hat L^{-1}$ and $\epsilon \ge \|\hat L^{-1}L - I\|$ estimated on fixed probe vectors: a
/// product $\hat L^{-1}B$ is $X + EX$ with $\|E\| \approx \epsilon$.
#[derive(Debug)]
pub(super) struct LowerInverse {
    /// Its lower triangle, column by column ([`PackedColumns`]: 5.8 MB for the push-button
    /// prior, half the dense matrix).
    pub(super) columns: PackedColumns,
    pub(super) error: f64,
}

/// Probe vectors of the inverse's error estimate, and the margin it is multiplied by (a few
/// probes see a fraction of $\|E\|_2$).
pub(super) const INVERSE_PROBES: usize = 4;
pub(super) const INVERSE_ERROR_MARGIN: f64 = 10.0;

/// The sparse product stands in for the substitution only where its estimated effect on the
/// Schur complement's factor, $\epsilon \max_j B_{jj}/(L_S)_{jj}^2$, stays below this (the
/// estimate is conservative: measured differences were ~100× smaller); an ill-conditioned
/// prior or inserted points that leave little conditional variance fall back to the
/// substitution.
pub(super) const SPARSE_PRODUCT_TOLERANCE: f64 = 1e-10;

/// Priors with more rows than this never store $L^{-1}$ (its packed lower triangle: 16 MiB
/// at this size).
pub(super) const SPARSE_MAX_ROWS: usize = 2048;

impl PriorSystem {
    pub(super) fn new(factor: Mat<f64>) -> Self {
        Self {
            band: Band::of(&factor),
            factor,
            lower_inverse: OnceLock::new(),
        }
    }

    /// $L^\top X = Y$ in place (`rhs` `[nN, cols]`): over the band where $L$ has one
    /// ([`Band`]), else faer's blocked solve.
    pub(super) fn solve_upper_in_place(&self, mut rhs: faer::MatMut<'_, f64>, par: Par) {
        #[cfg(test)]
        let band = self
            .band
            .as_ref()
            .filter(|_| !super::tests::FORCE_DENSE_SOLVE.with(|f| f.get()));
        #[cfg(not(test))]
        let band = self.band.as_ref();
        let Some(band) = band else {
            solve_upper_triangular_in_place(self.factor.transpose(), rhs, par);
            return;
        };
        for c in 0..rhs.ncols() {
            let x = column_mut(rhs.rb_mut(), c);
            pulp::Arch::new().dispatch(BandedUpperSolve { band, x });
        }
    }

    pub(super) fn lower_inverse(&self) -> &LowerInverse {
        self.lower_inverse.get_or_init(|| {
            let n = self.factor.nrows();
            let mut inv = Mat::<f64>::zeros(n, n);
            invert_lower_triangular(inv.as_mut(), self.factor.as_ref(), par_for(n));
            for j in 0..n {
                for i in 0..j {
                    inv[(i, j)] = 0.0;
                }
            }
            // Deterministic probes u_k (no RNG state): E u = L̂⁻¹(L u) − u.
            let u = Mat::<f64>::from_fn(n, INVERSE_PROBES, |i, k| {
                (1.0 + (i * (2 * k + 3)) as f64 * 0.618_033_988_749_895).sin()
            });
            let mut lu = Mat::<f64>::zeros(n, INVERSE_PROBES);
            matmul(
                lu.as_mut(),
                Accum::Replace,
                self.factor.as_ref(),
                u.as_ref(),
                1.0,
                Par::Seq,
            );
            let mut e = Mat::<f64>::zeros(n, INVERSE_PROBES);
            matmul(
                e.as_mut(),
                Accum::Replace,
                inv.as_ref(),
                lu.as_ref(),
                1.0,
                Par::Seq,
            );
            e -= &u;
            let error = (0..INVERSE_PROBES)
                .map(|k| e.col(k).norm_l2() / u.col(k).norm_l2())
                .fold(0.0, f64::max);
            LowerInverse {
                columns: PackedColumns::new(&inv, &vec![n; n]),
                error: INVERSE_ERROR_MARGIN * error,
            }
        })
    }
}

/// $X = L^{-1}B$ by blocks of columns, one per insertion.
pub(super) type XBlocks = Vec<Arc<Mat<f64>>>;

/// A lower factor of $K + \lambda\Sigma$ over prior and inserted points. The prior's factor
/// is shared (`Arc`): an adapted copy costs only its extension.
#[derive(Debug, Clone)]
pub(super) struct Factor {
    pub(super) lambda: f64,
    pub(super) prior: Arc<PriorSystem>,
    /// `X` (by blocks of columns, one per insertion: an append shares the earlier blocks
    /// instead of copying them) and `L22` for the inserted points.
    pub(super) ext: Option<(XBlocks, Mat<f64>)>,
}

/// The cross block $B = k(\xi_{\text{prior}}, \tilde\xi) \otimes I_n$ kept sparse: for each
/// inserted point the kernel values ($\sigma_f^2$ included) of the prior points within reach.
#[derive(Debug, Clone)]
pub(super) struct SparseCross {
    /// `[k][N]`: every kernel value, for the substitution.
    pub(super) full: Vec<Vec<f64>>,
    /// `[k][N]`: 0 where below the cutoff, for the sparse product.
    pub(super) weights: Vec<Vec<f64>>,
    /// The prior points with any weight above the cutoff, ascending.
    pub(super) active: Vec<usize>,
}

impl SparseCross {
    pub(super) fn new(sigma_f2: f64, r: f64, prior: &DMatrix<f64>, points: &DMatrix<f64>) -> Self {
        let rows: Vec<Vec<f64>> = (0..prior.nrows()).map(|i| row(prior, i)).collect();
        let mut active = vec![false; prior.nrows()];
        let mut full = Vec::with_capacity(points.nrows());
        let mut weights = Vec::with_capacity(points.nrows());
        for v in 0..points.nrows() {
            let pv = row(points, v);
            let (mut f, mut w) = (vec![0.0; rows.len()], vec![0.0; rows.len()]);
            for (i, pi) in rows.iter().enumerate() {
                // The same kernel (and rounding) as `kernel_matrix`.
                let exponent = -r * squared_distance(pi, &pv);
                f[i] = sigma_f2 * exp_nonpositive(exponent);
                if exponent >= OUT_OF_REACH_EXPONENT {
                    w[i] = f[i];
                    active[i] = true;
                }
            }
            full.push(f);
            weights.push(w);
        }
        let active = (0..prior.nrows()).filter(|&i| active[i]).collect();
        Self {
            full,
            weights,
            active,
        }
    }

    pub(super) fn points(&self) -> usize {
        self.weights.len()
    }

    /// The dense block $B$, `[nN, nk]`.
    pub(super) fn dense(&self, n: usize) -> Mat<f64> {
        let np = self.full.first().map_or(0, Vec::len);
        Mat::<f64>::from_fn(np * n, self.points() * n, |r, col| {
            if r % n == col % n {
                self.full[col / n][r / n]
            } else {
                0.0
            }
        })
    }
}

/// $X = L^{-1}B$ from the columns of $L^{-1}$ at the active prior points: one pass over them
/// (each from its diagonal down), each column added into every inserted point's column that
/// reaches it. Compiled for AVX2/FMA through `pulp` where the CPU has them (no operation
/// fused or reordered).
pub(super) struct LowerInverseTimesCross<'a> {
    lower_inverse: &'a LowerInverse,
    cross: &'a SparseCross,
    n: usize,
    x: &'a mut Mat<f64>,
}

impl pulp::WithSimd for LowerInverseTimesCross<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let rows = self.lower_inverse.columns.ncols();
        for &i in &self.cross.active {
            for c in 0..self.n {
                let j = i * self.n + c;
                let src = self.lower_inverse.columns.column(j);
                for (v, w) in self.cross.weights.iter().enumerate() {
                    let wv = w[i];
                    if wv == 0.0 {
                        continue;
                    }
                    let dst = column_mut(self.x.as_mut(), v * self.n + c);
                    for (d, &s) in dst[j..rows].iter_mut().zip(src) {
                        *d += wv * s;
                    }
                }
            }
        }
    }
}

/// $K\otimes I_n + \lambda\,\mathrm{blockdiag}(\Sigma)$ for one set of points.
pub(super) fn system_block(
    kmat: &DMatrix<f64>,
    covs: &[DMatrix<f64>],
    n: usize,
    lambda: f64,
) -> Mat<f64> {
    let k = kmat.nrows();
    let mut a = Mat::<f64>::zeros(k * n, k * n);
    for j in 0..k {
        for i in 0..k {
            let v = kmat[(i, j)];
            for c in 0..n {
                a[(i * n + c, j * n + c)] = v;
            }
        }
        let s = &covs[j];
        for c in 0..n {
            for d in 0..n {
                a[(j * n + d, j * n + c)] += lambda * 0.5 * (s[(d, c)] + s[(c, d)]);
            }
        }
    }
    a
}

/// Cross block $k(\xi_i, \tilde\xi_j) I_n$, `[n·N, n·k]`.
pub(super) fn cross_block(kmat: &DMatrix<f64>, n: usize) -> Mat<f64> {
    let (p, q) = kmat.shape();
    let mut b = Mat::<f64>::zeros(p * n, q * n);
    for j in 0..q {
        for i in 0..p {
            for c in 0..n {
                b[(i * n + c, j * n + c)] = kmat[(i, j)];
            }
        }
    }
    b
}

pub(super) fn cholesky(mut a: Mat<f64>, what: &str) -> Result<Mat<f64>> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
    // The explicit `par` (not `Mat::llt`, which takes the global one): small factorisations
    // of the RL hot path stay on their caller's thread.
    let par = par_for(a.nrows());
    let mut mem = MemBuffer::new(cholesky_in_place_scratch::<f64>(
        a.nrows(),
        par,
        Default::default(),
    ));
    let result = cholesky_in_place(
        a.as_mut(),
        Default::default(),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    );
    if result.is_err() {
        return Err(Error::convergence(
            "KMP",
            format!(
                "{what} is not numerically positive definite; raise lambda or the point covariances, \
                 or remove duplicated inputs"
            ),
        ));
    }
    // The factor is in the lower triangle; clear the input left above it.
    let n = a.nrows();
    for j in 0..n {
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
    Ok(a)
}

/// $z_1 = L^{-1}\mu_1$ over the prior points, `[nN, 1]`: the forward half of every $\alpha$
/// solve, the same for every set of inserted points.
pub(super) fn prior_forward(factor: &Factor, prior: &RefPoints) -> Mat<f64> {
    let n = prior.means.ncols();
    let mut z = Mat::<f64>::from_fn(prior.len() * n, 1, |r, _| prior.means[(r / n, r % n)]);
    let par = par_for(z.nrows());
    solve_lower_triangular_in_place(factor.prior.factor.as_ref(), z.as_mut(), par);
    z
}

/// $\alpha = (K + \lambda\Sigma)^{-1}\mu$ over `prior` then `added`, `[N_total, n]`, from the
/// prior's forward half `prior_z` ([`prior_forward`]).
pub(super) fn solve_alpha(
    factor: &Factor,
    prior_z: &Mat<f64>,
    added: &RefPoints,
    n: usize,
) -> DMatrix<f64> {
    let np = prior_z.nrows();
    let total = np / n + added.len();
    let mut rhs = Mat::<f64>::zeros(total * n, 1);
    for r in 0..np {
        rhs[(r, 0)] = prior_z[(r, 0)];
    }
    for i in 0..added.len() {
        for c in 0..n {
            rhs[(np + i * n + c, 0)] = added.means[(i, c)];
        }
    }
    let par = par_for(rhs.nrows());
    let (top, bottom) = rhs.as_mut().split_at_row_mut(np);
    factor.forward_inserted(top.rb(), bottom, par);
    factor.backward(&mut rhs);
    DMatrix::from_fn(total, n, |i, c| rhs[(i * n + c, 0)])
}

impl Factor {
    pub(super) fn new(
        kmat: &DMatrix<f64>,
        prior: &RefPoints,
        n: usize,
        lambda: f64,
    ) -> Result<Self> {
        let a = system_block(kmat, &prior.covariances, n, lambda);
        Ok(Self {
            lambda,
            prior: Arc::new(PriorSystem::new(cholesky(a, "K + lambda*Sigma")?)),
            ext: None,
        })
    }

    /// The same prior without inserted points.
    pub(super) fn prior_only(&self) -> Self {
        Self {
            lambda: self.lambda,
            prior: Arc::clone(&self.prior),
            ext: None,
        }
    }

    /// $X = L^{-1}B$ for the cross block `cross`, `[nN, nk]`: the same as a triangular
    /// solve, but only the columns of $L^{-1}$ that $B$ reaches are read (about half of
    /// them for a via-point on the push-button path, ~4× faster than the substitution).
    /// Returns $X$ and the estimated relative error of $L^{-1}$ it was formed with.
    pub(super) fn lower_inverse_times(&self, cross: &SparseCross, n: usize) -> (Mat<f64>, f64) {
        let lower_inverse = self.prior.lower_inverse();
        let mut x = Mat::<f64>::zeros(lower_inverse.columns.ncols(), cross.points() * n);
        pulp::Arch::new().dispatch(LowerInverseTimesCross {
            lower_inverse,
            cross,
            n,
            x: &mut x,
        });
        (x, lower_inverse.error)
    }

    /// $X = L^{-1}B$ by forward substitution through the whole prior factor (the reference).
    pub(super) fn substitution(&self, cross: &SparseCross, n: usize) -> Mat<f64> {
        let mut x = cross.dense(n);
        let par = par_for(x.nrows());
        solve_lower_triangular_in_place(self.prior.factor.as_ref(), x.as_mut(), par);
        x
    }

    /// $X$ and the factor $L_S$ of the Schur complement `schur(X)`: the sparse product where
    /// its estimated effect on the factor, $\epsilon \max_j B_{jj}/(L_S)_{jj}^2$ (the
    /// conditional variances, which see two inserted points that nearly repeat each other),
    /// stays below [`SPARSE_PRODUCT_TOLERANCE`], else the substitution. `schur` returns the
    /// complement and the diagonal it was subtracted from.
    pub(super) fn solve_cross<T>(
        &self,
        cross: &SparseCross,
        n: usize,
        sparse: bool,
        schur: impl Fn(&Mat<f64>) -> Result<(Mat<f64>, Vec<f64>, T)>,
    ) -> Result<(Mat<f64>, Mat<f64>, T)> {
        const WHAT: &str = "the Schur complement of the inserted points";
        let reference = || -> Result<(Mat<f64>, Mat<f64>, T)> {
            let x = self.substitution(cross, n);
            let (s, _, extra) = schur(&x)?;
            Ok((x, cholesky(s, WHAT)?, extra))
        };
        #[cfg(test)]
        let sparse = sparse && !super::tests::FORCE_SUBSTITUTION.with(|f| f.get());
        if !sparse {
            return reference();
        }
        let (x, error) = self.lower_inverse_times(cross, n);
        let (s, before, extra) = schur(&x)?;
        let Ok(l) = cholesky(s, WHAT) else {
            return reference();
        };
        let amplification = (0..l.nrows())
            .map(|j| before[j] / (l[(j, j)] * l[(j, j)]))
            .fold(0.0, f64::max);
        if error * amplification <= SPARSE_PRODUCT_TOLERANCE {
            #[cfg(test)]
            super::tests::SPARSE_PRODUCTS.with(|c| c.set(c.get() + 1));
            return Ok((x, l, extra));
        }
        reference()
    }

    /// Replaces the inserted points by `added`; `sparse`: see [`Factor::solve_cross`].
    pub(super) fn extend(
        &mut self,
        cross: &SparseCross,
        added_kmat: &DMatrix<f64>,
        added: &RefPoints,
        n: usize,
        sparse: bool,
    ) -> Result<()> {
        let (x, l22, ()) = self.solve_cross(cross, n, sparse, |x| {
            let mut s = system_block(added_kmat, &added.covariances, n, self.lambda);
            let before = (0..s.nrows()).map(|j| s[(j, j)]).collect();
            matmul(
                s.as_mut(),
                Accum::Add,
                x.transpose(),
                x.as_ref(),
                -1.0,
                par_for(x.nrows()),
            );
            Ok((s, before, ()))
        })?;
        self.ext = Some((vec![Arc::new(x)], l22));
        Ok(())
    }

    /// Appends the points `new` after those the factor already holds, by one more block:
    /// with the current factor $\begin{bmatrix} L_{11} & 0 \\ X^\top & L_{22}
    /// \end{bmatrix}$, the new rows are
    ///
    /// $$ X_n = L_{11}^{-1} C_{pn},\quad Y = L_{22}^{-1}(C_{an} - X^\top X_n),\quad
    ///    L_{33} = \operatorname{chol}(K_{nn} + \lambda\Sigma_n - X_n^\top X_n - Y^\top Y), $$
    ///
    /// so that $X \leftarrow [X \; X_n]$ and $L_{22} \leftarrow \begin{bmatrix} L_{22} & 0
    /// \\ Y^\top & L_{33} \end{bmatrix}$. Neither the prior nor the earlier points are
    /// factorised again: a decision of a closed-loop caller costs $O(N m k)$ for its $k$
    /// new points reaching $m$ prior points, not $O(N^2 K)$ for all $K$ inserted so far.
    pub(super) fn append(
        &mut self,
        cross_prior: &SparseCross,
        cross_added: &DMatrix<f64>,
        new_kmat: &DMatrix<f64>,
        new: &RefPoints,
        n: usize,
        sparse: bool,
    ) -> Result<()> {
        let Some((x_old, l22)) = &self.ext else {
            return self.extend(cross_prior, new_kmat, new, n, sparse);
        };
        let (x_new, l33, y) = self.solve_cross(cross_prior, n, sparse, |x_new| {
            let mut y = cross_block(cross_added, n);
            let mut offset = 0;
            for x in x_old {
                matmul(
                    y.as_mut().subrows_mut(offset, x.ncols()),
                    Accum::Add,
                    x.transpose(),
                    x_new.as_ref(),
                    -1.0,
                    Par::Seq,
                );
                offset += x.ncols();
            }
            solve_lower_triangular_in_place(l22.as_ref(), y.as_mut(), Par::Seq);
            let mut s = system_block(new_kmat, &new.covariances, n, self.lambda);
            let before = (0..s.nrows()).map(|j| s[(j, j)]).collect();
            matmul(
                s.as_mut(),
                Accum::Add,
                x_new.transpose(),
                x_new.as_ref(),
                -1.0,
                Par::Seq,
            );
            matmul(
                s.as_mut(),
                Accum::Add,
                y.transpose(),
                y.as_ref(),
                -1.0,
                Par::Seq,
            );
            Ok((s, before, y))
        })?;
        let (na, nb) = (l22.nrows(), l33.nrows());
        let mut x = x_old.clone();
        x.push(Arc::new(x_new));
        let l = Mat::<f64>::from_fn(na + nb, na + nb, |i, j| match (i < na, j < na) {
            (true, true) => l22[(i, j)],
            (true, false) => 0.0,
            (false, true) => y[(j, i - na)],
            (false, false) => l33[(i - na, j - na)],
        });
        self.ext = Some((x, l));
        Ok(())
    }

    /// Forward solve with the full lower factor, in place on `rhs` (`[n·N_total, cols]`).
    pub(super) fn forward(&self, rhs: &mut Mat<f64>) {
        let np = self.prior.factor.nrows();
        let par = par_for(rhs.nrows());
        let (mut top, bottom) = rhs.as_mut().split_at_row_mut(np);
        solve_lower_triangular_in_place(self.prior.factor.as_ref(), top.rb_mut(), par);
        self.forward_inserted(top.rb(), bottom, par);
    }

    /// The inserted rows of [`Factor::forward`], given the prior's rows `top` already solved:
    /// $z_2 = L_{22}^{-1}(b_2 - X^\top z_1)$.
    pub(super) fn forward_inserted(
        &self,
        top: faer::MatRef<'_, f64>,
        mut bottom: faer::MatMut<'_, f64>,
        par: Par,
    ) {
        if let Some((blocks, l22)) = &self.ext {
            let mut offset = 0;
            for x in blocks {
                matmul(
                    bottom.rb_mut().subrows_mut(offset, x.ncols()),
                    Accum::Add,
                    x.transpose(),
                    top,
                    -1.0,
                    par,
                );
                offset += x.ncols();
            }
            solve_lower_triangular_in_place(l22.as_ref(), bottom.rb_mut(), par);
        }
    }

    /// Backward solve with the transposed full factor, in place.
    pub(super) fn backward(&self, rhs: &mut Mat<f64>) {
        let np = self.prior.factor.nrows();
        let par = par_for(rhs.nrows());
        let (mut top, mut bottom) = rhs.as_mut().split_at_row_mut(np);
        if let Some((blocks, l22)) = &self.ext {
            solve_upper_triangular_in_place(l22.transpose(), bottom.rb_mut(), par);
            let mut offset = 0;
            for x in blocks {
                matmul(
                    top.rb_mut(),
                    Accum::Add,
                    x.as_ref(),
                    bottom.rb().subrows(offset, x.ncols()),
                    -1.0,
                    par,
                );
                offset += x.ncols();
            }
        }
        self.prior.solve_upper_in_place(top.rb_mut(), par);
    }
}
