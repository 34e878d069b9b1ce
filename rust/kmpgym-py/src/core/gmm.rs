//! `kmpgym.Gmm` and `kmpgym.gmr`.

use numpy::ndarray::Array1;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use spdkmp::{Error, Gmm, GmmInit, GmmParams};

use crate::args::{Name, NonNegative};
use crate::convert::{array, matrix, out_matrix, out_stack, shape_err, square_matrices};
use crate::errors::{to_py, IntoPy};

pub fn parse_init(name: &str) -> PyResult<GmmInit> {
    GmmInit::parse(name).py()
}

pub fn init_name(init: GmmInit) -> &'static str {
    init.name()
}

/// Gaussian mixture with full covariances fitted by EM.
#[pyclass(name = "Gmm", module = "kmpgym._spdkmp")]
pub struct PyGmm {
    params: GmmParams,
    model: Option<Gmm>,
    history: Vec<f64>,
    n_iter: usize,
    converged: bool,
}

impl PyGmm {
    fn fitted(&self) -> PyResult<&Gmm> {
        self.model.as_ref().ok_or_else(|| {
            to_py(Error::InvalidParameter {
                name: "model".into(),
                reason: "the GMM is not fitted yet; call fit() first".into(),
            })
        })
    }
}

pub fn gmm_from_arrays(
    weights: &Bound<'_, PyAny>,
    means: &Bound<'_, PyAny>,
    covariances: &Bound<'_, PyAny>,
) -> PyResult<Gmm> {
    let w = array(weights, "weights")?;
    if w.ndim() != 1 {
        return Err(shape_err("weights", "(G,)", w.shape()));
    }
    let g = w.shape()[0];
    let mu = matrix(&array(means, "means")?, "means", None)?;
    if mu.nrows() != g {
        return Err(shape_err(
            "means",
            &format!("({g}, D)"),
            &[mu.nrows(), mu.ncols()],
        ));
    }
    let (covs, _) = square_matrices(&array(covariances, "covariances")?, "covariances")?;
    let model = Gmm {
        weights: w.data.iter().copied().collect(),
        means: (0..g).map(|k| mu.row(k).transpose()).collect(),
        covariances: covs,
    };
    model.validate(mu.ncols()).py()?;
    Ok(model)
}

