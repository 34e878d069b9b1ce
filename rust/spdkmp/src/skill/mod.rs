//! The paper's Algorithm 1 as objects: demonstrations → Euclidean data → GMM → GMR at the
//! reference inputs → KMP → adaptation to desired points → prediction back on the manifold.
//!
//! [`TrajectorySkill`] learns plain vector outputs (e.g. positions over time);
//! [`SpdSkill`] maps SPD outputs to $\mathbb R^{m(m+1)/2}$ by the Cholesky vector or by
//! $\mathrm{vec}(\mathrm{Log}_M X)$ at the Karcher mean $M$ and back.
//!
//! Safe default: the KMP is fitted to the outputs minus their demonstrated mean
//! (`center_outputs`), so far from the data the prediction decays to the mean of the
//! demonstrations, not to 0 (which under the Cholesky mapping is a singular matrix).

mod format;
#[cfg(test)]
mod tests;

use format::*;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, Error, Result};
use crate::gmm::{Gmm, GmmParams};
use crate::gmr::gmr;
use crate::kmp::{KernelScale, KernelVariance, Kmp, KmpParams, RefPoints};
use crate::spd;

/// Version of the skill file format written by [`TrajectorySkill::to_json`] / [`SpdSkill::to_json`].
pub const FORMAT_VERSION: u32 = 1;
/// Value of the `format` field of a skill file.
pub const FORMAT_NAME: &str = "kmpgym-skill";

/// How SPD matrices are mapped to Euclidean vectors (Riemannian by default: its prior decays
/// towards the Karcher mean, which stays SPD).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpdMapping {
    /// Cholesky vector (section 4.1).
    Cholesky,
    /// Mandel vector of the log map at the Karcher mean (section 4.2).
    #[default]
    Riemannian,
}

impl SpdMapping {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "cholesky" => Ok(Self::Cholesky),
            "riemannian" => Ok(Self::Riemannian),
            other => Err(Error::param(
                "mapping",
                format!("unknown mapping {other:?}; use \"cholesky\" or \"riemannian\""),
            )),
        }
    }
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cholesky => "cholesky",
            Self::Riemannian => "riemannian",
        }
    }
}

/// Validated parameters of a skill.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillParams {
    pub gmm: GmmParams,
    pub kmp: KmpParams,
    /// Fit the KMP to outputs minus their demonstrated mean (see the module docs). A
    /// data-scaled σf² is then the mean squared *uncentred* reference output.
    pub center_outputs: bool,
    /// Variance added to the diagonal of every GMR output covariance. GMR's covariance is
    /// only the regularisation where the demonstrations agree exactly (a constant stiffness):
    /// the KMP then trusts the prior so much that a via-point moves only its immediate
    /// neighbourhood. A positive value says how far the demonstrated outputs may be left.
    #[serde(default)]
    pub output_noise: f64,
}

/// Gaussians of the GMM by default (the paper uses five).
pub const DEFAULT_COMPONENTS: usize = 5;

impl Default for SkillParams {
    /// The defaults of `learn`: [`DEFAULT_COMPONENTS`] Gaussians, default EM and KMP settings,
    /// centred outputs, no output noise. The bindings read their defaults from here.
    fn default() -> Self {
        Self::new(DEFAULT_COMPONENTS)
    }
}

impl SkillParams {
    /// `n_components` Gaussians, default EM and KMP settings, centred outputs.
    pub fn new(n_components: usize) -> Self {
        Self {
            gmm: GmmParams::new(n_components),
            kmp: KmpParams::new(),
            center_outputs: true,
            output_noise: 0.0,
        }
    }
    pub fn gmm(mut self, v: GmmParams) -> Self {
        self.gmm = v;
        self
    }
    pub fn kmp(mut self, v: KmpParams) -> Self {
        self.kmp = v;
        self
    }
    pub fn center_outputs(mut self, v: bool) -> Self {
        self.center_outputs = v;
        self
    }
    pub fn output_noise(mut self, v: f64) -> Self {
        self.output_noise = v;
        self
    }
    pub fn validate(&self) -> Result<()> {
        self.gmm.validate()?;
        self.kmp.validate()?;
        if !(self.output_noise >= 0.0 && self.output_noise.is_finite()) {
            return Err(Error::param(
                "output_noise",
                format!("must be >= 0 and finite, got {}", self.output_noise),
            ));
        }
        Ok(())
    }
}

