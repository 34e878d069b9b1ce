//! `kmpgym.SpdSkill`: SPD outputs (Cholesky or the log map), adapted and predicted back on
//! the manifold.

use super::*;

/// A skill over SPD outputs.
#[pyclass(name = "SpdSkill", module = "kmpgym._spdkmp")]
pub struct PySpdSkill {
    inner: SpdSkill,
}

impl PySpdSkill {
    /// Inputs `[Q, b]` (or `[Q]` for b = 1) of this skill.
    fn inputs(&self, inputs: &Bound<'_, PyAny>) -> PyResult<DMatrix<f64>> {
        let b = self.inner.euclidean().input_dim();
        matrix_or_column(&array(inputs, "inputs")?, "inputs", b)
    }

    fn adapted(
        &self,
        py: Python<'_>,
        points: Option<(&Bound<'_, PyAny>, &Bound<'_, PyAny>)>,
        queries: &Bound<'_, PyAny>,
        covariances: Option<&Bound<'_, PyAny>>,
        range: Option<(f64, f64)>,
    ) -> PyResult<(Py<PyAny>, usize)> {
        let b = self.inner.euclidean().input_dim();
        let n = self.inner.euclidean().output_dim();
        let m = self.inner.matrix_dim();
        let q = matrix_or_column(&array(queries, "queries")?, "queries", b)?;
        let (x, s) = match points {
            Some((inputs, spd)) => {
                let x = matrix_or_column(&array(inputs, "inputs")?, "inputs", b)?;
                let (s, _) = square_matrices(&array(spd, "spd")?, "spd")?;
                (x, s)
            }
            None => (DMatrix::zeros(0, b), Vec::new()),
        };
        let c = covariances_or_default(py, covariances, x.nrows(), n)?;
        let inner = &self.inner;
        let (out, saturated) = py
            .detach(|| inner.predict_adapted(x, &s, c, &q, range))
            .py()?;
        let array = numpy::ndarray::Array3::from_shape_vec((out.len(), m, m), out.data)
            .expect("a batch of m x m matrices");
        Ok((array.into_pyarray(py).into_any().unbind(), saturated))
    }
}

#[pymethods]
impl PySpdSkill {
    /// An independent copy (its adaptation included): adapting one never changes the other.
    fn copy(&self) -> Self {
        Self {
            inner: self.inner.clone(),
        }
    }

    /// Learns from demonstrations: `inputs [L, T, b]`, `spd [L, T, m, m]`; options (and
    /// their defaults) as in `LEARN_DEFAULTS`.
    #[staticmethod]
    #[pyo3(signature = (inputs, spd, **options))]
    fn learn(
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        spd: &Bound<'_, PyAny>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let (params, mapping, x, refs) = learn_inputs(inputs, options, true)?;
        let s = stacked_square(&array(spd, "spd")?, "spd")?;
        let inner = py
            .detach(|| SpdSkill::learn(params, mapping, &x, &s, refs))
            .py()?;
        Ok(Self { inner })
    }

    /// Inserts desired SPD points: `inputs [k, b]`, `spd [k, m, m]` (or one `[m, m]`),
    /// Euclidean covariances as a scalar, `[n, n]` or `[k, n, n]`.
    #[pyo3(signature = (inputs, spd, covariances = None))]
    fn adapt(
        &mut self,
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        spd: &Bound<'_, PyAny>,
        covariances: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let b = self.inner.euclidean().input_dim();
        let x = matrix_or_column(&array(inputs, "inputs")?, "inputs", b)?;
        let (s, _) = square_matrices(&array(spd, "spd")?, "spd")?;
        let n = self.inner.euclidean().output_dim();
        let c = covariances_or_default(py, covariances, x.nrows(), n)?;
        let inner = &mut self.inner;
        py.detach(|| inner.adapt(x, &s, c)).py()
    }

    /// Drops every adaptation: back to the learned prior.
    fn clear_adaptation(&mut self) {
        self.inner.clear_adaptation();
    }

