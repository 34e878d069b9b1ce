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
//! A KMP that has inserted many points forms $X = L^{-1}B$ from a stored $L^{-1}$ of its
//! prior: the kernel's short reach leaves most entries of $B$ below $e^{-46}\sigma_f^2$, so
//! only the columns of $L^{-1}$ that $B$ reaches are read instead of a substitution through
//! the whole factor per column. Where $L^{-1}$ is not accurate enough for the points inserted
//! (an ill-conditioned prior, or points that leave little conditional variance), and for
//! one-off adaptations, the substitution runs (see `factor`).
//!
//! The dense factorisation and triangular solves use faer (blocked, multithreaded):
//! nalgebra's unblocked Cholesky is ~20× slower than OpenBLAS at $nN = 6000$.
//!
//! Layout: `params` (the hyperparameters and their builder), `reference` (points), `kernel`
//! (the kernel and the prediction product), `factor` (the system's factor, its extension and
//! the α solves), `parallel` (faer's thread count), this module ([`Kmp`]: fit, insert,
//! predict).

mod factor;
mod kernel;
mod parallel;
mod params;
mod reference;
#[cfg(test)]
mod tests;

use std::sync::{Arc, Mutex, OnceLock};

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use nalgebra::DMatrix;

use crate::error::{check_finite, check_result, Error, Result};
use crate::numerics::without_subnormals;
use factor::*;
use kernel::*;
pub(crate) use parallel::parallel_threads;
use params::check_system_size;
pub use params::{InsertMode, KernelScale, KernelVariance, KmpParams, MAX_SYSTEM_ROWS};
pub use reference::RefPoints;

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
    /// The last extension [`Kmp::predict_mean_with`] formed (see [`ExtensionCache`]).
    extension_cache: ExtensionCache,
    /// Appends formed since the prior (see [`AppendCache`]); shared by copies.
    append_cache: AppendCache,
    /// Which state of [`AppendCache`]'s chains `mean_factor` is in: `Some(0)` the prior
    /// alone, `Some(id)` the state after the cached append `id`, `None` a state no chain
    /// describes (its appends are then formed without the cache).
    append_state: Option<u64>,
}

/// The factor's extension by a set of points depends on their inputs and covariances, not on
/// their means: a caller that adapts to the same inputs every time with other values (the
/// push-button path, bent to each episode's button through the same 27 path times) needs only
/// the α solve after the first call. The cached extension is the one the same computation
/// forms anew, so results do not depend on whether it was cached; copies of a KMP share it
/// (an `Arc`), and the lock is held only to read or replace it.
#[derive(Debug, Default)]
struct ExtensionCache(Mutex<Option<Arc<CachedExtension>>>);

#[derive(Debug)]
struct CachedExtension {
    inputs: DMatrix<f64>,
    covariances: Vec<DMatrix<f64>>,
    sparse: bool,
    factor: Factor,
}

impl ExtensionCache {
    fn lock(&self) -> std::sync::MutexGuard<'_, Option<Arc<CachedExtension>>> {
        // A panic while the lock was held cannot leave a half-written entry (it is replaced
        // whole): the poisoned value is still valid.
        self.0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

impl Clone for ExtensionCache {
    fn clone(&self) -> Self {
        Self(Mutex::new(self.lock().clone()))
    }
}

/// Appends replayed: a closed loop indexed by time adds its points at the same inputs, with
/// the same covariances, in every episode (only their means differ), and the factor's
/// extension by them depends on those and on the state it extends, not on the means. Every
/// append from a known state is named, `(parent state, inputs, covariances, sparse) → child
/// state`; the second time a key is seen its factor is kept, and from the third on an append
/// with that key takes the kept factor instead of forming it again: the same factor bit for
/// bit, so results do not depend on whether it was cached. Keys that never recur (inputs
/// that move with each episode, as a position-indexed skill's do) cost a small entry and
/// keep no factor. A bounded list ([`APPEND_CACHE_ENTRIES`], the oldest go first), shared by
/// copies of a KMP (an `Arc`); the lock is held only to read or change an entry.
#[derive(Debug, Default, Clone)]
struct AppendCache(Arc<Mutex<Vec<CachedAppend>>>);

/// Entries [`AppendCache`] keeps: 8 episodes of 11 decisions, with room to spare.
const APPEND_CACHE_ENTRIES: usize = 96;

#[derive(Debug)]
struct CachedAppend {
    parent: u64,
    inputs: DMatrix<f64>,
    covariances: Vec<DMatrix<f64>>,
    sparse: bool,
    child: u64,
    /// Kept from the second time the key is seen.
    factor: Option<Factor>,
}

/// Names of append states, unique in the process (0 is every prior's own state).
static NEXT_APPEND_STATE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// What [`AppendCache::look_up`] found for an append.
enum AppendLookup {
    /// The key is new: the child state's name to give it.
    New,
    /// Seen once: its child state; keep the factor formed now.
    Seen(u64),
    /// Its factor and child state.
    Kept(Box<Factor>, u64),
}

impl AppendCache {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<CachedAppend>> {
        // Entries are changed whole: a poisoned list is still valid.
        self.0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn look_up(
        &self,
        parent: u64,
        factor: &Factor,
        points: &RefPoints,
        sparse: bool,
    ) -> AppendLookup {
        let list = self.lock();
        let found = list.iter().find(|c| {
            c.parent == parent
                && c.sparse == sparse
                && c.inputs == points.inputs
                && c.covariances == points.covariances
        });
        match found {
            None => AppendLookup::New,
            Some(c) => match &c.factor {
                // The prior and λ are checked on the factor: a state name is the same
                // prior's only while its chain is (state 0 is every prior's).
                Some(f) if Arc::ptr_eq(&f.prior, &factor.prior) && f.lambda == factor.lambda => {
                    AppendLookup::Kept(Box::new(f.clone()), c.child)
                }
                Some(_) => AppendLookup::New,
                None => AppendLookup::Seen(c.child),
            },
        }
    }