/// A learned skill over vector outputs.
#[derive(Debug, Clone)]
pub struct TrajectorySkill {
    params: SkillParams,
    gmm: Gmm,
    offset: DVector<f64>,
    kmp: Kmp,
}

/// Demonstrations: `L` inputs of shape `[T, b]` and `L` outputs of shape `[T, n]`.
fn check_demos(inputs: &[DMatrix<f64>], outputs: &[DMatrix<f64>]) -> Result<(usize, usize, usize)> {
    if inputs.is_empty() {
        return Err(Error::shape(
            "demonstrations",
            "L >= 1 demonstrations",
            "L = 0",
        ));
    }
    if inputs.len() != outputs.len() {
        return Err(Error::shape(
            "outputs",
            format!("{} demonstrations like the inputs", inputs.len()),
            format!("{}", outputs.len()),
        ));
    }
    let (t, b) = inputs[0].shape();
    let n = outputs[0].ncols();
    if t == 0 || b == 0 || n == 0 {
        return Err(Error::shape(
            "demonstrations",
            "T >= 1 steps, b >= 1 inputs, n >= 1 outputs",
            format!("T = {t}, b = {b}, n = {n}"),
        ));
    }
    for (l, (x, y)) in inputs.iter().zip(outputs).enumerate() {
        if x.shape() != (t, b) || y.shape() != (t, n) {
            return Err(Error::shape(
                format!("demonstration {l}"),
                format!("inputs ({t}, {b}) and outputs ({t}, {n}) like demonstration 0"),
                format!("inputs {:?} and outputs {:?}", x.shape(), y.shape()),
            ));
        }
        check_finite(&format!("inputs of demonstration {l}"), x.iter())?;
        check_finite(&format!("outputs of demonstration {l}"), y.iter())?;
    }
    Ok((t, b, n))
}

impl TrajectorySkill {
    /// Learns from demonstrations. `reference_inputs` (`[T_r, b]`) are where GMR builds the
    /// reference trajectory; by default the per-step mean of the demonstrated inputs.
    pub fn learn(
        params: SkillParams,
        inputs: &[DMatrix<f64>],
        outputs: &[DMatrix<f64>],
        reference_inputs: Option<DMatrix<f64>>,
    ) -> Result<Self> {
        let (t, b, n) = check_demos(inputs, outputs)?;
        params.validate()?;
        let l = inputs.len();
        let data = DMatrix::from_fn(l * t, b + n, |row, c| {
            let (d, s) = (row / t, row % t);
            if c < b {
                inputs[d][(s, c)]
            } else {
                outputs[d][(s, c - b)]
            }
        });
        let fit = params.gmm.fit(&data)?;
        let reference_inputs = match reference_inputs {
            Some(r) => {
                if r.ncols() != b || r.nrows() == 0 {
                    return Err(Error::shape(
                        "reference_inputs",
                        format!("(T_r, {b}) with T_r >= 1"),
                        format!("{:?}", r.shape()),
                    ));
                }
                check_finite("reference_inputs", r.iter())?;
                r
            }
            None => DMatrix::from_fn(t, b, |s, c| {
                inputs.iter().map(|x| x[(s, c)]).sum::<f64>() / l as f64
            }),
        };
        let in_dims: Vec<usize> = (0..b).collect();
        let out_dims: Vec<usize> = (b..b + n).collect();
        let pred = gmr(&fit.model, &reference_inputs, &in_dims, &out_dims)?;
        let offset = if params.center_outputs {
            DVector::from_fn(n, |c, _| data.column(b + c).mean())
        } else {
            DVector::zeros(n)
        };
        let mut covariances = pred.covariance_matrices();
        for c in covariances.iter_mut() {
            for i in 0..n {
                c[(i, i)] += params.output_noise;
            }
        }
        let uncentred_sq = (
            pred.means.iter().map(|v| v * v).sum::<f64>(),
            pred.means.len(),
        );
        let mut means = pred.means;
        for mut row in means.row_iter_mut() {
            row -= offset.transpose();
        }
        let reference = RefPoints {
            inputs: reference_inputs,
            means,
            covariances,
        };
        // A data-scaled σf² must see the outputs' own scale, not the centred residuals (which
        // are all 0 for a constant demonstration and would freeze every adaptation).
        let mut kmp_params = params.kmp;
        if kmp_params.sigma_f2 == KernelVariance::MeanSquaredOutput {
            let n_values = (uncentred_sq.1).max(1) as f64;
            kmp_params.sigma_f2 = KernelVariance::Fixed((uncentred_sq.0 / n_values).max(1e-12));
        }
        let mut kmp = Kmp::fit(kmp_params, reference)?;
        kmp.set_params(params.kmp);
        Ok(Self {
            params,
            gmm: fit.model,
            offset,
            kmp,
        })
    }

