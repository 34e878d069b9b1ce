//! `kmpgym.SpdSkill` and `kmpgym.TrajectorySkill` (Algorithm 1).

use nalgebra::DMatrix;
use numpy::IntoPyArray;
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use spdkmp::{
    InsertMode, KernelScale, KernelVariance, SkillParams, SpdMapping, SpdSkill, TrajectorySkill,
};

use super::gmm::{init_name, parse_init};
use super::kmp::insert_mode_name;
use crate::args::{Name, NonNegative};
use crate::convert::{
    array, covariances, matrix, matrix_or_column, out_matrix, out_square, out_stack,
    square_matrices, stacked_matrices, stacked_square,
};
use crate::errors::IntoPy;

/// The keyword options of `learn` (see `LEARN_DEFAULTS`).
const LEARN_OPTIONS: &[&str] = &[
    "n_components",
    "sigma_f2",
    "r",
    "lam",
    "lambda_c",
    "insert_mode",
    "reg_covar",
    "init",
    "seed",
    "max_iter",
    "tol",
    "center_outputs",
    "output_noise",
    "reference_inputs",
];

/// What `learn(..., **options)` parses into.
struct LearnOptions<'py> {
    params: SkillParams,
    mapping: SpdMapping,
    reference_inputs: Option<Bound<'py, PyAny>>,
}

/// Parses `learn`'s keyword options onto the core's defaults (`SkillParams::default()`,
/// `SpdMapping::default()`): the one place the defaults live. `lambda_c` follows `lam` unless
/// given; `sigma_f2`/`r` of `None` mean "from the data".
fn learn_options<'py>(
    options: Option<&Bound<'py, PyDict>>,
    with_mapping: bool,
) -> PyResult<LearnOptions<'py>> {
    let mut p = SkillParams::default();
    let mut mapping = SpdMapping::default();
    let mut reference_inputs = None;
    let mut lambda_c = None;
    let Some(options) = options else {
        return Ok(LearnOptions {
            params: p,
            mapping,
            reference_inputs,
        });
    };
    for (key, value) in options.iter() {
        let key: String = key.extract()?;
        let float = |v: &Bound<'py, PyAny>| -> PyResult<f64> { v.extract::<f64>() };
        let maybe = |v: &Bound<'py, PyAny>| -> PyResult<Option<f64>> { v.extract::<Option<f64>>() };
        match key.as_str() {
            "n_components" => {
                let n = value.extract::<NonNegative>()?.usize();
                p.gmm.n_components = n;
            }
            "sigma_f2" => {
                p.kmp.sigma_f2 =
                    maybe(&value)?.map_or(KernelVariance::MeanSquaredOutput, KernelVariance::Fixed)
            }
            "r" => p.kmp.r = maybe(&value)?.map_or(KernelScale::FromSpacing, KernelScale::Fixed),
            "lam" => p.kmp.lambda = float(&value)?,
            "lambda_c" => lambda_c = maybe(&value)?,
            "insert_mode" => {
                p.kmp.insert_mode = InsertMode::parse(&value.extract::<Name>()?.0).py()?
            }
            "reg_covar" => p.gmm.reg_covar = float(&value)?,
            "init" => p.gmm.init = parse_init(&value.extract::<Name>()?.0)?,
            "seed" => p.gmm.seed = value.extract::<NonNegative>()?.0,
            "max_iter" => p.gmm.max_iter = value.extract::<NonNegative>()?.usize(),
            "tol" => p.gmm.tol = float(&value)?,
            "center_outputs" => p.center_outputs = value.extract::<bool>()?,
            "output_noise" => p.output_noise = float(&value)?,
            "reference_inputs" if !value.is_none() => reference_inputs = Some(value.clone()),
            "reference_inputs" => {}
            "mapping" if with_mapping => {
                mapping = SpdMapping::parse(&value.extract::<Name>()?.0).py()?
            }
            other => {
                return Err(crate::errors::to_py(spdkmp::Error::InvalidParameter {
                    name: other.into(),
                    reason: format!(
                        "unknown option; learn takes {}{}",
                        if with_mapping { "mapping, " } else { "" },
                        LEARN_OPTIONS.join(", ")
                    ),
                }))
            }
        }
    }
    p.kmp.lambda_c = lambda_c.unwrap_or(p.kmp.lambda);
    p.validate().py()?;
    Ok(LearnOptions {
        params: p,
        mapping,
        reference_inputs,
    })
}