    /// SPD predictions `[Q, m, m]` at `queries [Q, b]` of the skill adapted to `spd` at
    /// `inputs` (as `adapt` takes them), leaving the skill unchanged.
    #[pyo3(signature = (inputs, spd, queries, covariances = None))]
    fn predict_adapted(
        &self,
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        spd: &Bound<'_, PyAny>,
        queries: &Bound<'_, PyAny>,
        covariances: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Py<PyAny>> {
        let (out, _) = self.adapted(py, Some((inputs, spd)), queries, covariances, None)?;
        Ok(out)
    }

    /// `(profile [Q, m, m], n_saturated)`: predictions at `queries` (adapted to `spd` at
    /// `inputs` when given) with every eigenvalue saturated to `[low, high]` in place of the
    /// SPD check; `n_saturated` counts the matrices that needed it.
    #[pyo3(signature = (queries, low, high, inputs = None, spd = None, covariances = None))]
    #[allow(clippy::too_many_arguments)]
    fn predict_saturated(
        &self,
        py: Python<'_>,
        queries: &Bound<'_, PyAny>,
        low: f64,
        high: f64,
        inputs: Option<&Bound<'_, PyAny>>,
        spd: Option<&Bound<'_, PyAny>>,
        covariances: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<(Py<PyAny>, usize)> {
        let points = match (inputs, spd) {
            (Some(i), Some(s)) => Some((i, s)),
            (None, None) => None,
            _ => {
                return Err(crate::errors::to_py(spdkmp::Error::InvalidParameter {
                    name: "inputs/spd".into(),
                    reason: "give both inputs and spd, or neither".into(),
                }))
            }
        };
        self.adapted(py, points, queries, covariances, Some((low, high)))
    }

    /// SPD predictions `[Q, m, m]` at `inputs [Q, b]`.
    fn predict(&self, py: Python<'_>, inputs: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        let q = self.inputs(inputs)?;
        let inner = &self.inner;
        let out = py.detach(|| inner.predict(&q)).py()?;
        let m = self.inner.matrix_dim();
        Ok(out_stack(py, &out, m, m).into_any().unbind())
    }

    /// Euclidean mean `[Q, n]` and covariance `[Q, n, n]` at `inputs [Q, b]`.
    fn predict_euclidean(
        &self,
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
    ) -> PyResult<(Py<PyAny>, Py<PyAny>)> {
        let q = self.inputs(inputs)?;
        let inner = &self.inner;
        let (m, c) = py.detach(|| inner.predict_euclidean(&q)).py()?;
        let n = self.inner.euclidean().output_dim();
        Ok((
            out_matrix(py, &m).into_any().unbind(),
            out_stack(py, &c, n, n).into_any().unbind(),
        ))
    }

    /// Euclidean vectors `[N, n]` of SPD matrices `[N, m, m]` under the skill's mapping.
    fn to_euclidean(&self, py: Python<'_>, spd: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        let (s, _) = square_matrices(&array(spd, "spd")?, "spd")?;
        let n = self.inner.euclidean().output_dim();
        let mut out = DMatrix::zeros(s.len(), n);
        for (i, x) in s.iter().enumerate() {
            let v = self
                .inner
                .to_euclidean(x)
                .map_err(|e| crate::core::spd::reindex(e, i))
                .py()?;
            out.set_row(i, &v.transpose());
        }
        Ok(out_matrix(py, &out).into_any().unbind())
    }

    /// SPD matrices `[N, m, m]` of Euclidean vectors `[N, n]`.
    #[allow(clippy::wrong_self_convention)] // mirrors `to_euclidean`; the skill holds the mapping
    fn from_euclidean(&self, py: Python<'_>, vectors: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        let n = self.inner.euclidean().output_dim();
        let v = matrix_or_column(&array(vectors, "vectors")?, "vectors", n)?;
        let out = (0..v.nrows())
            .map(|i| self.inner.from_euclidean(&v.row(i).transpose()))
            .collect::<spdkmp::Result<Vec<_>>>()
            .py()?;
        let m = self.inner.matrix_dim();
        Ok(out_stack(py, &out, m, m).into_any().unbind())
    }

    /// The skill as JSON text (the skill file format, ``docs/skill-format.md``).
    fn to_json(&self) -> String {
        self.inner.to_json()
    }
    /// A skill from JSON text; ``SkillFormatError`` if corrupt or of another format version.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(Self {
            inner: SpdSkill::from_json(text).py()?,
        })
    }
    /// Writes the skill file to ``path``.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        write_text(&path.to_string_lossy(), &self.inner.to_json())
    }
    /// Reads the skill file at ``path``; ``SkillFormatError`` when corrupt.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Self::from_json(&read_text(&path.to_string_lossy())?)
    }

    /// ``"cholesky"`` or ``"riemannian"``: the map of the SPD outputs to Euclidean space.
    #[getter]
    fn mapping(&self) -> &'static str {
        self.inner.mapping().name()
    }
    /// Karcher mean of the demonstrations (base of the log map), `None` under Cholesky.
    #[getter]
    fn base(&self, py: Python<'_>) -> Option<Py<PyAny>> {
        self.inner
            .base()
            .map(|b| out_square(py, std::slice::from_ref(b), false, b.nrows()).unbind())
    }
    /// m of the m×m SPD outputs.
    #[getter]
    fn matrix_dim(&self) -> usize {
        self.inner.matrix_dim()
    }
    /// Input dimension.
    #[getter]
    fn input_dim(&self) -> usize {
        self.inner.euclidean().input_dim()
    }
    /// Via-points added by ``adapt`` (cleared by ``clear_adaptation``).
    #[getter]
    fn n_added(&self) -> usize {
        self.inner.euclidean().kmp().added_points().len()
    }
    /// Kernel signal variance σf² of the KMP.
    #[getter]
    fn sigma_f2(&self) -> f64 {
        self.inner.euclidean().kmp().sigma_f2()
    }
    /// Kernel length scale r of the KMP.
    #[getter]
    fn r(&self) -> f64 {
        self.inner.euclidean().kmp().r()
    }
    /// GMR reference in Euclidean space: `(inputs [T, b], means [T, n], covariances [T, n, n])`.
    #[getter]
    fn reference(&self, py: Python<'_>) -> (Py<PyAny>, Py<PyAny>, Py<PyAny>) {
        reference_tuple(py, &self.inner.euclidean().reference())
    }

    fn __repr__(&self) -> String {
        format!(
            "SpdSkill(mapping={:?}, m={}, input_dim={}, n_added={}, {})",
            self.inner.mapping().name(),
            self.inner.matrix_dim(),
            self.inner.euclidean().input_dim(),
            self.inner.euclidean().kmp().added_points().len(),
            describe(self.inner.euclidean().params())
        )
    }
}
