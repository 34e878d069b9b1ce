//! `kmpgym.Kmp`.

use pyo3::prelude::*;
use spdkmp::{InsertMode, KernelScale, KernelVariance, Kmp, KmpParams, RefPoints};

use crate::args::Name;
use crate::convert::{array, covariances, matrix, matrix_or_column, out_matrix, out_stack};
use crate::errors::IntoPy;

pub fn kmp_params(
    sigma_f2: Option<f64>,
    r: Option<f64>,
    lam: f64,
    lambda_c: Option<f64>,
    insert_mode: &str,
) -> PyResult<KmpParams> {
    let mode = InsertMode::parse(insert_mode).py()?;
    let p = KmpParams::new()
        .sigma_f2(sigma_f2.map_or(KernelVariance::MeanSquaredOutput, KernelVariance::Fixed))
        .r(r.map_or(KernelScale::FromSpacing, KernelScale::Fixed))
        .lambda(lam)
        .lambda_c(lambda_c.unwrap_or(lam))
        .insert_mode(mode);
    p.validate().py()?;
    Ok(p)
}

pub fn insert_mode_name(m: InsertMode) -> &'static str {
    m.name()
}

/// Reads `(inputs [k, b], means [k, n], covariances)`.
pub fn points(
    inputs: &Bound<'_, PyAny>,
    means: &Bound<'_, PyAny>,
    covs: &Bound<'_, PyAny>,
    b: Option<usize>,
    n: Option<usize>,
) -> PyResult<RefPoints> {
    let ia = array(inputs, "inputs")?;
    let x = match b {
        Some(b) => matrix_or_column(&ia, "inputs", b)?,
        None if ia.ndim() == 1 => matrix_or_column(&ia, "inputs", 1)?,
        None => matrix(&ia, "inputs", None)?,
    };
    let ma = array(means, "means")?;
    let y = match n {
        Some(n) => matrix_or_column(&ma, "means", n)?,
        None => matrix(&ma, "means", None)?,
    };
    let k = x.nrows();
    let n = y.ncols();
    let c = covariances(covs, k, n, "covariances")?;
    Ok(RefPoints {
        inputs: x,
        means: y,
        covariances: c,
    })
}

/// Kernelized Movement Primitive over reference points.
#[pyclass(name = "Kmp", module = "kmpgym._spdkmp")]
pub struct PyKmp {
    inner: Kmp,
}

#[pymethods]
impl PyKmp {
    #[new]
    #[pyo3(signature = (inputs, means, covariances, *, sigma_f2 = None, r = None, lam = 1.0, lambda_c = None, insert_mode = Name("append".into())),
        text_signature = "(inputs, means, covariances, *, sigma_f2=None, r=None, lam=1.0, lambda_c=None, insert_mode='append')")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        means: &Bound<'_, PyAny>,
        covariances: &Bound<'_, PyAny>,
        sigma_f2: Option<f64>,
        r: Option<f64>,
        lam: f64,
        lambda_c: Option<f64>,
        insert_mode: Name,
    ) -> PyResult<Self> {
        let params = kmp_params(sigma_f2, r, lam, lambda_c, &insert_mode.0)?;
        let reference = points(inputs, means, covariances, None, None)?;
        let inner = py.detach(|| Kmp::fit(params, reference)).py()?;
        Ok(Self { inner })
    }

    /// Inserts desired points (eq. 15); the stored factor is extended, not refactored.
    #[pyo3(signature = (inputs, means, covariances = None))]
    fn add_points(
        &mut self,
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        means: &Bound<'_, PyAny>,
        covariances: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let default = 1e-8f64.into_pyobject(py)?.into_any();
        let covs = covariances.unwrap_or(&default);
        let p = points(
            inputs,
            means,
            covs,
            Some(self.inner.input_dim()),
            Some(self.inner.output_dim()),
        )?;
        let inner = &mut self.inner;
        py.detach(|| inner.add_points(p)).py()
    }

    /// Removes all inserted points (no refit).
    fn clear_points(&mut self) {
        self.inner.clear_points();
    }

    /// Mean `[Q, n]` (and covariance `[Q, n, n]` when `return_cov`) at `queries` `[Q, b]`.
    #[pyo3(signature = (queries, return_cov = false))]
    fn predict(
        &self,
        py: Python<'_>,
        queries: &Bound<'_, PyAny>,
        return_cov: bool,
    ) -> PyResult<Py<PyAny>> {
        let q = matrix_or_column(
            &array(queries, "queries")?,
            "queries",
            self.inner.input_dim(),
        )?;
        let n = self.inner.output_dim();
        let inner = &self.inner;
        if return_cov {
            let (m, c) = py.detach(|| inner.predict(&q)).py()?;
            let t = (out_matrix(py, &m), out_stack(py, &c, n, n));
            Ok(t.into_pyobject(py)?.into_any().unbind())
        } else {
            let m = py.detach(|| inner.predict_mean(&q)).py()?;
            Ok(out_matrix(py, &m).into_any().unbind())
        }
    }

    /// Kernel signal variance σf² (from the data when not given).
    #[getter]
    fn sigma_f2(&self) -> f64 {
        self.inner.sigma_f2()
    }
    /// Kernel length scale r (from the input spacing when not given).
    #[getter]
    fn r(&self) -> f64 {
        self.inner.r()
    }
    /// Regularisation λ of the mean prediction.
    #[getter]
    fn lam(&self) -> f64 {
        self.inner.params().lambda
    }
    /// Regularisation λ_c of the covariance prediction.
    #[getter]
    fn lambda_c(&self) -> f64 {
        self.inner.params().lambda_c
    }
    /// How added points combine with the reference: "append" or "replace".
    #[getter]
    fn insert_mode(&self) -> &'static str {
        insert_mode_name(self.inner.params().insert_mode)
    }
    /// Points of the KMP system: the reference plus the added ones.
    #[getter]
    fn n_points(&self) -> usize {
        self.inner.len()
    }
    /// Points added by ``add_points`` (via-points).
    #[getter]
    fn n_added(&self) -> usize {
        self.inner.added_points().len()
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

    fn __repr__(&self) -> String {
        format!(
            "Kmp(n_points={}, n_added={}, input_dim={}, output_dim={}, sigma_f2={:.4e}, r={:.4e}, lam={})",
            self.inner.len(),
            self.inner.added_points().len(),
            self.inner.input_dim(),
            self.inner.output_dim(),
            self.inner.sigma_f2(),
            self.inner.r(),
            self.inner.params().lambda
        )
    }
}

/// How this process runs the KMP numerics: ``{"kernel_simd", "threads",
/// "subnormals_flushed"}`` (benchmarks print it next to their timings).
#[pyfunction]
fn numerics_info(py: Python<'_>) -> PyResult<Bound<'_, pyo3::types::PyDict>> {
    let info = spdkmp::numerics_info();
    let d = pyo3::types::PyDict::new(py);
    d.set_item("kernel_simd", info.kernel_simd)?;
    d.set_item("threads", info.threads)?;
    d.set_item("subnormals_flushed", info.subnormals_flushed)?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyKmp>()?;
    m.add_function(wrap_pyfunction!(numerics_info, m)?)
}