/// `LEARN_DEFAULTS`: the defaults of `learn`'s options, read from the core.
pub fn learn_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let p = SkillParams::default();
    let d = PyDict::new(py);
    d.set_item("mapping", SpdMapping::default().name())?;
    d.set_item("n_components", p.gmm.n_components)?;
    d.set_item("sigma_f2", py.None())?;
    d.set_item("r", py.None())?;
    d.set_item("lam", p.kmp.lambda)?;
    d.set_item("lambda_c", py.None())?;
    d.set_item("insert_mode", insert_mode_name(p.kmp.insert_mode))?;
    d.set_item("reg_covar", p.gmm.reg_covar)?;
    d.set_item("init", init_name(p.gmm.init))?;
    d.set_item("seed", p.gmm.seed)?;
    d.set_item("max_iter", p.gmm.max_iter)?;
    d.set_item("tol", p.gmm.tol)?;
    d.set_item("center_outputs", p.center_outputs)?;
    d.set_item("output_noise", p.output_noise)?;
    d.set_item("reference_inputs", py.None())?;
    Ok(d)
}

/// Outputs `[k, n]` (or one `[n]`) of inserted points.
fn read_outputs(outputs: &Bound<'_, PyAny>, n: usize) -> PyResult<DMatrix<f64>> {
    let oa = array(outputs, "outputs")?;
    if oa.ndim() == 1 && oa.shape()[0] == n {
        Ok(DMatrix::from_iterator(1, n, oa.data.iter().copied()))
    } else {
        matrix(&oa, "outputs", Some(n))
    }
}

fn read_reference_inputs(
    obj: Option<&Bound<'_, PyAny>>,
    b: usize,
) -> PyResult<Option<DMatrix<f64>>> {
    obj.map(|o| matrix_or_column(&array(o, "reference_inputs")?, "reference_inputs", b))
        .transpose()
}

fn read_text(path: &str) -> PyResult<String> {
    let bytes = std::fs::read(path)
        .map_err(|e| PyOSError::new_err(format!("cannot read skill file {path:?}: {e}")))?;
    // Not UTF-8 is a corrupt skill file, not an I/O failure.
    String::from_utf8(bytes).map_err(|e| {
        crate::errors::to_py(spdkmp::Error::Format(format!(
            "{path:?} is not UTF-8 text ({e}); skill files are JSON"
        )))
    })
}

fn write_text(path: &str, text: &str) -> PyResult<()> {
    std::fs::write(path, text)
        .map_err(|e| PyOSError::new_err(format!("cannot write skill file {path:?}: {e}")))
}

fn describe(p: &SkillParams) -> String {
    format!(
        "n_components={}, init={:?}, seed={}, lam={}, insert_mode={:?}",
        p.gmm.n_components,
        init_name(p.gmm.init),
        p.gmm.seed,
        p.kmp.lambda,
        insert_mode_name(p.kmp.insert_mode)
    )
}

/// A skill over SPD outputs.
#[pyclass(name = "SpdSkill", module = "kmpgym._spdkmp")]
pub struct PySpdSkill {
    inner: SpdSkill,
}

impl PySpdSkill {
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
        let LearnOptions {
            params,
            mapping,
            reference_inputs,
        } = learn_options(options, true)?;
        let x = stacked_matrices(&array(inputs, "inputs")?, "inputs")?;
        let s = stacked_square(&array(spd, "spd")?, "spd")?;
        let b = x.first().map_or(1, |m| m.ncols());
        let refs = read_reference_inputs(reference_inputs.as_ref(), b)?;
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
        let q = matrix_or_column(
            &array(inputs, "inputs")?,
            "inputs",
            self.inner.euclidean().input_dim(),
        )?;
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
        let q = matrix_or_column(
            &array(inputs, "inputs")?,
            "inputs",
            self.inner.euclidean().input_dim(),
        )?;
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
                .map_err(|e| super::spd::reindex(e, i))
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

fn reference_tuple(py: Python<'_>, r: &spdkmp::RefPoints) -> (Py<PyAny>, Py<PyAny>, Py<PyAny>) {
    let n = r.means.ncols();
    (
        out_matrix(py, &r.inputs).into_any().unbind(),
        out_matrix(py, &r.means).into_any().unbind(),
        out_stack(py, &r.covariances, n, n).into_any().unbind(),
    )
}

fn covariances_or_default(
    py: Python<'_>,
    obj: Option<&Bound<'_, PyAny>>,
    k: usize,
    n: usize,
) -> PyResult<Vec<DMatrix<f64>>> {
    match obj {
        Some(o) => covariances(o, k, n, "covariances"),
        None => covariances(&1e-8f64.into_pyobject(py)?.into_any(), k, n, "covariances"),
    }
}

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
        let LearnOptions {
            params,
            reference_inputs,
            ..
        } = learn_options(options, false)?;
        let x = stacked_matrices(&array(inputs, "inputs")?, "inputs")?;
        let y = stacked_matrices(&array(outputs, "outputs")?, "outputs")?;
        let b = x.first().map_or(1, |m| m.ncols());
        let refs = read_reference_inputs(reference_inputs.as_ref(), b)?;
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

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySpdSkill>()?;
    m.add_class::<PyTrajectorySkill>()
}
