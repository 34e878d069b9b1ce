//! One Python exception class per core error kind. The classes are defined in
//! `kmpgym/errors.py` (so that they can subclass both `KmpgymError` and `ValueError`).

use pyo3::prelude::*;
use pyo3::types::PyDict;
use spdkmp::Error;

/// Converts a core error into the matching `kmpgym.errors` exception, with its fields as
/// attributes.
pub fn to_py(err: Error) -> PyErr {
    Python::attach(|py| match build(py, &err) {
        Ok(e) => e,
        Err(e) => e,
    })
}

fn build(py: Python<'_>, err: &Error) -> PyResult<PyErr> {
    let module = py.import("kmpgym.errors")?;
    let attrs = PyDict::new(py);
    let class = match err {
        Error::NotSpd {
            index,
            min_eigenvalue,
        } => {
            attrs.set_item("index", index)?;
            attrs.set_item("min_eigenvalue", min_eigenvalue)?;
            "NotSpdError"
        }
        Error::NotSymmetric { index, asymmetry } => {
            attrs.set_item("index", index)?;
            attrs.set_item("asymmetry", asymmetry)?;
            "NotSymmetricError"
        }
        Error::Shape {
            what,
            expected,
            got,
        } => {
            attrs.set_item("what", what)?;
            attrs.set_item("expected", expected)?;
            attrs.set_item("got", got)?;
            "ShapeError"
        }
        Error::NonFinite { what, index } => {
            attrs.set_item("what", what)?;
            attrs.set_item("index", index)?;
            "NonFiniteError"
        }
        Error::InvalidParameter { name, .. } => {
            attrs.set_item("name", name)?;
            "InvalidParameterError"
        }
        Error::Convergence { what, .. } => {
            attrs.set_item("what", what)?;
            "ConvergenceError"
        }
        Error::Format(_) => "SkillFormatError",
        Error::TooLarge { what, size, limit } => {
            attrs.set_item("what", what)?;
            attrs.set_item("size", size)?;
            attrs.set_item("limit", limit)?;
            "ProblemTooLargeError"
        }
        Error::Overflow { what } => {
            attrs.set_item("what", what)?;
            "NumericalOverflowError"
        }
    };
    let exc = module.getattr(class)?.call1((err.to_string(),))?;
    for (k, v) in attrs.iter() {
        exc.setattr(k.cast_into::<pyo3::types::PyString>()?, v)?;
    }
    Ok(PyErr::from_value(exc))
}

/// `Result` of the core into `PyResult`.
pub trait IntoPy<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for spdkmp::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// Converts a native-runner error into the matching `kmpgym.errors` exception.
pub fn sim_to_py(err: mjsim::SimError) -> PyErr {
    use mjsim::SimError as S;
    let core = match &err {
        S::Shape {
            what,
            expected,
            got,
        } => Some(Error::Shape {
            what: what.clone(),
            expected: expected.clone(),
            got: got.clone(),
        }),
        S::NonFinite { what, step } => Some(Error::NonFinite {
            what: what.clone(),
            index: *step,
        }),
        S::Parameter { name, reason } => Some(Error::InvalidParameter {
            name: name.clone(),
            reason: reason.clone(),
        }),
        S::Convergence { what, reason } => Some(Error::Convergence {
            what: what.clone(),
            reason: reason.clone(),
        }),
        _ => None,
    };
    if let Some(e) = core {
        return to_py(e);
    }
    let class = match &err {
        S::Library { .. } => "MujocoLibraryError",
        S::Version { .. } => "MujocoVersionError",
        S::Simulation(_) => "SimulationError",
        S::InUse => "ConcurrentUseError",
        _ => "InvalidModelError",
    };
    Python::attach(|py| {
        let made = py
            .import("kmpgym.errors")
            .and_then(|m| m.getattr(class))
            .and_then(|c| c.call1((err.to_string(),)));
        match made {
            Ok(exc) => PyErr::from_value(exc),
            Err(e) => e,
        }
    })
}