    /// Records the append of `points` to `parent` (new, or seen once: then with its factor).
    fn record(
        &self,
        parent: u64,
        points: &RefPoints,
        sparse: bool,
        seen: Option<u64>,
        factor: &Factor,
    ) -> u64 {
        let mut list = self.lock();
        if let Some(child) = seen {
            if let Some(c) = list.iter_mut().find(|c| c.child == child) {
                c.factor = Some(factor.clone());
            }
            return child;
        }
        let child = NEXT_APPEND_STATE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if list.len() >= APPEND_CACHE_ENTRIES {
            list.remove(0);
        }
        list.push(CachedAppend {
            parent,
            inputs: points.inputs.clone(),
            covariances: points.covariances.clone(),
            sparse,
            child,
            factor: None,
        });
        child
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
                extension_cache: ExtensionCache::default(),
                append_cache: AppendCache::default(),
                append_state: None,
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
        // A new prior (its own `Arc`): the prior alone is state 0 of its chains; with
        // points inserted by a refactor, a state no chain describes.
        self.append_state = self.added.is_empty().then_some(0);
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
        let sparse = self.sparse_extension();
        #[cfg(test)]
        let cache_on = !tests::APPEND_CACHE_OFF.with(|c| c.get());
        #[cfg(not(test))]
        let cache_on = true;
        let lookup = self.append_state.filter(|_| cache_on).map(|parent| {
            (
                parent,
                self.append_cache
                    .look_up(parent, &self.mean_factor, &points, sparse),
            )
        });
        let (factor, state) = match lookup {
            Some((_, AppendLookup::Kept(factor, child))) => (*factor, Some(child)),
            other => {
                let (cross_prior, new_kmat) = self.extension_blocks(&points);
                let cross_added =
                    kernel_matrix(self.sigma_f2, self.r, &self.added.inputs, &points.inputs);
                let mut factor = self.mean_factor.clone();
                factor.append(&cross_prior, &cross_added, &new_kmat, &points, n, sparse)?;
                let state = other.map(|(parent, found)| {
                    let seen = match found {
                        AppendLookup::Seen(child) => Some(child),
                        _ => None,
                    };
                    self.append_cache
                        .record(parent, &points, sparse, seen, &factor)
                });
                (factor, state)
            }
        };
        self.append_state = state;
        self.extended_columns += points.len() * n;
        self.alpha = solve_alpha(&factor, &self.prior_z, &all, n);
        self.mean_factor = factor;
        self.cov_factor = OnceLock::new();
        self.added = all;
        Ok(())
    }

    /// α with the inserted points `all` (in place of the current ones), from the mean
    /// factor's extension by them: the cached one where it was formed for the same prior,
    /// inputs and covariances (bitwise), else formed and cached.
    fn extended_alpha(&self, all: &RefPoints) -> Result<DMatrix<f64>> {
        let sparse = self.sparse_extension();
        let cached = self.extension_cache.lock().clone();
        let extension = match cached {
            Some(c)
                if Arc::ptr_eq(&c.factor.prior, &self.mean_factor.prior)
                    && c.factor.lambda == self.mean_factor.lambda
                    && c.sparse == sparse
                    && c.inputs == all.inputs
                    && c.covariances == all.covariances =>
            {
                c
            }
            _ => {
                let (cross, added_k) = self.extension_blocks(all);
                let mut factor = self.mean_factor.prior_only();
                factor.extend(&cross, &added_k, all, self.output_dim(), sparse)?;
                let c = Arc::new(CachedExtension {
                    inputs: all.inputs.clone(),
                    covariances: all.covariances.clone(),
                    sparse,
                    factor,
                });
                *self.extension_cache.lock() = Some(Arc::clone(&c));
                c
            }
        };
        Ok(solve_alpha(
            &extension.factor,
            &self.prior_z,
            all,
            self.output_dim(),
        ))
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
            let alpha = self.extended_alpha(&all)?;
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
        self.append_state = Some(0);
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
