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
//!
//! Layout: this module (the parameters and the SPD mapping), `trajectory`
//! ([`TrajectorySkill`]), `spd_skill` ([`SpdSkill`] and the rows it maps), `format` (the
//! JSON skill file).

mod format;
mod spd_skill;
#[cfg(test)]
mod tests;
mod trajectory;

use serde::{Deserialize, Serialize};

pub use spd_skill::{MatrixBatch, SpdSkill};
pub use trajectory::TrajectorySkill;

use crate::error::{Error, Result};
use crate::gmm::GmmParams;
use crate::kmp::KmpParams;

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
