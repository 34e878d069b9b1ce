//! Argument types that turn what pyo3 would reject with an untyped `OverflowError` or
//! `TypeError` (a negative count, `None` for a name) into `kmpgym.errors`
//! `InvalidParameterError`s that say what is expected.

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyInt, PyString};

/// `kmpgym.errors.InvalidParameterError(reason)` (pyo3 does not tell a conversion which
/// argument it converts; the traceback's call and the message say it).
fn invalid(reason: String) -> PyErr {
    let name = Python::attach(|py| "".into_pyobject(py).map(|s| s.into_any().unbind()));
    let attrs = name.map(|n| vec![("name", n)]).unwrap_or_default();
    crate::errors::exception("InvalidParameterError", reason, &attrs)
}

/// A count, index or seed: a Python int in `[0, 2^64)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NonNegative(pub u64);

impl NonNegative {
    pub fn usize(self) -> usize {
        usize::try_from(self.0).unwrap_or(usize::MAX)
    }
}

impl<'a, 'py> FromPyObject<'a, 'py> for NonNegative {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        if obj.is_instance_of::<PyBool>() || !obj.is_instance_of::<PyInt>() {
            return Err(invalid(format!(
                "expected a non-negative integer (a count, index or seed), got {}",
                obj.repr().map_or_else(|_| "?".into(), |r| r.to_string())
            )));
        }
        obj.extract::<u64>().map(NonNegative).map_err(|_| {
            invalid(format!(
                "expected a non-negative integer below 2**64 (a count, index or seed), got {}",
                obj.repr().map_or_else(|_| "?".into(), |r| r.to_string())
            ))
        })
    }
}

/// A name chosen from a fixed set (a metric, mapping, init or insert mode): a Python str.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Name(pub String);

impl<'a, 'py> FromPyObject<'a, 'py> for Name {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        match obj.cast::<PyString>() {
            Ok(s) => Ok(Name(s.to_str()?.to_owned())),
            Err(_) => Err(invalid(format!(
                "expected a name (str), got {}",
                obj.repr().map_or_else(|_| "?".into(), |r| r.to_string())
            ))),
        }
    }
}