#[pymethods]
impl PyGmm {
    #[new]
    #[pyo3(signature = (n_components, *, max_iter = NonNegative(100), tol = 1e-6, reg_covar = 1e-6, init = Name("equal_bins".into()), seed = NonNegative(0)),
        text_signature = "(n_components, *, max_iter=100, tol=1e-6, reg_covar=1e-6, init='equal_bins', seed=0)")]
    fn new(
        n_components: NonNegative,
        max_iter: NonNegative,
        tol: f64,
        reg_covar: f64,
        init: Name,
        seed: NonNegative,
    ) -> PyResult<Self> {
        let params = GmmParams::new(n_components.usize())
            .max_iter(max_iter.usize())
            .tol(tol)
            .reg_covar(reg_covar)
            .init(parse_init(&init.0)?)
            .seed(seed.0);
        params.validate().py()?;
        Ok(Self {
            params,
            model: None,
            history: vec![],
            n_iter: 0,
            converged: false,
        })
    }

    /// Fits to `data` `[N, D]`; returns `self`.
    fn fit<'py>(
        mut slf: PyRefMut<'py, Self>,
        data: &Bound<'py, PyAny>,
    ) -> PyResult<PyRefMut<'py, Self>> {
        let x = matrix(&array(data, "data")?, "data", None)?;
        let params = slf.params.clone();
        let fit = slf.py().detach(|| params.fit(&x)).py()?;
        slf.model = Some(fit.model);
        slf.history = fit.log_likelihood;
        slf.n_iter = fit.n_iter;
        slf.converged = fit.converged;
        Ok(slf)
    }

    /// Runs EM from given initial parameters; returns `self`.
    fn fit_from<'py>(
        mut slf: PyRefMut<'py, Self>,
        data: &Bound<'py, PyAny>,
        weights: &Bound<'py, PyAny>,
        means: &Bound<'py, PyAny>,
        covariances: &Bound<'py, PyAny>,
    ) -> PyResult<PyRefMut<'py, Self>> {
        let x = matrix(&array(data, "data")?, "data", None)?;
        let init = gmm_from_arrays(weights, means, covariances)?;
        let params = slf.params.clone();
        let fit = slf.py().detach(|| params.fit_from(&x, init)).py()?;
        slf.model = Some(fit.model);
        slf.history = fit.log_likelihood;
        slf.n_iter = fit.n_iter;
        slf.converged = fit.converged;
        Ok(slf)
    }

    /// Mean per-sample log-likelihood of data [N ≥ 1, D].
    fn score(&self, data: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x = matrix(&array(data, "data")?, "data", None)?;
        self.fitted()?.score(&x).py()
    }

    /// Posterior responsibilities [N, G]; ``NumericalOverflowError`` for a point too far
    /// from every component.
    fn predict_proba<'py>(&self, py: Python<'py>, data: &Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
        let x = matrix(&array(data, "data")?, "data", None)?;
        let p = self.fitted()?.predict_proba(&x).py()?;
        Ok(out_matrix(py, &p).into_any().unbind())
    }

    /// GMR of the fitted model: conditional mean `[Q, O]` and covariance `[Q, O, O]`.
    fn regress<'py>(
        &self,
        py: Python<'py>,
        inputs: &Bound<'py, PyAny>,
        in_dims: Vec<NonNegative>,
        out_dims: Vec<NonNegative>,
    ) -> PyResult<(Py<PyAny>, Py<PyAny>)> {
        run_gmr(py, self.fitted()?.clone(), inputs, in_dims, out_dims)
    }

    /// Number of mixture components G.
    #[getter]
    fn n_components(&self) -> usize {
        self.params.n_components
    }
    /// Mixing weights π_g, shape [G] (after a fit).
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Py<PyAny>> {
        Ok(Array1::from_vec(self.fitted()?.weights.clone())
            .into_pyarray(py)
            .into_any()
            .unbind())
    }
    /// Component means μ_g, shape [G, D] (after a fit).
    #[getter]
    fn means<'py>(&self, py: Python<'py>) -> PyResult<Py<PyAny>> {
        let m = self.fitted()?;
        let d = m.dim();
        let mat = nalgebra::DMatrix::from_fn(m.n_components(), d, |k, i| m.means[k][i]);
        Ok(out_matrix(py, &mat).into_any().unbind())
    }
    /// Component covariances Σ_g, shape [G, D, D] (after a fit).
    #[getter]
    fn covariances<'py>(&self, py: Python<'py>) -> PyResult<Py<PyAny>> {
        let m = self.fitted()?;
        let d = m.dim();
        Ok(out_stack(py, &m.covariances, d, d).into_any().unbind())
    }
    /// Mean per-sample log-likelihood at the start of each EM iteration.
    #[getter]
    fn log_likelihood_history<'py>(&self, py: Python<'py>) -> Py<PyAny> {
        Array1::from_vec(self.history.clone())
            .into_pyarray(py)
            .into_any()
            .unbind()
    }
    /// EM iterations the last fit ran.
    #[getter]
    fn n_iter(&self) -> usize {
        self.n_iter
    }
    /// Whether the last fit met its tolerance.
    #[getter]
    fn converged(&self) -> bool {
        self.converged
    }

    fn __repr__(&self) -> String {
        format!(
            "Gmm(n_components={}, init={:?}, seed={}, fitted={})",
            self.params.n_components,
            init_name(self.params.init),
            self.params.seed,
            self.model.is_some()
        )
    }
}

fn run_gmr(
    py: Python<'_>,
    model: Gmm,
    inputs: &Bound<'_, PyAny>,
    in_dims: Vec<NonNegative>,
    out_dims: Vec<NonNegative>,
) -> PyResult<(Py<PyAny>, Py<PyAny>)> {
    let in_dims: Vec<usize> = in_dims.into_iter().map(NonNegative::usize).collect();
    let out_dims: Vec<usize> = out_dims.into_iter().map(NonNegative::usize).collect();
    let a = array(inputs, "inputs")?;
    let x = if a.ndim() == 1 && in_dims.len() == 1 {
        nalgebra::DMatrix::from_iterator(a.shape()[0], 1, a.data.iter().copied())
    } else {
        matrix(&a, "inputs", Some(in_dims.len()))?
    };
    let p = py
        .detach(|| spdkmp::gmr(&model, &x, &in_dims, &out_dims))
        .py()?;
    let o = out_dims.len();
    let covs = numpy::ndarray::Array3::from_shape_vec((p.means.nrows(), o, o), p.covariances)
        .expect("GMR returns Q·O·O covariance entries");
    Ok((
        out_matrix(py, &p.means).into_any().unbind(),
        numpy::IntoPyArray::into_pyarray(covs, py)
            .into_any()
            .unbind(),
    ))
}

/// GMR (eqs. 7–10) of a mixture given by its parameters.
#[pyfunction]
fn gmr<'py>(
    py: Python<'py>,
    weights: &Bound<'py, PyAny>,
    means: &Bound<'py, PyAny>,
    covariances: &Bound<'py, PyAny>,
    inputs: &Bound<'py, PyAny>,
    in_dims: Vec<NonNegative>,
    out_dims: Vec<NonNegative>,
) -> PyResult<(Py<PyAny>, Py<PyAny>)> {
    let model = gmm_from_arrays(weights, means, covariances)?;
    run_gmr(py, model, inputs, in_dims, out_dims)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyGmm>()?;
    m.add_function(wrap_pyfunction!(gmr, m)?)?;
    Ok(())
}