    /// Inserts desired points: inputs `[k, b]`, outputs `[k, n]`, covariances `k × n×n`.
    /// Earlier inserted points are kept; see [`Self::clear_adaptation`].
    pub fn adapt(
        &mut self,
        inputs: DMatrix<f64>,
        outputs: DMatrix<f64>,
        covariances: Vec<DMatrix<f64>>,
    ) -> Result<()> {
        let points = self.centred_points(inputs, outputs, covariances)?;
        self.kmp.add_points(points)
    }

    fn centred_points(
        &self,
        inputs: DMatrix<f64>,
        outputs: DMatrix<f64>,
        covariances: Vec<DMatrix<f64>>,
    ) -> Result<RefPoints> {
        if outputs.ncols() != self.output_dim() {
            return Err(Error::shape(
                "outputs",
                format!("(k, {})", self.output_dim()),
                format!("{:?}", outputs.shape()),
            ));
        }
        let mut means = outputs;
        for mut row in means.row_iter_mut() {
            row -= self.offset.transpose();
        }
        for (i, c) in covariances.iter().enumerate() {
            if c.nrows() == c.ncols() && c.nrows() == self.output_dim() {
                spd::check_spd(c, i)?;
            }
        }
        Ok(RefPoints {
            inputs,
            means,
            covariances,
        })
    }

    /// Mean prediction `[Q, n]` at `queries` of the skill adapted to the given points, without
    /// changing the skill (no adapt → predict → clear): the prior's factor is shared and only
    /// the extension is computed.
    pub fn predict_adapted(
        &self,
        inputs: DMatrix<f64>,
        outputs: DMatrix<f64>,
        covariances: Vec<DMatrix<f64>>,
        queries: &DMatrix<f64>,
    ) -> Result<DMatrix<f64>> {
        let points = self.centred_points(inputs, outputs, covariances)?;
        let mut m = self.kmp.predict_mean_with(&points, queries)?;
        for mut row in m.row_iter_mut() {
            row += self.offset.transpose();
        }
        Ok(m)
    }

    /// Drops every inserted point and returns to the prior (no refit).
    pub fn clear_adaptation(&mut self) {
        self.kmp.clear_points();
    }

    /// Mean prediction `[Q, n]` at `queries` (`[Q, b]`).
    pub fn predict(&self, queries: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        let mut m = self.kmp.predict_mean(queries)?;
        for mut row in m.row_iter_mut() {
            row += self.offset.transpose();
        }
        Ok(m)
    }

    /// Mean `[Q, n]` and covariance `Q × n×n` at `queries`.
    pub fn predict_with_covariance(
        &self,
        queries: &DMatrix<f64>,
    ) -> Result<(DMatrix<f64>, Vec<DMatrix<f64>>)> {
        let (mut m, c) = self.kmp.predict(queries)?;
        for mut row in m.row_iter_mut() {
            row += self.offset.transpose();
        }
        Ok((m, c))
    }

