//! The one mapping from Rust errors to Python exceptions: one `kmpgym.errors` class per error
//! kind of the core (`spdkmp::Error`, which is also the runner's input vocabulary) and of the
//! runner (`mjsim::SimError`). The classes live in `kmpgym/errors.py` (so that they can
//! subclass both `KmpgymError` and `ValueError`); they are resolved once, on the first
//! error raised.

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::IntoPyObjectExt;
use spdkmp::Error;

/// Every exception class the bindings raise (all defined in `kmpgym/errors.py`).
const CLASSES: [&str; 15] = [
    "NotSpdError",
    "NotSymmetricError",
    "ShapeError",
    "NonFiniteError",
    "InvalidParameterError",
    "ConvergenceError",
    "SkillFormatError",
    "ProblemTooLargeError",
    "NumericalOverflowError",
    "MujocoLibraryError",
    "MujocoVersionError",
    "SimulationError",
    "ConcurrentUseError",
    "InvalidModelError",
    "KmpgymError",
];

/// The classes of [`CLASSES`], resolved once (on the first error raised).
static RESOLVED: PyOnceLock<Vec<Py<PyAny>>> = PyOnceLock::new();

fn class<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    let classes = RESOLVED.get_or_try_init(py, || {
        let module = py.import("kmpgym.errors")?;
        CLASSES
            .iter()
            .map(|c| module.getattr(*c).map(Bound::unbind))
            .collect::<PyResult<Vec<_>>>()
    })?;
    debug_assert!(CLASSES.contains(&name), "unknown exception class {name}");
    let i = CLASSES
        .iter()
        .position(|c| *c == name)
        .unwrap_or(CLASSES.len() - 1);
    Ok(classes[i].bind(py).clone())
}

/// `kmpgym.errors.<class>(message)` with `attrs` set on it.
pub fn exception(class_name: &str, message: String, attrs: &[(&str, Py<PyAny>)]) -> PyErr {
    Python::attach(|py| {
        let made = (|| -> PyResult<PyErr> {
            let exc = class(py, class_name)?.call1((message,))?;
            for (name, value) in attrs {
                exc.setattr(*name, value.bind(py))?;
            }
            Ok(PyErr::from_value(exc))
        })();
        made.unwrap_or_else(|e| e)
    })
}

/// A Python object of `value` (`None` if it cannot be converted, which these types always can).
fn obj<'py, T: IntoPyObject<'py> + Clone>(py: Python<'py>, value: &T) -> Py<PyAny> {
    match value.clone().into_bound_py_any(py) {
        Ok(v) => v.unbind(),
        Err(_) => py.None(),
    }
}

/// Converts a core error into the matching `kmpgym.errors` exception, with its fields as
/// attributes.
pub fn to_py(err: Error) -> PyErr {
    let message = err.to_string();
    Python::attach(|py| {
        let (class, attrs): (&str, Vec<(&str, Py<PyAny>)>) = match &err {
            Error::NotSpd {
                index,
                min_eigenvalue,
            } => (
                "NotSpdError",
                vec![
                    ("index", obj(py, index)),
                    ("min_eigenvalue", obj(py, min_eigenvalue)),
                ],
            ),
            Error::NotSymmetric { index, asymmetry } => (
                "NotSymmetricError",
                vec![("index", obj(py, index)), ("asymmetry", obj(py, asymmetry))],
            ),
            Error::Shape {
                what,
                expected,
                got,
            } => (
                "ShapeError",
                vec![
                    ("what", obj(py, what)),
                    ("expected", obj(py, expected)),
                    ("got", obj(py, got)),
                ],
            ),
            Error::NonFinite { what, index } => (
                "NonFiniteError",
                vec![("what", obj(py, what)), ("index", obj(py, index))],
            ),
            Error::InvalidParameter { name, .. } => {
                ("InvalidParameterError", vec![("name", obj(py, name))])
            }
            Error::Convergence { what, .. } => ("ConvergenceError", vec![("what", obj(py, what))]),
            Error::Format(_) => ("SkillFormatError", vec![]),
            Error::TooLarge { what, size, limit } => (
                "ProblemTooLargeError",
                vec![
                    ("what", obj(py, what)),
                    ("size", obj(py, size)),
                    ("limit", obj(py, limit)),
                ],
            ),
            Error::Overflow { what } => ("NumericalOverflowError", vec![("what", obj(py, what))]),
        };
        exception(class, message, &attrs)
    })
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

/// Converts a native-runner error into the matching `kmpgym.errors` exception; bad input
/// is the core's vocabulary (`SimError::Input`) and maps like the core's errors.
pub fn sim_to_py(err: mjsim::SimError) -> PyErr {
    use mjsim::SimError as S;
    let class = match err {
        S::Input(core) => return to_py(core),
        S::Library { .. } => "MujocoLibraryError",
        S::Version { .. } => "MujocoVersionError",
        S::Simulation(_) => "SimulationError",
        S::InUse => "ConcurrentUseError",
        S::Model(_) => "InvalidModelError",
    };
    exception(class, err.to_string(), &[])
}
