//! Kernelized Movement Primitives (Huang et al. 2019; paper, section 5.2–5.3).
//!
//! Reference points $\{\xi_t, \mu_t, \Sigma_t\}_{t=1}^N$ (outputs in $\mathbb R^n$) with the
//! kernel blocks $k(\xi_i,\xi_j) I_n$, $k = \sigma_f^2\exp(-r\|\xi_i-\xi_j\|^2)$ (eq. 14):
//!
//! * mean (eq. 11): $\mathbb E[\xi^O(\xi^*)] = k^*(K + \lambda\Sigma)^{-1}\mu$;
//! * covariance: $\frac{N}{\lambda_c}\bigl(k^{**} - k^*(K+\lambda_c\Sigma)^{-1}k^{*\top}\bigr)$,
//!   $N$ counting the inserted points.
//!
//! Desired start/via/end points are appended to the reference (eq. 15). The stored factor
//! $L L^\top = K + \lambda\Sigma$ of the prior is extended by a block instead of refactored:
//! with $B$ the cross-kernel block and $C$ the new points' block,
//! $X = L^{-1}B$ and $L_{22}L_{22}^\top = C - X^\top X$ give the exact factor
//! $\begin{bmatrix}L&0\\X^\top&L_{22}\end{bmatrix}$ of the extended system. Clearing the
//! inserted points drops $X, L_{22}$.
//!
//! The dense factorisation and triangular solves use faer (blocked, multithreaded):
//! nalgebra's unblocked Cholesky is ~20× slower than OpenBLAS at $nN = 6000$.

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::reborrow::{Reborrow, ReborrowMut};
use std::sync::{Arc, OnceLock};

use faer::{Accum, Mat, Par};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_result, Error, Result};
use crate::numerics::without_subnormals;

/// The kernel variance $\sigma_f^2$.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum KernelVariance {
    /// A fixed value (the paper uses 1).
    Fixed(f64),
    /// The mean squared reference output, floored at 1e-12: keeps $\sigma_f^2$ on the scale of
    /// the data so that $\lambda\Sigma$ does not dominate and shrink the mean towards 0.
    MeanSquaredOutput,
}

/// The kernel precision $r$ of $\exp(-r\|\Delta\xi\|^2)$.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum KernelScale {
    /// A fixed value.
    Fixed(f64),
    /// $r = 1/(2\ell^2)$ with length scale $\ell = 5\times$ the mean distance between
    /// consecutive reference inputs.
    FromSpacing,
}

/// Where inserted points go. Serialised as in the API (`"append"`, `"replace_nearest"`);
/// the Rust names of format-1 files still load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum InsertMode {
    /// Append to the reference (eq. 15); block-extends the factor.
    #[serde(rename = "append", alias = "Append")]
    Append,
    /// Replace the reference point whose input is nearest (refactors the system).
    #[serde(rename = "replace_nearest", alias = "ReplaceNearest")]
    ReplaceNearest,
}

impl InsertMode {
    /// Parses `"append"` or `"replace_nearest"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "append" => Ok(Self::Append),
            "replace_nearest" => Ok(Self::ReplaceNearest),
            other => Err(Error::param(
                "insert_mode",
                format!("unknown mode {other:?}; use \"append\" or \"replace_nearest\""),
            )),
        }
    }
    /// The API spelling.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Append => "append",
            Self::ReplaceNearest => "replace_nearest",
        }
    }
}

/// Validated KMP hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KmpParams {
    pub sigma_f2: KernelVariance,
    pub r: KernelScale,
    pub lambda: f64,
    pub lambda_c: f64,
    pub insert_mode: InsertMode,
}

impl Default for KmpParams {
    fn default() -> Self {
        Self::new()
    }
}

impl KmpParams {
    /// Safe defaults: data-scaled $\sigma_f^2$, spacing-scaled $r$, $\lambda = \lambda_c = 1$, append.
    pub fn new() -> Self {
        Self {
            sigma_f2: KernelVariance::MeanSquaredOutput,
            r: KernelScale::FromSpacing,
            lambda: 1.0,
            lambda_c: 1.0,
            insert_mode: InsertMode::Append,
        }
    }
    /// The paper's settings: $\sigma_f^2 = 1$, the given $r$, $\lambda = 1$.
    pub fn paper(r: f64) -> Self {
        Self::new()
            .sigma_f2(KernelVariance::Fixed(1.0))
            .r(KernelScale::Fixed(r))
    }
    pub fn sigma_f2(mut self, v: KernelVariance) -> Self {
        self.sigma_f2 = v;
        self
    }
    pub fn r(mut self, v: KernelScale) -> Self {
        self.r = v;
        self
    }
    pub fn lambda(mut self, v: f64) -> Self {
        self.lambda = v;
        self
    }
    pub fn lambda_c(mut self, v: f64) -> Self {
        self.lambda_c = v;
        self
    }
    pub fn insert_mode(mut self, v: InsertMode) -> Self {
        self.insert_mode = v;
        self
    }

    pub fn validate(&self) -> Result<()> {
        // Normal, not subnormal: N/λc and λΣ must stay representable.
        let positive = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() && v.is_normal() {
                Ok(())
            } else {
                Err(Error::param(
                    name,
                    format!("must be a positive, finite, normal number, got {v}"),
                ))
            }
        };
        if let KernelVariance::Fixed(v) = self.sigma_f2 {
            positive("sigma_f2", v)?;
        }
        if let KernelScale::Fixed(v) = self.r {
            positive("r", v)?;
        }
        positive("lambda", self.lambda)?;
        positive("lambda_c", self.lambda_c)
    }
}

/// The largest dense KMP system (rows = outputs × points, prior and inserted) that is
/// allocated: its 32768² doubles take 8 GiB. Larger problems are a [`Error::TooLarge`]
/// before any allocation, not an abort of the process.
pub const MAX_SYSTEM_ROWS: usize = 32_768;