    pub fn input_dim(&self) -> usize {
        self.kmp.input_dim()
    }
    pub fn output_dim(&self) -> usize {
        self.kmp.output_dim()
    }
    pub fn gmm(&self) -> &Gmm {
        &self.gmm
    }
    pub fn kmp(&self) -> &Kmp {
        &self.kmp
    }
    pub fn params(&self) -> &SkillParams {
        &self.params
    }
    /// The demonstrated output mean subtracted before the KMP (zeros when not centred).
    pub fn offset(&self) -> &DVector<f64> {
        &self.offset
    }
    /// GMR reference trajectory as `(inputs, means, covariances)` in the skill's output space.
    pub fn reference(&self) -> RefPoints {
        let mut r = self.kmp.reference().clone();
        for mut row in r.means.row_iter_mut() {
            row += self.offset.transpose();
        }
        r
    }
    /// Inserted points in the skill's output space.
    pub fn added_points(&self) -> RefPoints {
        let mut r = self.kmp.added_points().clone();
        for mut row in r.means.row_iter_mut() {
            row += self.offset.transpose();
        }
        r
    }

    fn to_file(&self) -> SkillFile {
        let reference = self.kmp.reference();
        let added = self.kmp.added_points();
        SkillFile {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            kind: "trajectory".into(),
            params: self.params.clone(),
            kernel: ResolvedKernel {
                sigma_f2: self.kmp.sigma_f2(),
                r: self.kmp.r(),
            },
            gmm: GmmFile::from(&self.gmm),
            offset: self.offset.iter().copied().collect(),
            reference: PointsFile::from(reference),
            added: PointsFile::from(added),
            spd: None,
        }
    }

    fn from_file(file: SkillFile) -> Result<Self> {
        // A file's parameters are checked like `learn`'s arguments.
        file.params
            .validate()
            .map_err(|e| Error::Format(format!("params: {e}")))?;
        for (name, v) in [
            ("kernel.sigma_f2", file.kernel.sigma_f2),
            ("kernel.r", file.kernel.r),
        ] {
            if !(v > 0.0 && v.is_finite() && v.is_normal()) {
                return Err(Error::Format(format!(
                    "{name} must be a positive finite number, got {v}"
                )));
            }
        }
        let gmm = file.gmm.to_gmm()?;
        let reference = file.reference.to_points("reference")?;
        let added = file.added.to_points("added")?;
        let n = reference.means.ncols();
        if file.offset.len() != n {
            return Err(Error::Format(format!(
                "offset has {} entries, the outputs have {n}",
                file.offset.len()
            )));
        }
        gmm.validate(reference.inputs.ncols() + n)
            .map_err(|e| Error::Format(format!("gmm: {e}")))?;
        let resolved = file
            .params
            .kmp
            .sigma_f2(KernelVariance::Fixed(file.kernel.sigma_f2))
            .r(KernelScale::Fixed(file.kernel.r));
        let mut kmp =
            Kmp::fit(resolved, reference).map_err(|e| Error::Format(format!("reference: {e}")))?;
        if !added.is_empty() {
            // Inserted points need SPD covariances, as `adapt` requires.
            for (i, c) in added.covariances.iter().enumerate() {
                spd::check_spd(c, i).map_err(|e| Error::Format(format!("added points: {e}")))?;
            }
            kmp.add_points(added)
                .map_err(|e| Error::Format(format!("added points: {e}")))?;
        }
        kmp.set_params(file.params.kmp);
        Ok(Self {
            params: file.params,
            gmm,
            offset: DVector::from_vec(file.offset),
            kmp,
        })
    }

    /// Serialises the skill (format documented in `docs/skill-format.md`).
    pub fn to_json(&self) -> String {
        serde_json::to_string(&self.to_file()).expect("skill files serialise")
    }

    /// Reads a skill written by [`Self::to_json`].
    pub fn from_json(text: &str) -> Result<Self> {
        let file = parse_file(text, "trajectory")?;
        Self::from_file(file)
    }
}

/// A learned skill over SPD outputs.
#[derive(Debug, Clone)]
pub struct SpdSkill {
    mapping: SpdMapping,
    /// Karcher mean of the demonstrations (the base of the log map; Riemannian only).
    base: Option<spd::BasePoint>,
    m: usize,
    inner: TrajectorySkill,
}

