//! [`SpdSkill`]: SPD outputs mapped to Euclidean vectors (Cholesky or the log map at the
//! Karcher mean), learned by a [`TrajectorySkill`], predicted back on the manifold.

use nalgebra::{DMatrix, DVector};

use super::format::*;
use super::SkillParams;
use super::{SpdMapping, TrajectorySkill};
use crate::error::{check_finite, Error, Result};
use crate::spd;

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