fn check_system_size(points: usize, n: usize) -> Result<()> {
    let rows = points.saturating_mul(n);
    if rows > MAX_SYSTEM_ROWS {
        return Err(Error::TooLarge {
            what: format!("a KMP system of {points} points with {n} outputs"),
            size: rows,
            limit: MAX_SYSTEM_ROWS,
        });
    }
    Ok(())
}

/// Reference points: inputs `[N, b]`, means `[N, n]`, covariances `N × (n×n)`.
#[derive(Debug, Clone, PartialEq)]
pub struct RefPoints {
    pub inputs: DMatrix<f64>,
    pub means: DMatrix<f64>,
    pub covariances: Vec<DMatrix<f64>>,
}

impl RefPoints {
    pub fn len(&self) -> usize {
        self.inputs.nrows()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn empty(b: usize, n: usize) -> Self {
        Self {
            inputs: DMatrix::zeros(0, b),
            means: DMatrix::zeros(0, n),
            covariances: Vec::new(),
        }
    }

    /// Checks shapes against `(b, n)`, finiteness and symmetric PSD covariances.
    pub fn validate(&self, what: &str, b: Option<usize>, n: Option<usize>) -> Result<()> {
        let k = self.inputs.nrows();
        let (bb, nn) = (self.inputs.ncols(), self.means.ncols());
        if b.is_some_and(|b| b != bb) || n.is_some_and(|n| n != nn) || self.means.nrows() != k {
            return Err(Error::shape(
                format!("{what} inputs/means"),
                format!(
                    "inputs (k, {}) and means (k, {})",
                    b.map_or("b".into(), |v| v.to_string()),
                    n.map_or("n".into(), |v| v.to_string())
                ),
                format!(
                    "inputs {:?} and means {:?}",
                    self.inputs.shape(),
                    self.means.shape()
                ),
            ));
        }
        if self.covariances.len() != k {
            return Err(Error::shape(
                format!("{what} covariances"),
                format!("({k}, {nn}, {nn})"),
                format!("{} matrices", self.covariances.len()),
            ));
        }
        check_finite(&format!("{what} inputs"), self.inputs.iter())?;
        check_finite(&format!("{what} means"), self.means.iter())?;
        for (i, c) in self.covariances.iter().enumerate() {
            if c.shape() != (nn, nn) {
                return Err(Error::shape(
                    format!("{what} covariance {i}"),
                    format!("({nn}, {nn})"),
                    format!("{:?}", c.shape()),
                ));
            }
            crate::spd::check_symmetric(c, i)?;
            let min = crate::spd::sym_eigenvalues(c)[0];
            if min < -1e-10 * c.amax().max(1.0) {
                return Err(Error::NotSpd {
                    index: i,
                    min_eigenvalue: min,
                });
            }
        }
        Ok(())
    }
}

/// A lower factor of $K + \lambda\Sigma$ over prior and inserted points. The prior's factor
/// is shared (`Arc`): an adapted copy costs only its extension.
#[derive(Debug, Clone)]
struct Factor {
    lambda: f64,
    prior: Arc<Mat<f64>>,
    /// `(X, L22)` for the inserted points.
    ext: Option<(Mat<f64>, Mat<f64>)>,
}

/// A fitted KMP.
#[derive(Debug, Clone)]
pub struct Kmp {
    params: KmpParams,
    sigma_f2: f64,
    r: f64,
    prior: RefPoints,
    added: RefPoints,
    mean_factor: Factor,
    /// The factor of $K + \lambda_c\Sigma$ when $\lambda_c \ne \lambda$: built on the first
    /// covariance prediction, so that mean-only users never pay for it.
    cov_factor: OnceLock<Factor>,
    /// $(K+\lambda\Sigma)^{-1}\mu$ stacked per point, `[N_total, n]`.
    alpha: DMatrix<f64>,
    /// α of the prior alone: clearing the inserted points needs no solve.
    prior_alpha: DMatrix<f64>,
}

/// Kernel exponents below this give exactly 0: $e^{-300} \approx 2\cdot10^{-131}$ cannot
/// change a prediction at double precision, while its products with small weights are
/// subnormal numbers, which made the kernel product 3× slower.
const KERNEL_EXPONENT_FLOOR: f64 = -300.0;

/// $e^x$ for $x \le 0$ to about 1 ulp, without branches, so that loops over it vectorise
/// (the scalar libm call dominated KMP predictions). Cody–Waite reduction
/// $x = k\ln 2 + t$, $|t| \le \ln 2/2$, a degree-13 Taylor polynomial (truncation error
/// below $10^{-17}$), and $2^k$ from its bits; 0 below [`KERNEL_EXPONENT_FLOOR`].
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2: LN2_HI has trailing zero bits, so k·LN2_HI is exact.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // 1.5 · 2^52: adding it rounds to an integer k, which then sits in the low mantissa bits.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let xc = x.max(KERNEL_EXPONENT_FLOOR);
    let shifted = xc * LOG2E + ROUND;
    let kf = shifted - ROUND;
    let t = (xc - kf * LN2_HI) - kf * LN2_LO;
    // Estrin's scheme: a short dependency chain for the 14 Taylor coefficients 1/i!.
    let t2 = t * t;
    let t4 = t2 * t2;
    let t8 = t4 * t4;
    let c = |i: u32| 1.0 / (1..=i).map(f64::from).product::<f64>();
    let p01 = 1.0 + t;
    let p23 = c(2) + c(3) * t;
    let p45 = c(4) + c(5) * t;
    let p67 = c(6) + c(7) * t;
    let p89 = c(8) + c(9) * t;
    let p1011 = c(10) + c(11) * t;
    let p1213 = c(12) + c(13) * t;
    let p03 = p01 + p23 * t2;
    let p47 = p45 + p67 * t2;
    let p811 = p89 + p1011 * t2;
    let p07 = p03 + p47 * t4;
    let p813 = p811 + p1213 * t4;
    let p = p07 + p813 * t8;
    // 2^k from the bits of `shifted` (k ≥ −1022 above the floor): no float → int conversion,
    // so the loop stays vectorised.
    let scale = f64::from_bits(shifted.to_bits().wrapping_add(1023) << 52);
    if x < KERNEL_EXPONENT_FLOOR {
        0.0
    } else {
        p * scale
    }
}