impl SpdSkill {
    /// Learns from `L` demonstrations: inputs `[T, b]` and `T` SPD matrices `m×m` each.
    pub fn learn(
        params: SkillParams,
        mapping: SpdMapping,
        inputs: &[DMatrix<f64>],
        spd: &[Vec<DMatrix<f64>>],
        reference_inputs: Option<DMatrix<f64>>,
    ) -> Result<Self> {
        if spd.is_empty() || spd[0].is_empty() {
            return Err(Error::shape("spd", "(L, T, m, m) with L, T >= 1", "empty"));
        }
        let m = spd[0][0].nrows();
        let mut flat = Vec::new();
        for (l, demo) in spd.iter().enumerate() {
            for (t, x) in demo.iter().enumerate() {
                if x.shape() != (m, m) {
                    return Err(Error::shape(
                        format!("spd[{l}][{t}]"),
                        format!("({m}, {m})"),
                        format!("{:?}", x.shape()),
                    ));
                }
                spd::check_spd(x, flat.len())?;
                flat.push(x.clone());
            }
        }
        let base = match mapping {
            SpdMapping::Cholesky => None,
            SpdMapping::Riemannian => Some(spd::BasePoint::new(
                &spd::karcher_mean(&flat, spd::KARCHER_TOLERANCE, spd::KARCHER_MAX_ITER)?.mean,
            )?),
        };
        let outputs = spd
            .iter()
            .map(|demo| euclidean_rows(mapping, base.as_ref(), m, demo))
            .collect::<Result<Vec<_>>>()?;
        let inner = TrajectorySkill::learn(params, inputs, &outputs, reference_inputs)?;
        Ok(Self {
            mapping,
            base,
            m,
            inner,
        })
    }

    /// Euclidean vector of one SPD matrix under the skill's mapping.
    pub fn to_euclidean(&self, x: &DMatrix<f64>) -> Result<DVector<f64>> {
        to_euclidean(self.mapping, self.base.as_ref(), self.m, x)
    }

    /// SPD matrix of one Euclidean vector under the skill's mapping.
    pub fn from_euclidean(&self, v: &DVector<f64>) -> Result<DMatrix<f64>> {
        match (&self.mapping, &self.base) {
            (SpdMapping::Riemannian, Some(base)) => base.exp(&spd::unmandel(v)?),
            _ => spd::chol_unvec(v),
        }
    }

    /// Inserts desired SPD points at `inputs` (`[k, b]`) with Euclidean covariances `k × n×n`.
    pub fn adapt(
        &mut self,
        inputs: DMatrix<f64>,
        spd: &[DMatrix<f64>],
        covariances: Vec<DMatrix<f64>>,
    ) -> Result<()> {
        let outputs = self.point_outputs(&inputs, spd)?;
        self.inner.adapt(inputs, outputs, covariances)
    }

    /// Euclidean outputs of SPD points, one per input row.
    fn point_outputs(&self, inputs: &DMatrix<f64>, spd: &[DMatrix<f64>]) -> Result<DMatrix<f64>> {
        if spd.len() != inputs.nrows() {
            return Err(Error::shape(
                "spd",
                format!("({}, m, m), one per input", inputs.nrows()),
                format!("{} matrices", spd.len()),
            ));
        }
        euclidean_rows(self.mapping, self.base.as_ref(), self.m, spd)
    }

    pub fn clear_adaptation(&mut self) {
        self.inner.clear_adaptation();
    }

    /// SPD predictions at `queries` (`[Q, b]`): `Q` matrices `m×m`.
    pub fn predict(&self, queries: &DMatrix<f64>) -> Result<Vec<DMatrix<f64>>> {
        let e = self.inner.predict(queries)?;
        Ok(self.rows_to_spd(&e, None)?.0.to_vec())
    }

