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
//! $X$ is formed as $L^{-1}B$ with $L^{-1}$ stored once per prior: the kernel's short reach
//! leaves most entries of $B$ below $e^{-46}\sigma_f^2$, so only the columns of $L^{-1}$ that
//! $B$ reaches are read, instead of a substitution through the whole factor per column
//! (1.5–1.8× faster per closed-loop decision). Where $L^{-1}$ is not accurate enough for the
//! points inserted (an ill-conditioned prior, or points that leave little conditional
//! variance), the substitution is used instead (`SPARSE_PRODUCT_TOLERANCE`).
//!
//! The dense factorisation and triangular solves use faer (blocked, multithreaded):
//! nalgebra's unblocked Cholesky is ~20× slower than OpenBLAS at $nN = 6000$.

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_inverse::invert_lower_triangular;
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

/// The prior's factor $L$ ($LL^\top = K + \lambda\Sigma$ over the prior points) and,
/// formed on the first extension, $L^{-1}$ with the estimate of its error (both lower
/// triangular, `[nN, nN]`). Shared (`Arc`) by every adapted copy of a KMP, so that a copy
/// costs only its extension.
#[derive(Debug)]
struct PriorSystem {
    factor: Mat<f64>,
    lower_inverse: OnceLock<LowerInverse>,
}

/// $\hat L^{-1}$ and $\epsilon \ge \|\hat L^{-1}L - I\|$ estimated on fixed probe vectors: a
/// product $\hat L^{-1}B$ is $X + EX$ with $\|E\| \approx \epsilon$.
#[derive(Debug)]
struct LowerInverse {
    matrix: Mat<f64>,
    error: f64,
}

/// Probe vectors of the inverse's error estimate, and the margin it is multiplied by (a few
/// probes see a fraction of $\|E\|_2$).
const INVERSE_PROBES: usize = 4;
const INVERSE_ERROR_MARGIN: f64 = 10.0;

/// The sparse product stands in for the substitution only where its estimated effect on the
/// Schur complement, $\epsilon \max_j B_{jj}/S_{jj}$, stays below this: the inserted points'
/// solve then agrees with the substitution to about this relative error (tested at
/// $10^{-12}$), and an ill-conditioned prior or a via-point that leaves little variance
/// falls back to the substitution.
const SPARSE_PRODUCT_TOLERANCE: f64 = 1e-10;

/// Priors with more rows than this never store $L^{-1}$ (32 MiB at this size).
const SPARSE_MAX_ROWS: usize = 2048;

impl PriorSystem {
    fn new(factor: Mat<f64>) -> Self {
        Self {
            factor,
            lower_inverse: OnceLock::new(),
        }
    }

    fn lower_inverse(&self) -> &LowerInverse {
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
                matrix: inv,
                error: INVERSE_ERROR_MARGIN * error,
            }
        })
    }
}

/// $X = L^{-1}B$ by blocks of columns, one per insertion.
type XBlocks = Vec<Arc<Mat<f64>>>;

/// A lower factor of $K + \lambda\Sigma$ over prior and inserted points. The prior's factor
/// is shared (`Arc`): an adapted copy costs only its extension.
#[derive(Debug, Clone)]
struct Factor {
    lambda: f64,
    prior: Arc<PriorSystem>,
    /// `X` (by blocks of columns, one per insertion: an append shares the earlier blocks
    /// instead of copying them) and `L22` for the inserted points.
    ext: Option<(XBlocks, Mat<f64>)>,
}

/// Kernel exponents below this leave their entry out of the cross block $B$ when it is
/// multiplied by $L^{-1}$ ($e^{-46} \approx 10^{-20}$ of $\sigma_f^2$: far below the rounding
/// of the solves, tested against the dense substitution at $10^{-12}$ relative). With the
/// kernel's short reach most prior points then drop out of a via-point's column.
const CROSS_KERNEL_EXPONENT_CUTOFF: f64 = -46.0;

/// The cross block $B = k(\xi_{\text{prior}}, \tilde\xi) \otimes I_n$ kept sparse: for each
/// inserted point the kernel values ($\sigma_f^2$ included) of the prior points within reach.
#[derive(Debug, Clone)]
struct SparseCross {
    /// `[k][N]`: every kernel value, for the substitution.
    full: Vec<Vec<f64>>,
    /// `[k][N]`: 0 where below the cutoff, for the sparse product.
    weights: Vec<Vec<f64>>,
    /// The prior points with any weight above the cutoff, ascending.
    active: Vec<usize>,
}