/// $\sigma_f^2 e^{-r\|a-b\|^2}$ with the predictions' [`exp_nonpositive`]: one kernel for
/// the system and the queries, and no libm call, whose underflow path (exponents below
/// −708, common for short length scales) made fitting 5× slower on glibc.
fn kernel(sigma_f2: f64, r: f64, a: &[f64], b: &[f64]) -> f64 {
    let d2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    sigma_f2 * exp_nonpositive(-r * d2)
}

fn row(m: &DMatrix<f64>, i: usize) -> Vec<f64> {
    m.row(i).iter().copied().collect()
}

/// Kernel matrix between the rows of `a` and of `b`.
fn kernel_matrix(sigma_f2: f64, r: f64, a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let ra: Vec<Vec<f64>> = (0..a.nrows()).map(|i| row(a, i)).collect();
    let rb: Vec<Vec<f64>> = (0..b.nrows()).map(|i| row(b, i)).collect();
    DMatrix::from_fn(a.nrows(), b.nrows(), |i, j| {
        kernel(sigma_f2, r, &ra[i], &rb[j])
    })
}

/// $K\otimes I_n + \lambda\,\mathrm{blockdiag}(\Sigma)$ for one set of points.
fn system_block(kmat: &DMatrix<f64>, covs: &[DMatrix<f64>], n: usize, lambda: f64) -> Mat<f64> {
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
fn cross_block(kmat: &DMatrix<f64>, n: usize) -> Mat<f64> {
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

fn cholesky(mut a: Mat<f64>, what: &str) -> Result<Mat<f64>> {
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

/// $\alpha = (K + \lambda\Sigma)^{-1}\mu$ over `prior` then `added`, `[N_total, n]`.
fn solve_alpha(factor: &Factor, prior: &RefPoints, added: &RefPoints) -> DMatrix<f64> {
    let n = prior.means.ncols();
    let total = prior.len() + added.len();
    let mut rhs = Mat::<f64>::zeros(total * n, 1);
    for (set, offset) in [(prior, 0), (added, prior.len())] {
        for i in 0..set.len() {
            for c in 0..n {
                rhs[((offset + i) * n + c, 0)] = set.means[(i, c)];
            }
        }
    }
    factor.forward(&mut rhs);
    factor.backward(&mut rhs);
    DMatrix::from_fn(total, n, |i, c| rhs[(i * n + c, 0)])
}

/// One block of kernel values $k_{ij} = e^{-r\|q_i - x_j\|^2}$ (without $\sigma_f^2$), run
/// through `pulp`'s safe dispatch so that the loops are compiled for AVX2/FMA where the CPU
/// has them (the results are the same: no operation is fused or reordered).
struct KernelBlock<'a> {
    r: f64,
    coords: &'a [Vec<f64>],
    rows: usize,
    inputs: &'a [Vec<f64>],
    k: &'a mut Mat<f64>,
}

impl pulp::WithSimd for KernelBlock<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        for (j, xj) in self.inputs.iter().enumerate() {
            let col = self
                .k
                .col_mut(j)
                .try_as_col_major_mut()
                .expect("faer columns are contiguous");
            let col = &mut col.as_slice_mut()[..self.rows];
            col.iter_mut().for_each(|v| *v = 0.0);
            for (qc, &xc) in self.coords.iter().zip(xj) {
                for (acc, &qv) in col.iter_mut().zip(&qc[..self.rows]) {
                    let d = qv - xc;
                    *acc += d * d;
                }
            }
            for v in col.iter_mut() {
                *v = exp_nonpositive(-self.r * *v);
            }
        }
    }
}

/// Queries per block of [`kernel_times`]: the block's kernel values stay in cache.
const QUERY_BLOCK: usize = 256;

/// $k(Q, X)\,\alpha$ for queries `[Q, b]`, inputs `[N, b]`, weights `[N, n]`. Per block of
/// queries the kernel block is built one reference point (column) at a time over plain
/// slices, which vectorises, then multiplied by faer's matmul.
fn kernel_times(
    sigma_f2: f64,
    r: f64,
    queries: &DMatrix<f64>,
    inputs: &DMatrix<f64>,
    alpha: &DMatrix<f64>,
) -> DMatrix<f64> {
    let (q, b, total, n) = (
        queries.nrows(),
        queries.ncols(),
        inputs.nrows(),
        alpha.ncols(),
    );
    let a = Mat::<f64>::from_fn(total, n, |i, c| sigma_f2 * alpha[(i, c)]);
    let x: Vec<Vec<f64>> = (0..total).map(|j| row(inputs, j)).collect();
    let mut out = DMatrix::zeros(q, n);
    let mut k = Mat::<f64>::zeros(QUERY_BLOCK.min(q), total);
    let mut block_out = Mat::<f64>::zeros(QUERY_BLOCK.min(q), n);
    let mut coords = vec![vec![0.0; QUERY_BLOCK]; b];
    for start in (0..q).step_by(QUERY_BLOCK) {
        let rows = QUERY_BLOCK.min(q - start);
        for (c, qc) in coords.iter_mut().enumerate() {
            for (i, v) in qc[..rows].iter_mut().enumerate() {
                *v = queries[(start + i, c)];
            }
        }
        pulp::Arch::new().dispatch(KernelBlock {
            r,
            coords: &coords,
            rows,
            inputs: &x,
            k: &mut k,
        });
        matmul(
            block_out.as_mut().subrows_mut(0, rows),
            Accum::Replace,
            k.as_ref().subrows(0, rows),
            a.as_ref(),
            1.0,
            Par::Seq,
        );
        for i in 0..rows {
            for c in 0..n {
                out[(start + i, c)] = block_out[(i, c)];
            }
        }
    }
    out
}

