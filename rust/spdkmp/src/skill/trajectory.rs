//! [`TrajectorySkill`]: demonstrations of vector outputs → GMM → GMR → KMP, adapted to
//! desired points and saved as a skill file.

use nalgebra::{DMatrix, DVector};

use super::format::*;
use super::{SkillParams, FORMAT_NAME, FORMAT_VERSION};
use crate::error::{check_finite, Error, Result};
use crate::gmm::Gmm;
use crate::gmr::gmr;
use crate::kmp::{KernelScale, KernelVariance, Kmp, RefPoints};
use crate::spd;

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

    pub(super) fn to_file(&self) -> SkillFile {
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

    pub(super) fn from_file(file: SkillFile) -> Result<Self> {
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