    /// SPD predictions at `queries` of the skill adapted to the SPD points `spd` at `inputs`,
    /// without changing the skill (see [`TrajectorySkill::predict_adapted`]).
    ///
    /// With `eigenvalue_range = Some((low, high))` every prediction's eigenvalues are
    /// saturated to that range instead of checked (the same one eigen-decomposition per
    /// matrix), so the result is SPD by construction; the second value counts the saturated
    /// matrices (0 without a range).
    pub fn predict_adapted(
        &self,
        inputs: DMatrix<f64>,
        spd: &[DMatrix<f64>],
        covariances: Vec<DMatrix<f64>>,
        queries: &DMatrix<f64>,
        eigenvalue_range: Option<(f64, f64)>,
    ) -> Result<(MatrixBatch, usize)> {
        if let Some((low, high)) = eigenvalue_range {
            spd::check_eigenvalue_range(low, high)?;
        }
        let outputs = self.point_outputs(&inputs, spd)?;
        let e = self
            .inner
            .predict_adapted(inputs, outputs, covariances, queries)?;
        self.rows_to_spd(&e, eigenvalue_range)
    }

    fn rows_to_spd(
        &self,
        e: &DMatrix<f64>,
        eigenvalue_range: Option<(f64, f64)>,
    ) -> Result<(MatrixBatch, usize)> {
        if self.mapping == SpdMapping::Cholesky && (self.m == 2 || self.m == 3) {
            return match self.m {
                2 => cholesky_rows_small::<2>(e, eigenvalue_range),
                _ => cholesky_rows_small::<3>(e, eigenvalue_range),
            };
        }
        let mut saturated = 0;
        let out = (0..e.nrows())
            .map(|i| {
                let x = self.from_euclidean(&e.row(i).transpose())?;
                match eigenvalue_range {
                    // A singular Cholesky prediction is reported, never returned.
                    None => spd::check_spd(&x, i).map(|_| x),
                    Some((low, high)) => match spd::saturate_eigenvalues(&x, low, high) {
                        Ok(Some(y)) => {
                            saturated += 1;
                            Ok(y)
                        }
                        Ok(None) => Ok(x),
                        Err(e) => Err(reindex(0, i)(e)),
                    },
                }
            })
            .collect::<Result<Vec<_>>>()?;
        Ok((MatrixBatch::from_matrices(self.m, &out), saturated))
    }

    /// Euclidean mean `[Q, n]` and covariance `Q × n×n` at `queries`.
    pub fn predict_euclidean(
        &self,
        queries: &DMatrix<f64>,
    ) -> Result<(DMatrix<f64>, Vec<DMatrix<f64>>)> {
        self.inner.predict_with_covariance(queries)
    }

    pub fn mapping(&self) -> SpdMapping {
        self.mapping
    }
    pub fn base(&self) -> Option<&DMatrix<f64>> {
        self.base.as_ref().map(spd::BasePoint::point)
    }
    pub fn matrix_dim(&self) -> usize {
        self.m
    }
    pub fn euclidean(&self) -> &TrajectorySkill {
        &self.inner
    }

    pub fn to_json(&self) -> String {
        let mut file = self.inner.to_file();
        file.kind = "spd".into();
        file.spd = Some(SpdFile {
            mapping: self.mapping,
            m: self.m,
            base: self.base.as_ref().map(|b| matrix_rows(b.point())),
        });
        serde_json::to_string(&file).expect("skill files serialise")
    }

    pub fn from_json(text: &str) -> Result<Self> {
        let mut file = parse_file(text, "spd")?;
        let spd_part = file
            .spd
            .take()
            .ok_or_else(|| Error::Format("an spd skill needs the `spd` section".into()))?;
        let n = spd_part
            .m
            .checked_add(1)
            .and_then(|m1| spd_part.m.checked_mul(m1))
            .map(|v| v / 2);
        if n != Some(file.offset.len()) || spd_part.m == 0 {
            return Err(Error::Format(format!(
                "m = {} does not match {} Euclidean outputs",
                spd_part.m,
                file.offset.len()
            )));
        }
        let base = match (spd_part.mapping, spd_part.base) {
            (SpdMapping::Riemannian, Some(rows)) => {
                let b = rows_matrix(&rows, "spd.base")?;
                Some(spd::BasePoint::new(&b).map_err(|e| Error::Format(format!("spd.base: {e}")))?)
            }
            (SpdMapping::Riemannian, None) => {
                return Err(Error::Format("a riemannian skill needs spd.base".into()))
            }
            (SpdMapping::Cholesky, _) => None,
        };
        Ok(Self {
            mapping: spd_part.mapping,
            base,
            m: spd_part.m,
            inner: TrajectorySkill::from_file(file)?,
        })
    }
}