/// The process that first asked for parallelism. faer runs on rayon's global pool, whose
/// worker threads do not survive `fork`: a forked child (Gymnasium's async vector env,
/// multiprocessing) that touched the inherited pool would wait forever on threads that do not
/// exist. So a child runs the dense algebra sequentially (no global state to re-create).
static PARALLEL_PID: OnceLock<u32> = OnceLock::new();

/// Systems smaller than this are solved on one thread: for them (e.g. extending a 1200-row
/// factor by a few via-points, the RL hot path) waking the pool costs more than it saves.
const PARALLEL_MIN_ROWS: usize = 2048;

/// The parallelism for faer calls; every faer entry point of this module asks here first
/// (faer's own defaults, e.g. inside `llt`, read the global setting this adjusts).
fn par() -> Par {
    let me = std::process::id();
    if *PARALLEL_PID.get_or_init(|| me) != me {
        faer::set_global_parallelism(Par::Seq);
    }
    faer::get_global_parallelism()
}

/// [`par`] for a system of `rows` rows.
fn par_for(rows: usize) -> Par {
    let p = par();
    if rows < PARALLEL_MIN_ROWS {
        Par::Seq
    } else {
        p
    }
}

impl Factor {
    fn new(kmat: &DMatrix<f64>, prior: &RefPoints, n: usize, lambda: f64) -> Result<Self> {
        let a = system_block(kmat, &prior.covariances, n, lambda);
        Ok(Self {
            lambda,
            prior: Arc::new(cholesky(a, "K + lambda*Sigma")?),
            ext: None,
        })
    }

