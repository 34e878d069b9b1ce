//! numpy ↔ nalgebra conversions. Inputs of any dtype and memory order are first converted
//! with `numpy.asarray(x, dtype=float64)`; shapes are checked here and reported as
//! `ShapeError`.

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array1, Array2, Array3, ArrayViewD, Ix2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods};
use pyo3::prelude::*;
use spdkmp::Error;

use crate::errors::to_py;

/// An owned float64 array with its shape.
pub struct Array {
    pub data: numpy::ndarray::ArrayD<f64>,
}

pub fn shape_err(what: &str, expected: &str, got: &[usize]) -> PyErr {
    to_py(Error::Shape {
        what: what.to_string(),
        expected: expected.to_string(),
        got: format!("{got:?}"),
    })
}

/// `numpy.asarray(obj, dtype=float64)` copied into an owned array.
pub fn array(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Array> {
    if let Ok(arr) = obj.cast::<PyArrayDyn<f64>>() {
        return Ok(Array {
            data: arr.readonly().as_array().to_owned(),
        });
    }
    let py = obj.py();
    let np = py.import("numpy")?;
    // numpy would drop the imaginary part (with only a warning): refuse it instead.
    if np.getattr("iscomplexobj")?.call1((obj,))?.is_truthy()? {
        return Err(to_py(Error::InvalidParameter {
            name: what.to_string(),
            reason: "complex values are not supported; pass real numbers".into(),
        }));
    }
    let kwargs = pyo3::types::PyDict::new(py);
    kwargs.set_item("dtype", np.getattr("float64")?)?;
    let arr = np
        .getattr("asarray")?
        .call((obj,), Some(&kwargs))
        .map_err(|e| {
            to_py(Error::Shape {
                what: what.to_string(),
                expected: "a numeric array".into(),
                got: format!("an object numpy cannot convert ({e})"),
            })
        })?;
    let arr = arr
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(|_| shape_err(what, "a float64 array", &[]))?;
    let ro = arr.readonly();
    Ok(Array {
        data: ro.as_array().to_owned(),
    })
}

impl Array {
    pub fn shape(&self) -> &[usize] {
        self.data.shape()
    }
    pub fn ndim(&self) -> usize {
        self.data.ndim()
    }
}

pub fn view_to_matrix(v: ArrayViewD<'_, f64>) -> DMatrix<f64> {
    let v = v.into_dimensionality::<Ix2>().expect("2-D view");
    DMatrix::from_fn(v.nrows(), v.ncols(), |i, j| v[(i, j)])
}

/// A 2-D array `[rows, cols]`; `cols` is checked when given.
pub fn matrix(a: &Array, what: &str, cols: Option<usize>) -> PyResult<DMatrix<f64>> {
    if a.ndim() != 2 || cols.is_some_and(|c| a.shape()[1] != c) {
        let exp = match cols {
            Some(c) => format!("(N, {c})"),
            None => "(N, d)".into(),
        };
        return Err(shape_err(what, &exp, a.shape()));
    }
    Ok(view_to_matrix(a.data.view()))
}

/// A 2-D array, or a 1-D array taken as one column per entry (`[N]` → `[N, 1]`) when
/// `allow_1d` is set.
pub fn matrix_or_column(a: &Array, what: &str, cols: usize) -> PyResult<DMatrix<f64>> {
    if a.ndim() == 1 && cols == 1 {
        return Ok(DMatrix::from_iterator(
            a.shape()[0],
            1,
            a.data.iter().copied(),
        ));
    }
    matrix(a, what, Some(cols))
}

/// Square matrices: `[m, m]` (single) or `[N, m, m]` (batch).
pub fn square_matrices(a: &Array, what: &str) -> PyResult<(Vec<DMatrix<f64>>, bool)> {
    let s = a.shape();
    match s.len() {
        2 if s[0] == s[1] && s[0] > 0 => Ok((vec![view_to_matrix(a.data.view())], false)),
        3 if s[0] > 0 && s[1] == s[2] && s[1] > 0 => Ok((
            (0..s[0])
                .map(|i| view_to_matrix(a.data.index_axis(numpy::ndarray::Axis(0), i)))
                .collect(),
            true,
        )),
        _ => Err(shape_err(what, "(m, m) or (N, m, m) with N, m >= 1", s)),
    }
}

/// Vectors: `[n]` (single) or `[N, n]` (batch).
pub fn vectors(a: &Array, what: &str) -> PyResult<(Vec<DVector<f64>>, bool)> {
    let s = a.shape();
    match s.len() {
        1 => Ok((
            vec![DVector::from_iterator(s[0], a.data.iter().copied())],
            false,
        )),
        2 if s[0] > 0 => {
            let m = view_to_matrix(a.data.view());
            Ok(((0..s[0]).map(|i| m.row(i).transpose()).collect(), true))
        }
        _ => Err(shape_err(what, "(n,) or (N, n) with N >= 1", s)),
    }
}

/// `[L, T, d]` → `L` matrices `[T, d]`.
pub fn stacked_matrices(a: &Array, what: &str) -> PyResult<Vec<DMatrix<f64>>> {
    let s = a.shape();
    if s.len() != 3 {
        return Err(shape_err(what, "(L, T, d)", s));
    }
    Ok((0..s[0])
        .map(|i| view_to_matrix(a.data.index_axis(numpy::ndarray::Axis(0), i)))
        .collect())
}

/// `[L, T, m, m]` → `L × T` matrices.
pub fn stacked_square(a: &Array, what: &str) -> PyResult<Vec<Vec<DMatrix<f64>>>> {
    let s = a.shape();
    if s.len() != 4 || s[2] != s[3] {
        return Err(shape_err(what, "(L, T, m, m)", s));
    }
    Ok((0..s[0])
        .map(|l| {
            let demo = a.data.index_axis(numpy::ndarray::Axis(0), l);
            (0..s[1])
                .map(|t| view_to_matrix(demo.index_axis(numpy::ndarray::Axis(0), t)))
                .collect()
        })
        .collect())
}

pub fn out_matrix<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

pub fn out_vector<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    Array1::from_iter(v.iter().copied()).into_pyarray(py)
}