/// [`SpdSkill::rows_to_spd`] for Cholesky vectors of 2×2 and 3×3 matrices: fixed-size
/// arithmetic and at most one eigen-decomposition per row.
fn cholesky_rows_small<const M: usize>(
    e: &DMatrix<f64>,
    eigenvalue_range: Option<(f64, f64)>,
) -> Result<(MatrixBatch, usize)> {
    check_finite("prediction", e.iter())?;
    let mut saturated = 0;
    let mut v = vec![0.0; e.ncols()];
    let mut data = Vec::with_capacity(e.nrows() * M * M);
    for i in 0..e.nrows() {
        for (c, x) in v.iter_mut().enumerate() {
            *x = e[(i, c)];
        }
        let x = spd::chol_unvec_small::<M>(&v);
        let (y, sat) = spd::check_or_saturate_small(x, eigenvalue_range, i)?;
        saturated += usize::from(sat);
        data.extend(y.iter().flatten());
    }
    Ok((MatrixBatch { m: M, data }, saturated))
}

/// `Q` matrices `m×m` stored contiguously, row-major (`[Q, m, m]`): what a batch prediction
/// returns without one allocation per matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct MatrixBatch {
    pub m: usize,
    pub data: Vec<f64>,
}

impl MatrixBatch {
    fn from_matrices(m: usize, ms: &[DMatrix<f64>]) -> Self {
        let mut data = Vec::with_capacity(ms.len() * m * m);
        for x in ms {
            data.extend((0..m * m).map(|k| x[(k / m, k % m)]));
        }
        Self { m, data }
    }
    /// Number of matrices.
    pub fn len(&self) -> usize {
        self.data.len() / (self.m * self.m).max(1)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Matrix `i`.
    pub fn get(&self, i: usize) -> DMatrix<f64> {
        let mm = self.m * self.m;
        DMatrix::from_row_slice(self.m, self.m, &self.data[i * mm..(i + 1) * mm])
    }
    /// One `DMatrix` per matrix.
    pub fn to_vec(&self) -> Vec<DMatrix<f64>> {
        (0..self.len()).map(|i| self.get(i)).collect()
    }
}

fn to_euclidean(
    mapping: SpdMapping,
    base: Option<&spd::BasePoint>,
    m: usize,
    x: &DMatrix<f64>,
) -> Result<DVector<f64>> {
    if x.shape() != (m, m) {
        return Err(Error::shape(
            "spd",
            format!("({m}, {m})"),
            format!("{:?}", x.shape()),
        ));
    }
    match (mapping, base) {
        (SpdMapping::Riemannian, Some(base)) => spd::mandel(&base.log(x).map_err(reindex(1, 0))?),
        _ => spd::chol_vec(x),
    }
}

fn euclidean_rows(
    mapping: SpdMapping,
    base: Option<&spd::BasePoint>,
    m: usize,
    xs: &[DMatrix<f64>],
) -> Result<DMatrix<f64>> {
    let mut out = DMatrix::zeros(xs.len(), spd::vec_dim(m));
    for (i, x) in xs.iter().enumerate() {
        let v = to_euclidean(mapping, base, m, x).map_err(reindex(0, i))?;
        out.set_row(i, &v.transpose());
    }
    Ok(out)
}

/// Renames the matrix index of an SPD error to the caller's index.
fn reindex(from: usize, to: usize) -> impl Fn(Error) -> Error {
    move |e| match e {
        Error::NotSpd {
            index,
            min_eigenvalue,
        } if index == from => Error::NotSpd {
            index: to,
            min_eigenvalue,
        },
        Error::NotSymmetric { index, asymmetry } if index == from => Error::NotSymmetric {
            index: to,
            asymmetry,
        },
        Error::NotSpd { min_eigenvalue, .. } => Error::NotSpd {
            index: to,
            min_eigenvalue,
        },
        other => other,
    }
}
