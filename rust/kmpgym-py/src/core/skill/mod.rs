//! `kmpgym.SpdSkill` (`spd_skill`) and `kmpgym.TrajectorySkill` (`trajectory_skill`),
//! Algorithm 1; this module parses what both take (`learn`'s options, inserted points,
//! skill files).

mod spd_skill;
mod trajectory_skill;

pub use spd_skill::PySpdSkill;
pub use trajectory_skill::PyTrajectorySkill;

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
pub(super) fn read_outputs(outputs: &Bound<'_, PyAny>, n: usize) -> PyResult<DMatrix<f64>> {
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

/// What both skills' `learn` read before learning: the parameters, the SPD mapping, the
/// demonstration inputs `[L, T, b]` and the optional reference inputs.
type LearnInputs = (
    SkillParams,
    SpdMapping,
    Vec<DMatrix<f64>>,
    Option<DMatrix<f64>>,
);

fn learn_inputs(
    inputs: &Bound<'_, PyAny>,
    options: Option<&Bound<'_, PyDict>>,
    with_mapping: bool,
) -> PyResult<LearnInputs> {
    let LearnOptions {
        params,
        mapping,
        reference_inputs,
    } = learn_options(options, with_mapping)?;
    let x = stacked_matrices(&array(inputs, "inputs")?, "inputs")?;
    let b = x.first().map_or(1, |m| m.ncols());
    let refs = read_reference_inputs(reference_inputs.as_ref(), b)?;
    Ok((params, mapping, x, refs))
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

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySpdSkill>()?;
    m.add_class::<PyTrajectorySkill>()
}
