//! The skill file format (version 1): JSON with a header (format name, version, kind), the
//! learning parameters, the resolved kernel, the GMM, the reference and inserted points, and
//! the SPD mapping. Matrices are lists of rows.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::*;
use crate::error::{check_finite, Error, Result};
use crate::gmm::Gmm;
use crate::kmp::RefPoints;

#[derive(Debug, Serialize, Deserialize)]
pub(super) struct ResolvedKernel {
    pub(super) sigma_f2: f64,
    pub(super) r: f64,
}

#[derive(Debug, Serialize, Deserialize)]
pub(super) struct GmmFile {
    pub(super) weights: Vec<f64>,
    pub(super) means: Vec<Vec<f64>>,
    pub(super) covariances: Vec<Vec<Vec<f64>>>,
}

#[derive(Debug, Serialize, Deserialize)]
pub(super) struct PointsFile {
    pub(super) inputs: Vec<Vec<f64>>,
    pub(super) means: Vec<Vec<f64>>,
    pub(super) covariances: Vec<Vec<Vec<f64>>>,
}

#[derive(Debug, Serialize, Deserialize)]
pub(super) struct SpdFile {
    pub(super) mapping: SpdMapping,
    pub(super) m: usize,
    pub(super) base: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Serialize, Deserialize)]
pub(super) struct SkillFile {
    pub(super) format: String,
    pub(super) version: u32,
    pub(super) kind: String,
    pub(super) params: SkillParams,
    pub(super) kernel: ResolvedKernel,
    pub(super) gmm: GmmFile,
    pub(super) offset: Vec<f64>,
    pub(super) reference: PointsFile,
    pub(super) added: PointsFile,
    pub(super) spd: Option<SpdFile>,
}

#[derive(Deserialize)]
pub(super) struct Header {
    pub(super) format: Option<String>,
    pub(super) version: Option<u32>,
    pub(super) kind: Option<String>,
}

pub(super) fn parse_file(text: &str, kind: &str) -> Result<SkillFile> {
    let header: Header = serde_json::from_str(text)
        .map_err(|e| Error::Format(format!("not a JSON skill file: {e}")))?;
    if header.format.as_deref() != Some(FORMAT_NAME) {
        return Err(Error::Format(format!(
            "`format` must be {FORMAT_NAME:?}, got {:?}",
            header.format
        )));
    }
    match header.version {
        Some(FORMAT_VERSION) => {}
        v => {
            return Err(Error::Format(format!(
                "unsupported version {v:?}; this build reads version {FORMAT_VERSION}"
            )))
        }
    }
    if header.kind.as_deref() != Some(kind) {
        return Err(Error::Format(format!(
            "this file holds a {:?} skill, not a {kind:?} skill",
            header.kind
        )));
    }
    serde_json::from_str(text).map_err(|e| Error::Format(format!("corrupt skill file: {e}")))
}

pub(super) fn matrix_rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

pub(super) fn rows_matrix(rows: &[Vec<f64>], what: &str) -> Result<DMatrix<f64>> {
    let nrows = rows.len();
    let ncols = rows.first().map_or(0, |r| r.len());
    if rows.iter().any(|r| r.len() != ncols) {
        return Err(Error::Format(format!("{what}: rows of unequal length")));
    }
    let m = DMatrix::from_fn(nrows, ncols, |i, j| rows[i][j]);
    check_finite(what, m.iter()).map_err(|e| Error::Format(e.to_string()))?;
    Ok(m)
}

impl From<&Gmm> for GmmFile {
    fn from(g: &Gmm) -> Self {
        Self {
            weights: g.weights.clone(),
            means: g
                .means
                .iter()
                .map(|m| m.iter().copied().collect())
                .collect(),
            covariances: g.covariances.iter().map(matrix_rows).collect(),
        }
    }
}

impl GmmFile {
    pub(super) fn to_gmm(&self) -> Result<Gmm> {
        Ok(Gmm {
            weights: self.weights.clone(),
            means: self
                .means
                .iter()
                .map(|m| DVector::from_vec(m.clone()))
                .collect(),
            covariances: self
                .covariances
                .iter()
                .map(|c| rows_matrix(c, "gmm.covariances"))
                .collect::<Result<_>>()?,
        })
    }
}

impl From<&RefPoints> for PointsFile {
    fn from(p: &RefPoints) -> Self {
        Self {
            inputs: matrix_rows(&p.inputs),
            means: matrix_rows(&p.means),
            covariances: p.covariances.iter().map(matrix_rows).collect(),
        }
    }
}

impl PointsFile {
    pub(super) fn to_points(&self, what: &str) -> Result<RefPoints> {
        let inputs = rows_matrix(&self.inputs, &format!("{what}.inputs"))?;
        let means = rows_matrix(&self.means, &format!("{what}.means"))?;
        let covariances = self
            .covariances
            .iter()
            .map(|c| rows_matrix(c, &format!("{what}.covariances")))
            .collect::<Result<Vec<_>>>()?;
        let k = inputs.nrows();
        let inputs = if k == 0 { DMatrix::zeros(0, 0) } else { inputs };
        Ok(RefPoints {
            inputs,
            means,
            covariances,
        })
    }
}