impl SparseCross {
    fn new(sigma_f2: f64, r: f64, prior: &DMatrix<f64>, points: &DMatrix<f64>) -> Self {
        let rows: Vec<Vec<f64>> = (0..prior.nrows()).map(|i| row(prior, i)).collect();
        let mut active = vec![false; prior.nrows()];
        let mut full = Vec::with_capacity(points.nrows());
        let mut weights = Vec::with_capacity(points.nrows());
        for v in 0..points.nrows() {
            let pv = row(points, v);
            let (mut f, mut w) = (vec![0.0; rows.len()], vec![0.0; rows.len()]);
            for (i, pi) in rows.iter().enumerate() {
                // The same kernel (and rounding) as `kernel_matrix`.
                f[i] = kernel(sigma_f2, r, pi, &pv);
                let d2: f64 = pi.iter().zip(&pv).map(|(a, b)| (a - b) * (a - b)).sum();
                if -r * d2 >= CROSS_KERNEL_EXPONENT_CUTOFF {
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

    fn points(&self) -> usize {
        self.weights.len()
    }

    /// The dense block $B$, `[nN, nk]`.
    fn dense(&self, n: usize) -> Mat<f64> {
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
struct LowerInverseTimesCross<'a> {
    lower_inverse: &'a Mat<f64>,
    cross: &'a SparseCross,
    n: usize,
    x: &'a mut Mat<f64>,
}

impl pulp::WithSimd for LowerInverseTimesCross<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let rows = self.lower_inverse.nrows();
        for &i in &self.cross.active {
            for c in 0..self.n {
                let j = i * self.n + c;
                let src = &self
                    .lower_inverse
                    .col(j)
                    .try_as_col_major()
                    .expect("faer columns are contiguous")
                    .as_slice()[j..rows];
                for (v, w) in self.cross.weights.iter().enumerate() {
                    let wv = w[i];
                    if wv == 0.0 {
                        continue;
                    }
                    let dst = self
                        .x
                        .col_mut(v * self.n + c)
                        .try_as_col_major_mut()
                        .expect("faer columns are contiguous");
                    for (d, &s) in dst.as_slice_mut()[j..rows].iter_mut().zip(src) {
                        *d += wv * s;
                    }
                }
            }
        }
    }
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
    /// Its prior part, kept while points are inserted and cleared.
    cov_prior: OnceLock<Factor>,
    /// $L^{-1}\mu$ over the prior points (see [`prior_forward`]).
    prior_z: Mat<f64>,
    /// Columns inserted by `add_points` since the fit, copied with the KMP: past
    /// [`Kmp::sparse_extension`]'s threshold the extensions read a stored $L^{-1}$.
    extended_columns: usize,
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

/// $z_1 = L^{-1}\mu_1$ over the prior points, `[nN, 1]`: the forward half of every $\alpha$
/// solve, the same for every set of inserted points.
fn prior_forward(factor: &Factor, prior: &RefPoints) -> Mat<f64> {
    let n = prior.means.ncols();
    let mut z = Mat::<f64>::from_fn(prior.len() * n, 1, |r, _| prior.means[(r / n, r % n)]);
    let par = par_for(z.nrows());
    solve_lower_triangular_in_place(factor.prior.factor.as_ref(), z.as_mut(), par);
    z
}

/// $\alpha = (K + \lambda\Sigma)^{-1}\mu$ over `prior` then `added`, `[N_total, n]`, from the
/// prior's forward half `prior_z` ([`prior_forward`]).
fn solve_alpha(factor: &Factor, prior_z: &Mat<f64>, added: &RefPoints, n: usize) -> DMatrix<f64> {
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
            prior: Arc::new(PriorSystem::new(cholesky(a, "K + lambda*Sigma")?)),
            ext: None,
        })
    }

    /// The same prior without inserted points.
    fn prior_only(&self) -> Self {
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
    fn lower_inverse_times(&self, cross: &SparseCross, n: usize) -> (Mat<f64>, f64) {
        let lower_inverse = self.prior.lower_inverse();
        let mut x = Mat::<f64>::zeros(lower_inverse.matrix.nrows(), cross.points() * n);
        pulp::Arch::new().dispatch(LowerInverseTimesCross {
            lower_inverse: &lower_inverse.matrix,
            cross,
            n,
            x: &mut x,
        });
        (x, lower_inverse.error)
    }

    /// $X = L^{-1}B$ by forward substitution through the whole prior factor (the reference).
    fn substitution(&self, cross: &SparseCross, n: usize) -> Mat<f64> {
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
    fn solve_cross<T>(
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
        let sparse = sparse && !tests::FORCE_SUBSTITUTION.with(|f| f.get());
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
            tests::SPARSE_PRODUCTS.with(|c| c.set(c.get() + 1));
            return Ok((x, l, extra));
        }
        reference()
    }

    /// Replaces the inserted points by `added`; `sparse`: see [`Factor::solve_cross`].
    fn extend(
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
    fn append(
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
    fn forward(&self, rhs: &mut Mat<f64>) {
        let np = self.prior.factor.nrows();
        let par = par_for(rhs.nrows());
        let (mut top, bottom) = rhs.as_mut().split_at_row_mut(np);
        solve_lower_triangular_in_place(self.prior.factor.as_ref(), top.rb_mut(), par);
        self.forward_inserted(top.rb(), bottom, par);
    }

    /// The inserted rows of [`Factor::forward`], given the prior's rows `top` already solved:
    /// $z_2 = L_{22}^{-1}(b_2 - X^\top z_1)$.
    fn forward_inserted(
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
    fn backward(&self, rhs: &mut Mat<f64>) {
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
        solve_upper_triangular_in_place(self.prior.factor.transpose(), top.rb_mut(), par);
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
                    prior: Arc::new(PriorSystem::new(Mat::zeros(0, 0))),
                    ext: None,
                },
                cov_factor: OnceLock::new(),
                cov_prior: OnceLock::new(),
                prior_z: Mat::zeros(0, 0),
                extended_columns: 0,
                alpha: DMatrix::zeros(0, 0),
                prior_alpha: DMatrix::zeros(0, 0),
                prior: reference,
            };
            kmp.refactor_prior()?;
            Ok(kmp)
        })
    }

    fn refactor_prior(&mut self) -> Result<()> {
        self.extended_columns = 0; // a new prior: its L⁻¹ is not formed yet
        let n = self.output_dim();
        let kmat = kernel_matrix(
            self.sigma_f2,
            self.r,
            &self.prior.inputs,
            &self.prior.inputs,
        );
        let mut factor = Factor::new(&kmat, &self.prior, n, self.params.lambda)?;
        let prior_z = prior_forward(&factor, &self.prior);
        let prior_alpha = solve_alpha(&factor, &prior_z, &RefPoints::empty(self.input_dim(), n), n);
        let alpha = if self.added.is_empty() {
            prior_alpha.clone()
        } else {
            let (cross, added_k) = self.extension_blocks(&self.added);
            factor.extend(&cross, &added_k, &self.added, n, false)?;
            solve_alpha(&factor, &prior_z, &self.added, n)
        };
        self.mean_factor = factor;
        self.cov_factor = OnceLock::new();
        self.cov_prior = OnceLock::new();
        self.prior_z = prior_z;
        self.prior_alpha = prior_alpha;
        self.alpha = alpha;
        Ok(())
    }

    /// Whether extensions form $X$ from a stored $L^{-1}$ ([`Factor::solve_cross`]): once
    /// this KMP has inserted as many columns as a third of the prior's rows (the
    /// substitutions so far then cost about half of what forming $L^{-1}$ does, so a
    /// closed-loop caller amortises it within a few episodes, and a one-off adaptation never
    /// pays for it), and only for priors up to [`SPARSE_MAX_ROWS`] rows (its memory). A
    /// decision of this KMP's own history, copied with it: results do not depend on what
    /// other copies sharing the prior did, or when.
    fn sparse_extension(&self) -> bool {
        let rows = self.mean_factor.prior.factor.nrows();
        rows <= SPARSE_MAX_ROWS && 3 * self.extended_columns >= rows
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
        let prior = match self.cov_prior.get() {
            Some(f) => f,
            None => {
                let kmat = kernel_matrix(
                    self.sigma_f2,
                    self.r,
                    &self.prior.inputs,
                    &self.prior.inputs,
                );
                let f = Factor::new(&kmat, &self.prior, n, self.params.lambda_c)?;
                self.cov_prior.get_or_init(|| f)
            }
        };
        let mut f = prior.prior_only();
        if !self.added.is_empty() {
            let (cross, added_k) = self.extension_blocks(&self.added);
            f.extend(&cross, &added_k, &self.added, n, false)?;
        }
        Ok(self.cov_factor.get_or_init(|| f))
    }

    /// Cross block and inserted block of the kernel for the inserted points `all`.
    fn extension_blocks(&self, all: &RefPoints) -> (SparseCross, DMatrix<f64>) {
        let cross = SparseCross::new(self.sigma_f2, self.r, &self.prior.inputs, &all.inputs);
        let added_k = kernel_matrix(self.sigma_f2, self.r, &all.inputs, &all.inputs);
        (cross, added_k)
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
        let sparse = self.sparse_extension();
        factor.append(&cross_prior, &cross_added, &new_kmat, &points, n, sparse)?;
        self.extended_columns += points.len() * n;
        self.alpha = solve_alpha(&factor, &self.prior_z, &all, n);
        self.mean_factor = factor;
        self.cov_factor = OnceLock::new();
        self.added = all;
        Ok(())
    }

    /// The mean factor and α with the inserted points `all` (in place of the current ones).
    fn extended(&self, all: &RefPoints) -> Result<(Factor, DMatrix<f64>)> {
        let (cross, added_k) = self.extension_blocks(all);
        let mut f = self.mean_factor.prior_only();
        f.extend(
            &cross,
            &added_k,
            all,
            self.output_dim(),
            self.sparse_extension(),
        )?;
        let alpha = solve_alpha(&f, &self.prior_z, all, self.output_dim());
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
    use std::cell::Cell;

    thread_local! {
        /// Makes `Factor::solve_cross` use the substitution (the reference) on this thread.
        pub(super) static FORCE_SUBSTITUTION: Cell<bool> = const { Cell::new(false) };
        /// How many extensions on this thread took the sparse product.
        pub(super) static SPARSE_PRODUCTS: Cell<usize> = const { Cell::new(0) };
    }

    /// A push-button-like prior: 200 points along a 3-D path (approach, then a dwell at the
    /// button, as the demonstrated press), 6 outputs (a Cholesky vector), the environment's
    /// kernel (5 mm) and output noise.
    fn path_prior() -> (RefPoints, KmpParams) {
        let t = 200;
        let inputs = DMatrix::from_fn(t, 3, |i, c| {
            let s = (i as f64 / 120.0).min(1.0);
            [0.4 + 0.1 * s, 0.002 * (1.0 - s), 0.4 - 0.23 * s][c]
        });
        let means = DMatrix::from_fn(t, 6, |i, c| {
            let s = i as f64 / (t - 1) as f64;
            [
                20.0 + 5.0 * s,
                3.0,
                14.0 + 2.0 * s,
                0.5 * s,
                1.0,
                18.0 - 4.0 * s,
            ][c]
        });
        let covariances = (0..t).map(|_| DMatrix::identity(6, 6) * 30.0).collect();
        let params = KmpParams::new()
            .sigma_f2(KernelVariance::Fixed(100.0))
            .r(KernelScale::Fixed(20000.0));
        (
            RefPoints {
                inputs,
                means,
                covariances,
            },
            params,
        )
    }

    /// A closed loop's decision `d`: a pin at the current path point and a via-point ahead.
    fn decision(prior: &RefPoints, d: usize) -> RefPoints {
        let (pin, ahead) = (10 + 15 * d, 22 + 15 * d);
        RefPoints {
            inputs: DMatrix::from_fn(2, 3, |r, c| prior.inputs[([pin, ahead][r], c)]),
            means: DMatrix::from_fn(2, 6, |r, c| {
                prior.means[([pin, ahead][r], c)] * (1.0 + 0.05 * (d as f64 + r as f64).sin())
            }),
            covariances: vec![
                DMatrix::identity(6, 6) * 1e-8,
                DMatrix::identity(6, 6) * 1e-6,
            ],
        }
    }

    /// Predictions after each of 11 decisions and of a pure 12th, with the error of each
    /// against a dense refit of all points (an independent factorisation).
    /// Inserts and clears `points` until the KMP has inserted a third of its prior's rows
    /// (where [`Kmp::sparse_extension`] turns on), counting nothing.
    fn warm_up(kmp: &mut Kmp, points: &RefPoints) {
        let rows = kmp.prior.len() * kmp.output_dim();
        while !kmp.sparse_extension() {
            kmp.add_points(points.clone()).unwrap();
            kmp.clear_points();
        }
        assert!(3 * kmp.extended_columns >= rows);
        SPARSE_PRODUCTS.with(|c| c.set(0));
    }

    fn decisions_then_predictions(substitution: bool) -> (Vec<DMatrix<f64>>, Vec<f64>, usize) {
        FORCE_SUBSTITUTION.with(|f| f.set(substitution));
        SPARSE_PRODUCTS.with(|c| c.set(0));
        let (prior, params) = path_prior();
        let mut kmp = Kmp::fit(params, prior.clone()).unwrap();
        warm_up(&mut kmp, &decision(&prior, 0));
        let q = DMatrix::from_fn(50, 3, |i, c| prior.inputs[(4 * i, c)] + 1e-3);
        let (mut out, mut against_refit) = (vec![], vec![]);
        for d in 0..11 {
            kmp.add_points(decision(&prior, d)).unwrap();
            let m = kmp.predict_mean(&q).unwrap();
            let refit = refit_all(params, &kmp).unwrap().predict_mean(&q).unwrap();
            against_refit.push((&refit - &m).amax() / refit.amax());
            out.push(m);
        }
        out.push(kmp.predict_mean_with(&decision(&prior, 11), &q).unwrap());
        FORCE_SUBSTITUTION.with(|f| f.set(false));
        (out, against_refit, SPARSE_PRODUCTS.with(|c| c.get()))
    }

    #[test]
    fn the_sparse_product_agrees_with_the_substitution() {
        let (fast, fast_error, products) = decisions_then_predictions(false);
        let (reference, reference_error, none) = decisions_then_predictions(true);
        assert_eq!(none, 0);
        assert!(
            products >= 7,
            "the sparse product was taken {products} of 12 times"
        );
        // While the inserted points are well apart (decisions 0–7), the two agree to
        // rounding; later pins and via-points sit on the demonstration's dwell, where both
        // differ from the dense refit by up to ~1e-7 (the conditioning), and the sparse
        // product must be no less accurate than the substitution there.
        for (d, (a, b)) in fast.iter().zip(&reference).enumerate().take(8) {
            let rel = (a - b).amax() / b.amax();
            assert!(rel <= 1e-12, "decision {d}: relative difference {rel:e}");
        }
        for (d, (f, r)) in fast_error.iter().zip(&reference_error).enumerate() {
            assert!(
                *f <= (10.0 * r).max(1e-13),
                "decision {d}: {f:e} from the refit, the substitution {r:e}"
            );
        }
    }

    #[test]
    fn a_one_off_adaptation_does_not_form_the_inverse() {
        let (prior, params) = path_prior();
        let mut kmp = Kmp::fit(params, prior.clone()).unwrap();
        SPARSE_PRODUCTS.with(|c| c.set(0));
        for d in 0..5 {
            kmp.add_points(decision(&prior, d)).unwrap();
        }
        assert_eq!(SPARSE_PRODUCTS.with(|c| c.get()), 0);
        assert!(kmp.mean_factor.prior.lower_inverse.get().is_none());
        let copy = kmp.clone();
        assert_eq!(
            copy.extended_columns, 60,
            "the history is copied with the KMP"
        );
    }

    #[test]
    fn an_ill_conditioned_prior_falls_back_to_the_substitution() {
        // 400 noise-free points on [0, 1] with a wide kernel: L⁻¹ is far from exact.
        let mut reference = reference(400);
        for c in reference.covariances.iter_mut() {
            *c = DMatrix::identity(2, 2) * 1e-10;
        }
        let params = KmpParams::paper(20.0);
        let q = DMatrix::from_fn(21, 1, |i, _| i as f64 / 20.0);
        let run = |substitution: bool| {
            FORCE_SUBSTITUTION.with(|f| f.set(substitution));
            SPARSE_PRODUCTS.with(|c| c.set(0));
            let mut kmp = Kmp::fit(params, reference.clone()).unwrap();
            warm_up(&mut kmp, &via(0.3, [1.0, 0.0]));
            kmp.add_points(via(0.5, [2.0, -1.0])).unwrap();
            let m = kmp.predict_mean(&q).unwrap();
            FORCE_SUBSTITUTION.with(|f| f.set(false));
            (m, SPARSE_PRODUCTS.with(|c| c.get()))
        };
        let ((fast, products), (exact, _)) = (run(false), run(true));
        assert_eq!(products, 0, "an inaccurate inverse was used");
        assert_eq!(fast, exact);
    }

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
        let (blocks, l22) = incremental.mean_factor.ext.as_ref().unwrap();
        let columns: usize = blocks.iter().map(|x| x.ncols()).sum();
        assert_eq!((blocks.len(), columns, l22.nrows()), (6, 12, 12));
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