pub fn out_stack<'py>(
    py: Python<'py>,
    ms: &[DMatrix<f64>],
    rows: usize,
    cols: usize,
) -> Bound<'py, PyArray3<f64>> {
    Array3::from_shape_fn((ms.len(), rows, cols), |(k, i, j)| ms[k][(i, j)]).into_pyarray(py)
}

/// Square matrices back to `[m, m]` or `[N, m, m]`.
pub fn out_square<'py>(
    py: Python<'py>,
    ms: &[DMatrix<f64>],
    batched: bool,
    m: usize,
) -> Bound<'py, PyAny> {
    if batched {
        out_stack(py, ms, m, m).into_any()
    } else {
        out_matrix(py, &ms[0]).into_any()
    }
}

/// Vectors back to `[n]` or `[N, n]`.
pub fn out_vectors<'py>(
    py: Python<'py>,
    vs: &[DVector<f64>],
    batched: bool,
    n: usize,
) -> Bound<'py, PyAny> {
    if batched {
        Array2::from_shape_fn((vs.len(), n), |(k, i)| vs[k][i])
            .into_pyarray(py)
            .into_any()
    } else {
        out_vector(py, &vs[0]).into_any()
    }
}

/// Covariances given as a scalar (× identity), `[n, n]` (shared) or `[k, n, n]`.
pub fn covariances(
    obj: &Bound<'_, PyAny>,
    k: usize,
    n: usize,
    what: &str,
) -> PyResult<Vec<DMatrix<f64>>> {
    let a = array(obj, what)?;
    let s = a.shape().to_vec();
    match s.len() {
        0 => {
            let v = *a.data.iter().next().expect("0-d array has one value");
            Ok((0..k).map(|_| DMatrix::identity(n, n) * v).collect())
        }
        2 if s == [n, n] => {
            let c = view_to_matrix(a.data.view());
            Ok((0..k).map(|_| c.clone()).collect())
        }
        3 if s == [k, n, n] => Ok(square_matrices(&a, what)?.0),
        _ => Err(shape_err(
            what,
            &format!("a scalar, ({n}, {n}) or ({k}, {n}, {n})"),
            &s,
        )),
    }
}
