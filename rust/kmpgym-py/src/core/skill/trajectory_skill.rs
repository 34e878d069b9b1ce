//! `kmpgym.TrajectorySkill`: vector outputs (e.g. positions over time).

use super::*;

/// A skill over vector outputs (e.g. positions over time).
#[pyclass(name = "TrajectorySkill", module = "kmpgym._spdkmp")]
pub struct PyTrajectorySkill {
    inner: TrajectorySkill,
}

#[pymethods]
impl PyTrajectorySkill {
    /// An independent copy (its adaptation included): adapting one never changes the other.
    fn copy(&self) -> Self {
        Self {
            inner: self.inner.clone(),
        }
    }

    /// Learns from demonstrations: `inputs [L, T, b]`, `outputs [L, T, n]`; options (and
    /// their defaults) as in `LEARN_DEFAULTS`, without `mapping`.
    #[staticmethod]
    #[pyo3(signature = (inputs, outputs, **options))]
    fn learn(
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        outputs: &Bound<'_, PyAny>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let (params, _, x, refs) = learn_inputs(inputs, options, false)?;
        let y = stacked_matrices(&array(outputs, "outputs")?, "outputs")?;
        let inner = py
            .detach(|| TrajectorySkill::learn(params, &x, &y, refs))
            .py()?;
        Ok(Self { inner })
    }

    /// Inserts desired points: `inputs [k, b]`, `outputs [k, n]`, covariances as for `SpdSkill.adapt`.
    #[pyo3(signature = (inputs, outputs, covariances = None))]
    fn adapt(
        &mut self,
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        outputs: &Bound<'_, PyAny>,
        covariances: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let x = matrix_or_column(&array(inputs, "inputs")?, "inputs", self.inner.input_dim())?;
        let n = self.inner.output_dim();
        let y = read_outputs(outputs, n)?;
        let c = covariances_or_default(py, covariances, x.nrows(), n)?;
        let inner = &mut self.inner;
        py.detach(|| inner.adapt(x, y, c)).py()
    }

    /// Drops every adaptation: back to the learned prior.
    fn clear_adaptation(&mut self) {
        self.inner.clear_adaptation();
    }

    /// Mean prediction `[Q, n]` at `queries [Q, b]` of the skill adapted to `outputs` at
    /// `inputs` (as `adapt` takes them), leaving the skill unchanged.
    #[pyo3(signature = (inputs, outputs, queries, covariances = None))]
    fn predict_adapted(
        &self,
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        outputs: &Bound<'_, PyAny>,
        queries: &Bound<'_, PyAny>,
        covariances: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Py<PyAny>> {
        let b = self.inner.input_dim();
        let x = matrix_or_column(&array(inputs, "inputs")?, "inputs", b)?;
        let q = matrix_or_column(&array(queries, "queries")?, "queries", b)?;
        let n = self.inner.output_dim();
        let y = read_outputs(outputs, n)?;
        let c = covariances_or_default(py, covariances, x.nrows(), n)?;
        let inner = &self.inner;
        let m = py.detach(|| inner.predict_adapted(x, y, c, &q)).py()?;
        Ok(out_matrix(py, &m).into_any().unbind())
    }

    /// Mean prediction `[Q, n]` at `inputs [Q, b]`.
    fn predict(&self, py: Python<'_>, inputs: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        let q = matrix_or_column(&array(inputs, "inputs")?, "inputs", self.inner.input_dim())?;
        let inner = &self.inner;
        let m = py.detach(|| inner.predict(&q)).py()?;
        Ok(out_matrix(py, &m).into_any().unbind())
    }

    /// Mean `[Q, n]` and covariance `[Q, n, n]`.
    fn predict_with_covariance(
        &self,
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
    ) -> PyResult<(Py<PyAny>, Py<PyAny>)> {
        let q = matrix_or_column(&array(inputs, "inputs")?, "inputs", self.inner.input_dim())?;
        let inner = &self.inner;
        let (m, c) = py.detach(|| inner.predict_with_covariance(&q)).py()?;
        let n = self.inner.output_dim();
        Ok((
            out_matrix(py, &m).into_any().unbind(),
            out_stack(py, &c, n, n).into_any().unbind(),
        ))
    }

    /// The skill as JSON text (the skill file format, ``docs/skill-format.md``).
    fn to_json(&self) -> String {
        self.inner.to_json()
    }
    /// A skill from JSON text; ``SkillFormatError`` if corrupt or of another format version.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(Self {
            inner: TrajectorySkill::from_json(text).py()?,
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

    /// Input dimension.
    #[getter]
    fn input_dim(&self) -> usize {
        self.inner.input_dim()
    }
    /// Output dimension.
    #[getter]
    fn output_dim(&self) -> usize {
        self.inner.output_dim()
    }
    /// Via-points added by ``adapt`` (cleared by ``clear_adaptation``).
    #[getter]
    fn n_added(&self) -> usize {
        self.inner.kmp().added_points().len()
    }
    /// Kernel signal variance σf² of the KMP.
    #[getter]
    fn sigma_f2(&self) -> f64 {
        self.inner.kmp().sigma_f2()
    }
    /// Kernel length scale r of the KMP.
    #[getter]
    fn r(&self) -> f64 {
        self.inner.kmp().r()
    }
    /// The GMR reference the KMP was fitted to: ``(inputs, means, covariances)``.
    #[getter]
    fn reference(&self, py: Python<'_>) -> (Py<PyAny>, Py<PyAny>, Py<PyAny>) {
        reference_tuple(py, &self.inner.reference())
    }

    fn __repr__(&self) -> String {
        format!(
            "TrajectorySkill(input_dim={}, output_dim={}, n_added={}, {})",
            self.inner.input_dim(),
            self.inner.output_dim(),
            self.inner.kmp().added_points().len(),
            describe(self.inner.params())
        )
    }
}