    fn extend(
        &mut self,
        cross: &Mat<f64>,
        added_kmat: &DMatrix<f64>,
        added: &RefPoints,
        n: usize,
    ) -> Result<()> {
        let mut x = cross.clone();
        let par = par_for(x.nrows());
        solve_lower_triangular_in_place(Mat::as_ref(&self.prior), x.as_mut(), par);
        let mut s = system_block(added_kmat, &added.covariances, n, self.lambda);
        matmul(s.as_mut(), Accum::Add, x.transpose(), x.as_ref(), -1.0, par);
        let l22 = cholesky(s, "the Schur complement of the inserted points")?;
        self.ext = Some((x, l22));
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
    /// factorised again: a decision of a closed-loop caller costs $O(N^2 k)$ for its $k$
    /// new points, not $O(N^2 K)$ for all $K$ inserted so far.
    fn append(
        &mut self,
        cross_prior: &Mat<f64>,
        cross_added: &DMatrix<f64>,
        new_kmat: &DMatrix<f64>,
        new: &RefPoints,
        n: usize,
    ) -> Result<()> {
        let Some((x_old, l22)) = &self.ext else {
            return self.extend(cross_prior, new_kmat, new, n);
        };
        let mut x_new = cross_prior.clone();
        let par = par_for(x_new.nrows());
        solve_lower_triangular_in_place(Mat::as_ref(&self.prior), x_new.as_mut(), par);
        let mut y = cross_block(cross_added, n);
        matmul(
            y.as_mut(),
            Accum::Add,
            x_old.transpose(),
            x_new.as_ref(),
            -1.0,
            Par::Seq,
        );
        solve_lower_triangular_in_place(l22.as_ref(), y.as_mut(), Par::Seq);
        let mut s = system_block(new_kmat, &new.covariances, n, self.lambda);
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
        let l33 = cholesky(s, "the Schur complement of the inserted points")?;
        let (na, nb) = (l22.nrows(), l33.nrows());
        let np = x_old.nrows();
        let x = Mat::<f64>::from_fn(np, na + nb, |i, j| {
            if j < na {
                x_old[(i, j)]
            } else {
                x_new[(i, j - na)]
            }
        });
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
    fn forward(&self, rhs: &mut Mat<f64>) {
        let np = Mat::nrows(&self.prior);
        let par = par_for(rhs.nrows());
        let (mut top, mut bottom) = rhs.as_mut().split_at_row_mut(np);
        solve_lower_triangular_in_place(Mat::as_ref(&self.prior), top.rb_mut(), par);
        if let Some((x, l22)) = &self.ext {
            matmul(
                bottom.rb_mut(),
                Accum::Add,
                x.transpose(),
                top.rb(),
                -1.0,
                par,
            );
            solve_lower_triangular_in_place(l22.as_ref(), bottom.rb_mut(), par);
        }
    }

    /// Backward solve with the transposed full factor, in place.
    fn backward(&self, rhs: &mut Mat<f64>) {
        let np = Mat::nrows(&self.prior);
        let par = par_for(rhs.nrows());
        let (mut top, mut bottom) = rhs.as_mut().split_at_row_mut(np);
        if let Some((x, l22)) = &self.ext {
            solve_upper_triangular_in_place(l22.transpose(), bottom.rb_mut(), par);
            matmul(top.rb_mut(), Accum::Add, x.as_ref(), bottom.rb(), -1.0, par);
        }
        solve_upper_triangular_in_place(Mat::as_ref(&self.prior).transpose(), top.rb_mut(), par);
    }
}

impl Kmp {
    /// Fits a KMP to the reference points (typically GMR's output).
    pub fn fit(params: KmpParams, reference: RefPoints) -> Result<Self> {
        without_subnormals(|| {
            params.validate()?;
            if reference.is_empty() || reference.inputs.ncols() == 0 || reference.means.ncols() == 0
            {
                return Err(Error::shape(
                    "reference",
                    "N >= 1 points with b >= 1 inputs and n >= 1 outputs",
                    format!(
                        "inputs {:?}, means {:?}",
                        reference.inputs.shape(),
                        reference.means.shape()
                    ),
                ));
            }
            check_system_size(reference.len(), reference.means.ncols())?;
            reference.validate("reference", None, None)?;
            let sigma_f2 = match params.sigma_f2 {
                KernelVariance::Fixed(v) => v,
                KernelVariance::MeanSquaredOutput => {
                    (reference.means.iter().map(|v| v * v).sum::<f64>()
                        / reference.means.len() as f64)
                        .max(1e-12)
                }
            };
            let r = match params.r {
                KernelScale::Fixed(v) => v,
                KernelScale::FromSpacing => {
                    let n = reference.len();
                    let mean_step = if n > 1 {
                        (1..n)
                            .map(|i| (reference.inputs.row(i) - reference.inputs.row(i - 1)).norm())
                            .sum::<f64>()
                            / (n - 1) as f64
                    } else {
                        0.0
                    };
                    if mean_step.is_nan() || mean_step <= 0.0 {
                        return Err(Error::param(
                            "r",
                            "cannot derive r from the spacing of identical or single reference inputs; give r explicitly",
                        ));
                    }
                    let ell = 5.0 * mean_step;
                    1.0 / (2.0 * ell * ell)
                }
            };
            let (b, n) = (reference.inputs.ncols(), reference.means.ncols());
            let mut kmp = Self {
                params,
                sigma_f2,
                r,
                added: RefPoints::empty(b, n),
                mean_factor: Factor {
                    lambda: params.lambda,
                    prior: Arc::new(Mat::zeros(0, 0)),
                    ext: None,
                },
                cov_factor: OnceLock::new(),
                alpha: DMatrix::zeros(0, 0),
                prior_alpha: DMatrix::zeros(0, 0),
                prior: reference,
            };
            kmp.refactor_prior()?;
            Ok(kmp)
        })
    }

    fn refactor_prior(&mut self) -> Result<()> {
        let n = self.output_dim();
        let kmat = kernel_matrix(
            self.sigma_f2,
            self.r,
            &self.prior.inputs,
            &self.prior.inputs,
        );
        self.mean_factor = Factor::new(&kmat, &self.prior, n, self.params.lambda)?;
        self.cov_factor = OnceLock::new();
        self.alpha = solve_alpha(&self.mean_factor, &self.prior, &self.added);
        self.prior_alpha = self.alpha.clone();
        Ok(())
    }

    /// The factor the covariance uses: the mean's when $\lambda_c = \lambda$, else the
    /// $\lambda_c$ factor (built once, on first use, with the inserted points).
    fn covariance_factor(&self) -> Result<&Factor> {
        if self.params.lambda_c == self.params.lambda {
            return Ok(&self.mean_factor);
        }
        if let Some(f) = self.cov_factor.get() {
            return Ok(f);
        }
        let n = self.output_dim();
        let kmat = kernel_matrix(
            self.sigma_f2,
            self.r,
            &self.prior.inputs,
            &self.prior.inputs,
        );
        let mut f = Factor::new(&kmat, &self.prior, n, self.params.lambda_c)?;
        if !self.added.is_empty() {
            let (cross, added_k) = self.extension_blocks(&self.added);
            f.extend(&cross, &added_k, &self.added, n)?;
        }
        Ok(self.cov_factor.get_or_init(|| f))
    }

    /// Cross block and inserted block of the kernel for the inserted points `all`.
    fn extension_blocks(&self, all: &RefPoints) -> (Mat<f64>, DMatrix<f64>) {
        let cross_k = kernel_matrix(self.sigma_f2, self.r, &self.prior.inputs, &all.inputs);
        let added_k = kernel_matrix(self.sigma_f2, self.r, &all.inputs, &all.inputs);
        (cross_block(&cross_k, self.output_dim()), added_k)
    }

    /// Inserts desired points (start/via/end) with their covariances. In append mode the
    /// stored factor is extended by a block (the prior is not refactored); points added by
    /// earlier calls are kept.
    pub fn add_points(&mut self, points: RefPoints) -> Result<()> {
        without_subnormals(|| {
            points.validate("points", Some(self.input_dim()), Some(self.output_dim()))?;
            if points.is_empty() {
                return Ok(());
            }
            match self.params.insert_mode {
                InsertMode::Append => self.append_points(points),
                InsertMode::ReplaceNearest => {
                    let mut prior = self.prior.clone();
                    for i in 0..points.len() {
                        let target = points.inputs.row(i);
                        let nearest = (0..prior.len())
                            .min_by(|&a, &b| {
                                let da = (prior.inputs.row(a) - target).norm();
                                let db = (prior.inputs.row(b) - target).norm();
                                da.total_cmp(&db)
                            })
                            .expect("non-empty prior");
                        prior.inputs.set_row(nearest, &target);
                        prior.means.set_row(nearest, &points.means.row(i));
                        prior.covariances[nearest] = points.covariances[i].clone();
                    }
                    let old = std::mem::replace(&mut self.prior, prior);
                    if let Err(e) = self.refactor_prior() {
                        self.prior = old;
                        self.refactor_prior()?;
                        return Err(e);
                    }
                    Ok(())
                }
            }
        })
    }

    /// Append mode: the factor grows by the block of `points` alone (see `Factor::append`);
    /// on an error `self` is unchanged.
    fn append_points(&mut self, points: RefPoints) -> Result<()> {
        let mut all = self.added.clone();
        all.inputs = vstack(&all.inputs, &points.inputs);
        all.means = vstack(&all.means, &points.means);
        all.covariances.extend(points.covariances.iter().cloned());
        check_system_size(self.prior.len() + all.len(), self.output_dim())?;
        let n = self.output_dim();
        let (cross_prior, new_kmat) = self.extension_blocks(&points);
        let cross_added = kernel_matrix(self.sigma_f2, self.r, &self.added.inputs, &points.inputs);
        let mut factor = self.mean_factor.clone();
        factor.append(&cross_prior, &cross_added, &new_kmat, &points, n)?;
        self.alpha = solve_alpha(&factor, &self.prior, &all);
        self.mean_factor = factor;
        self.cov_factor = OnceLock::new();
        self.added = all;
        Ok(())
    }

    /// The mean factor and α with the inserted points `all` (in place of the current ones).
    fn extended(&self, all: &RefPoints) -> Result<(Factor, DMatrix<f64>)> {
        let (cross, added_k) = self.extension_blocks(all);
        let mut f = Factor {
            lambda: self.mean_factor.lambda,
            prior: Arc::clone(&self.mean_factor.prior),
            ext: None,
        };
        f.extend(&cross, &added_k, all, self.output_dim())?;
        let alpha = solve_alpha(&f, &self.prior, all);
        Ok((f, alpha))
    }

    /// Mean prediction at `queries` with `points` inserted (appended after any inserted
    /// already), leaving `self` as it is: the prior's factor is shared, only the extension is
    /// computed. In replace mode this falls back to an adapted copy.
    pub fn predict_mean_with(
        &self,
        points: &RefPoints,
        queries: &DMatrix<f64>,
    ) -> Result<DMatrix<f64>> {
        without_subnormals(|| {
            points.validate("points", Some(self.input_dim()), Some(self.output_dim()))?;
            self.check_queries(queries)?;
            if points.is_empty() {
                return self.predict_mean(queries);
            }
            if self.params.insert_mode == InsertMode::ReplaceNearest {
                let mut copy = self.clone();
                copy.add_points(points.clone())?;
                return copy.predict_mean(queries);
            }
            let mut all = self.added.clone();
            all.inputs = vstack(&all.inputs, &points.inputs);
            all.means = vstack(&all.means, &points.means);
            all.covariances.extend(points.covariances.iter().cloned());
            check_system_size(self.prior.len() + all.len(), self.output_dim())?;
            let (_, alpha) = self.extended(&all)?;
            let inputs = vstack(&self.prior.inputs, &all.inputs);
            Ok(kernel_times(
                self.sigma_f2,
                self.r,
                queries,
                &inputs,
                &alpha,
            ))
        })
    }

    /// Removes every inserted point; the prior factor is reused as it is (append mode). In
    /// replace mode the prior itself was modified and stays so.
    pub fn clear_points(&mut self) {
        if self.added.is_empty() {
            return;
        }
        self.added = RefPoints::empty(self.input_dim(), self.output_dim());
        self.mean_factor.ext = None;
        self.cov_factor = OnceLock::new();
        self.alpha = self.prior_alpha.clone();
    }

    fn all_inputs(&self) -> DMatrix<f64> {
        vstack(&self.prior.inputs, &self.added.inputs)
    }

    fn check_queries(&self, queries: &DMatrix<f64>) -> Result<()> {
        if queries.ncols() != self.input_dim() {
            return Err(Error::shape(
                "queries",
                format!("(Q, {})", self.input_dim()),
                format!("{:?}", queries.shape()),
            ));
        }
        check_finite("queries", queries.iter())
    }

    /// Mean prediction (eq. 11) at `queries` (`[Q, b]`), `[Q, n]`.
    pub fn predict_mean(&self, queries: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        without_subnormals(|| {
            self.check_queries(queries)?;
            let mean = kernel_times(
                self.sigma_f2,
                self.r,
                queries,
                &self.all_inputs(),
                &self.alpha,
            );
            check_result("KMP mean", mean.iter())?;
            Ok(mean)
        })
    }

    /// Mean and covariance at `queries`: `([Q, n], Q × n×n)`.
    pub fn predict(&self, queries: &DMatrix<f64>) -> Result<(DMatrix<f64>, Vec<DMatrix<f64>>)> {
        without_subnormals(|| {
            let mean = self.predict_mean(queries)?;
            let n = self.output_dim();
            let inputs = self.all_inputs();
            let total = inputs.nrows();
            let q = queries.nrows();
            let ks = kernel_matrix(self.sigma_f2, self.r, &inputs, queries);
            let mut y = cross_block(&ks, n);
            let factor = self.covariance_factor()?;
            factor.forward(&mut y);
            let scale = total as f64 / self.params.lambda_c;
            check_result("KMP covariance scale N / lambda_c", [scale].iter())?;
            let covs = (0..q)
                .map(|t| {
                    let yt = y.as_ref().subcols(t * n, n);
                    let mut g = Mat::<f64>::zeros(n, n);
                    matmul(
                        g.as_mut(),
                        Accum::Replace,
                        yt.transpose(),
                        yt,
                        1.0,
                        Par::Seq,
                    );
                    DMatrix::from_fn(n, n, |i, j| {
                        let kd = if i == j { self.sigma_f2 } else { 0.0 };
                        scale * (kd - 0.5 * (g[(i, j)] + g[(j, i)]))
                    })
                })
                .collect::<Vec<_>>();
            check_result("KMP covariance", covs.iter().flat_map(|c| c.iter()))?;
            check_result("KMP mean", mean.iter())?;
            Ok((mean, covs))
        })
    }

    pub fn input_dim(&self) -> usize {
        self.prior.inputs.ncols()
    }
    pub fn output_dim(&self) -> usize {
        self.prior.means.ncols()
    }
    /// Effective $\sigma_f^2$ (resolved from the data when not fixed).
    pub fn sigma_f2(&self) -> f64 {
        self.sigma_f2
    }
    /// Effective $r$.
    pub fn r(&self) -> f64 {
        self.r
    }
    pub fn params(&self) -> &KmpParams {
        &self.params
    }
    /// Replaces the recorded parameters without refitting (used when loading a file whose
    /// data-derived kernel values were resolved).
    pub(crate) fn set_params(&mut self, params: KmpParams) {
        self.params = params;
    }
    pub fn reference(&self) -> &RefPoints {
        &self.prior
    }
    pub fn added_points(&self) -> &RefPoints {
        &self.added
    }
    /// Number of reference points, inserted ones included.
    pub fn len(&self) -> usize {
        self.prior.len() + self.added.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

fn vstack(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let cols = a.ncols().max(b.ncols());
    DMatrix::from_fn(a.nrows() + b.nrows(), cols, |i, j| {
        if i < a.nrows() {
            a[(i, j)]
        } else {
            b[(i - a.nrows(), j)]
        }
    })
}

/// Full refit used by tests and benchmarks: factors $K + \lambda\Sigma$ over all points at once.
#[doc(hidden)]
pub fn refit_all(params: KmpParams, kmp: &Kmp) -> Result<Kmp> {
    let mut all = kmp.prior.clone();
    all.inputs = vstack(&all.inputs, &kmp.added.inputs);
    all.means = vstack(&all.means, &kmp.added.means);
    all.covariances
        .extend(kmp.added.covariances.iter().cloned());
    let params = params
        .sigma_f2(KernelVariance::Fixed(kmp.sigma_f2))
        .r(KernelScale::Fixed(kmp.r));
    Kmp::fit(params, all)
}

/// Column vector helper for callers building single points.
#[cfg(test)]
mod tests {
    use super::*;

    fn reference(t: usize) -> RefPoints {
        let inputs = DMatrix::from_fn(t, 1, |i, _| i as f64 / (t - 1) as f64);
        let means = DMatrix::from_fn(t, 2, |i, c| {
            let x = i as f64 / (t - 1) as f64;
            if c == 0 {
                (3.0 * x).sin()
            } else {
                x * x + 1.0
            }
        });
        let covariances = (0..t)
            .map(|_| DMatrix::from_row_slice(2, 2, &[0.1, 0.02, 0.02, 0.05]))
            .collect();
        RefPoints {
            inputs,
            means,
            covariances,
        }
    }

    fn via(x: f64, y: [f64; 2]) -> RefPoints {
        RefPoints {
            inputs: DMatrix::from_row_slice(1, 1, &[x]),
            means: DMatrix::from_row_slice(1, 2, &y),
            covariances: vec![DMatrix::identity(2, 2) * 1e-6],
        }
    }

    #[test]
    fn fast_exponential_is_within_two_ulp_of_libm() {
        let mut worst: f64 = 0.0;
        for i in 0..200_000 {
            let x = -300.0 * (i as f64 / 200_000.0).powi(2);
            let (a, b) = (exp_nonpositive(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst <= 2.0 * f64::EPSILON, "relative error {worst:e}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-300.5), 0.0);
        assert_eq!(exp_nonpositive(f64::NEG_INFINITY), 0.0);
    }

    #[test]
    fn points_appended_decision_by_decision_equal_one_insertion_and_a_refit() {
        let params = KmpParams::paper(20.0).lambda_c(5.0);
        let base = Kmp::fit(params, reference(50)).unwrap();
        let q = DMatrix::from_fn(41, 1, |i, _| i as f64 / 40.0);
        let decisions: Vec<RefPoints> = (0..6)
            .map(|d| via(0.1 + 0.15 * d as f64, [d as f64 - 2.0, 0.5 * d as f64]))
            .collect();
        let mut incremental = base.clone();
        let mut all = RefPoints::empty(1, 2);
        for points in &decisions {
            incremental.add_points(points.clone()).unwrap();
            all.inputs = vstack(&all.inputs, &points.inputs);
            all.means = vstack(&all.means, &points.means);
            all.covariances.extend(points.covariances.iter().cloned());
        }
        let mut at_once = base.clone();
        at_once.add_points(all).unwrap();
        let refit = refit_all(params, &incremental).unwrap();
        let (m_inc, c_inc) = incremental.predict(&q).unwrap();
        let (m_one, _) = at_once.predict(&q).unwrap();
        let (m_ref, c_ref) = refit.predict(&q).unwrap();
        assert!((&m_inc - &m_one).amax() <= 1e-9 * m_one.amax());
        assert!((&m_inc - &m_ref).amax() <= 1e-7 * m_ref.amax());
        for (a, b) in c_inc.iter().zip(&c_ref) {
            assert!((a - b).amax() < 1e-8, "{a} vs {b}");
        }
        // The stored extension holds every point once, in insertion order.
        let (x, l22) = incremental.mean_factor.ext.as_ref().unwrap();
        assert_eq!((x.ncols(), l22.nrows()), (12, 12));
    }

    #[test]
    fn a_failed_append_leaves_the_kmp_as_it_was() {
        let mut kmp = Kmp::fit(KmpParams::paper(20.0), reference(30)).unwrap();
        kmp.add_points(via(0.5, [1.0, 1.0])).unwrap();
        let q = DMatrix::from_fn(9, 1, |i, _| i as f64 / 8.0);
        let before = kmp.predict_mean(&q).unwrap();
        let mut bad = via(0.5, [1.0, 1.0]);
        bad.covariances[0] = DMatrix::identity(2, 2) * -1.0;
        assert!(kmp.add_points(bad).is_err());
        assert_eq!(kmp.predict_mean(&q).unwrap(), before);
        assert_eq!(kmp.added.len(), 1);
    }

    #[test]
    fn pure_adapted_prediction_equals_adapt_then_predict() {
        let mut kmp = Kmp::fit(KmpParams::paper(20.0), reference(60)).unwrap();
        let q = DMatrix::from_fn(97, 1, |i, _| i as f64 / 96.0);
        let before = kmp.predict_mean(&q).unwrap();
        let pure = kmp.predict_mean_with(&via(0.37, [2.0, -1.0]), &q).unwrap();
        assert_eq!(kmp.predict_mean(&q).unwrap(), before, "the KMP was changed");
        kmp.add_points(via(0.37, [2.0, -1.0])).unwrap();
        let stateful = kmp.predict_mean(&q).unwrap();
        assert!((pure - &stateful).amax() <= 1e-12 * stateful.amax());
        kmp.clear_points();
        assert_eq!(
            kmp.predict_mean(&q).unwrap(),
            before,
            "clearing restores the prior α"
        );
    }

    #[test]
    fn covariance_factor_is_built_on_first_use_only() {
        let params = KmpParams::paper(20.0).lambda_c(5.0);
        let mut kmp = Kmp::fit(params, reference(40)).unwrap();
        let q = DMatrix::from_fn(5, 1, |i, _| i as f64 / 4.0);
        kmp.predict_mean(&q).unwrap();
        assert!(
            kmp.cov_factor.get().is_none(),
            "a mean-only user paid for the λc factor"
        );
        let (_, c1) = kmp.predict(&q).unwrap();
        assert!(kmp.cov_factor.get().is_some());
        kmp.add_points(via(0.5, [0.0, 1.0])).unwrap();
        assert!(
            kmp.cov_factor.get().is_none(),
            "inserting points invalidates it"
        );
        let (_, c2) = kmp.predict(&q).unwrap();
        // Against a refit from scratch with the points as reference points.
        let refit = refit_all(params, &kmp).unwrap();
        let (_, c3) = refit.predict(&q).unwrap();
        for (a, b) in c2.iter().zip(&c3) {
            assert!((a - b).amax() < 1e-8, "{a} vs {b}");
        }
        assert!(
            c1[2][(0, 0)] > c2[2][(0, 0)],
            "a tight via-point lowers the variance there"
        );
    }

    #[test]
    fn passes_through_tight_via_point() {
        let mut kmp = Kmp::fit(KmpParams::paper(20.0), reference(50)).unwrap();
        kmp.add_points(via(0.37, [2.0, -1.0])).unwrap();
        let p = kmp
            .predict_mean(&DMatrix::from_row_slice(1, 1, &[0.37]))
            .unwrap();
        assert!(
            (p[(0, 0)] - 2.0).abs() < 1e-3 && (p[(0, 1)] + 1.0).abs() < 1e-3,
            "{p}"
        );
    }

    #[test]
    fn extension_matches_refit_and_clear_restores_prior() {
        let params = KmpParams::paper(20.0).lambda_c(5.0);
        let mut kmp = Kmp::fit(params, reference(40)).unwrap();
        let q = DMatrix::from_fn(17, 1, |i, _| i as f64 / 16.0);
        let (prior_mean, prior_cov) = kmp.predict(&q).unwrap();
        kmp.add_points(via(0.2, [1.0, 0.0])).unwrap();
        kmp.add_points(via(0.8, [0.0, 3.0])).unwrap();
        let refit = refit_all(params, &kmp).unwrap();
        let (a, ac) = kmp.predict(&q).unwrap();
        let (b, bc) = refit.predict(&q).unwrap();
        assert!((&a - &b).norm() <= 1e-8 * b.norm());
        for (x, y) in ac.iter().zip(&bc) {
            assert!((x - y).norm() <= 1e-8 * y.norm().max(1e-12));
        }
        kmp.clear_points();
        let (c, cc) = kmp.predict(&q).unwrap();
        assert!((&c - &prior_mean).norm() < 1e-12);
        assert!((&cc[3] - &prior_cov[3]).norm() < 1e-12);
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(matches!(
            Kmp::fit(KmpParams::paper(20.0).lambda(0.0), reference(5)),
            Err(Error::InvalidParameter { .. })
        ));
        let mut bad = reference(5);
        bad.means[(2, 1)] = f64::NAN;
        assert!(matches!(
            Kmp::fit(KmpParams::new(), bad),
            Err(Error::NonFinite { .. })
        ));
    }
}

/// How this process runs the KMP numerics: the instruction set of the kernel loops (`pulp`'s
/// run-time dispatch), the threads faer may use for systems of ≥ 2048 rows, and whether
/// subnormals are flushed (see `numerics::without_subnormals`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NumericsInfo {
    /// `"x86-64-v3 (AVX2, FMA)"` or `"scalar"`.
    pub kernel_simd: &'static str,
    /// Threads of faer's dense algebra (1 in a forked child, see [`Kmp`]).
    pub threads: usize,
    /// True where KMP flushes subnormals to zero (x86-64).
    pub subnormals_flushed: bool,
}

/// See [`NumericsInfo`].
pub fn numerics_info() -> NumericsInfo {
    let kernel_simd = match pulp::Arch::new() {
        pulp::Arch::Scalar => "scalar",
        #[cfg(target_arch = "x86_64")]
        pulp::Arch::V3(_) => "x86-64-v3 (AVX2, FMA)",
        #[allow(unreachable_patterns)]
        _ => "other",
    };
    let threads = match par() {
        Par::Seq => 1,
        Par::Rayon(n) => n.get(),
    };
    NumericsInfo {
        kernel_simd,
        threads,
        subnormals_flushed: cfg!(target_arch = "x86_64"),
    }
}
