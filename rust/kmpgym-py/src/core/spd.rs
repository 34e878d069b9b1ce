//! `kmpgym.spd`: SPD geometry, one matrix `[m, m]` or a batch `[N, m, m]` per call.

use nalgebra::DMatrix;
use numpy::ndarray::Array1;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use spdkmp::spd;

use crate::args::{Name, NonNegative};
use crate::convert::{array, out_square, out_vectors, shape_err, square_matrices, vectors};
use crate::errors::IntoPy;

fn map_square(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    what: &str,
    f: impl Fn(&DMatrix<f64>) -> spdkmp::Result<DMatrix<f64>> + Send + Sync,
) -> PyResult<Py<PyAny>> {
    let (xs, batched) = square_matrices(&array(x, what)?, what)?;
    let m = xs[0].nrows();
    let out = py.detach(|| {
        xs.iter()
            .enumerate()
            .map(|(i, x)| f(x).map_err(|e| reindex(e, i)))
            .collect::<spdkmp::Result<Vec<_>>>()
    });
    Ok(out_square(py, &out.py()?, batched, m).unbind())
}

/// Names the offending batch entry in SPD errors.
pub fn reindex(e: spdkmp::Error, i: usize) -> spdkmp::Error {
    match e {
        spdkmp::Error::NotSpd { min_eigenvalue, .. } => spdkmp::Error::NotSpd {
            index: i,
            min_eigenvalue,
        },
        spdkmp::Error::NotSymmetric { asymmetry, .. } => spdkmp::Error::NotSymmetric {
            index: i,
            asymmetry,
        },
        other => other,
    }
}

#[pyfunction]
fn chol_vec(py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    let (xs, batched) = square_matrices(&array(x, "x")?, "x")?;
    let n = spd::vec_dim(xs[0].nrows());
    let vs = xs
        .iter()
        .enumerate()
        .map(|(i, x)| spd::chol_vec(x).map_err(|e| reindex(e, i)))
        .collect::<spdkmp::Result<Vec<_>>>()
        .py()?;
    Ok(out_vectors(py, &vs, batched, n).unbind())
}

#[pyfunction]
fn chol_unvec(py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    unvec(py, v, spd::chol_unvec)
}

#[pyfunction]
fn mandel(py: Python<'_>, s: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    let (xs, batched) = square_matrices(&array(s, "s")?, "s")?;
    let n = spd::vec_dim(xs[0].nrows());
    let vs = xs
        .iter()
        .enumerate()
        .map(|(i, x)| spd::mandel(x).map_err(|e| reindex(e, i)))
        .collect::<spdkmp::Result<Vec<_>>>()
        .py()?;
    Ok(out_vectors(py, &vs, batched, n).unbind())
}

#[pyfunction]
fn unmandel(py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    unvec(py, v, spd::unmandel)
}

fn unvec(
    py: Python<'_>,
    v: &Bound<'_, PyAny>,
    f: fn(&nalgebra::DVector<f64>) -> spdkmp::Result<DMatrix<f64>>,
) -> PyResult<Py<PyAny>> {
    let (vs, batched) = vectors(&array(v, "v")?, "v")?;
    let ms = vs.iter().map(f).collect::<spdkmp::Result<Vec<_>>>().py()?;
    let m = ms.first().map_or(0, |m| m.nrows());
    if ms.is_empty() {
        return Err(shape_err("v", "(n,) or (N, n) with N >= 1", &[0]));
    }
    Ok(out_square(py, &ms, batched, m).unbind())
}

/// Pairs a base (single or batch) with arguments (single or batch), broadcasting a single one.
fn paired(
    py: Python<'_>,
    p: &Bound<'_, PyAny>,
    q: &Bound<'_, PyAny>,
    names: (&str, &str),
    f: impl Fn(&DMatrix<f64>, &DMatrix<f64>) -> spdkmp::Result<DMatrix<f64>> + Send + Sync,
) -> PyResult<Py<PyAny>> {
    let (ps, pb) = square_matrices(&array(p, names.0)?, names.0)?;
    let (qs, qb) = square_matrices(&array(q, names.1)?, names.1)?;
    if pb && qb && ps.len() != qs.len() {
        return Err(shape_err(
            names.1,
            &format!("({}, m, m) like {}", ps.len(), names.0),
            &[qs.len()],
        ));
    }
    let n = ps.len().max(qs.len());
    let m = ps[0].nrows();
    let out = py.detach(|| {
        (0..n)
            .map(|i| {
                let a = &ps[if pb { i } else { 0 }];
                let b = &qs[if qb { i } else { 0 }];
                f(a, b).map_err(|e| reindex(e, i))
            })
            .collect::<spdkmp::Result<Vec<_>>>()
    });
    Ok(out_square(py, &out.py()?, pb || qb, m).unbind())
}

#[pyfunction]
fn log_map(py: Python<'_>, p: &Bound<'_, PyAny>, q: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    paired(py, p, q, ("p", "q"), spd::log_map)
}

#[pyfunction]
fn exp_map(py: Python<'_>, p: &Bound<'_, PyAny>, h: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    paired(py, p, h, ("p", "h"), spd::exp_map)
}

#[pyfunction]
fn logm(py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    map_square(py, x, "x", spd::logm)
}

#[pyfunction]
fn expm(py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    map_square(py, x, "x", spd::expm_sym)
}

#[pyfunction]
fn sqrtm(py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    map_square(py, x, "x", spd::sqrtm)
}

#[pyfunction]
#[pyo3(signature = (x, min_eigenvalue = 1e-9))]
fn nearest_spd(py: Python<'_>, x: &Bound<'_, PyAny>, min_eigenvalue: f64) -> PyResult<Py<PyAny>> {
    map_square(py, x, "x", move |a| spd::nearest_spd(a, min_eigenvalue))
}

#[pyfunction]
fn check_spd(x: &Bound<'_, PyAny>) -> PyResult<()> {
    let (xs, _) = square_matrices(&array(x, "x")?, "x")?;
    for (i, x) in xs.iter().enumerate() {
        spd::check_spd(x, i).py()?;
    }
    Ok(())
}

#[pyfunction]
fn is_spd(py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    let a = array(x, "x")?;
    let s = a.shape();
    if (s.len() == 2 || s.len() == 3) && s[s.len() - 1] == s[s.len() - 2] && s[s.len() - 1] > 0 {
        let (xs, batched) = square_matrices(&a, "x")?;
        let flags: Vec<bool> = xs.iter().map(spd::is_spd).collect();
        if batched {
            Ok(Array1::from_vec(flags).into_pyarray(py).into_any().unbind())
        } else {
            Ok(flags[0].into_pyobject(py)?.to_owned().into_any().unbind())
        }
    } else {
        Ok(false.into_pyobject(py)?.to_owned().into_any().unbind())
    }
}

#[pyfunction]
#[pyo3(signature = (xs, tol = spd::KARCHER_TOLERANCE, max_iter = NonNegative(spd::KARCHER_MAX_ITER as u64)),
    text_signature = "(xs, tol=1e-10, max_iter=200)")]
fn karcher_mean<'py>(
    py: Python<'py>,
    xs: &Bound<'py, PyAny>,
    tol: f64,
    max_iter: NonNegative,
) -> PyResult<(Py<PyAny>, usize)> {
    let max_iter = max_iter.usize();
    let a = array(xs, "xs")?;
    let (ms, _) = square_matrices(&a, "xs")?;
    let m = ms[0].nrows();
    let km = py.detach(|| spd::karcher_mean(&ms, tol, max_iter)).py()?;
    Ok((out_square(py, &[km.mean], false, m).unbind(), km.iterations))
}

#[pyfunction]
#[pyo3(signature = (a, b, metric = Name("affine_invariant".into())),
    text_signature = "(a, b, metric='affine_invariant')")]
fn distance(
    py: Python<'_>,
    a: &Bound<'_, PyAny>,
    b: &Bound<'_, PyAny>,
    metric: Name,
) -> PyResult<Py<PyAny>> {
    let metric = spd::Metric::parse(&metric.0).py()?;
    let (xs, xb) = square_matrices(&array(a, "a")?, "a")?;
    let (ys, yb) = square_matrices(&array(b, "b")?, "b")?;
    if xb && yb && xs.len() != ys.len() {
        return Err(shape_err(
            "b",
            &format!("({}, m, m) like a", xs.len()),
            &[ys.len()],
        ));
    }
    let n = xs.len().max(ys.len());
    let d = py
        .detach(|| {
            (0..n)
                .map(|i| {
                    spd::distance(
                        &xs[if xb { i } else { 0 }],
                        &ys[if yb { i } else { 0 }],
                        metric,
                    )
                    .map_err(|e| reindex(e, i))
                })
                .collect::<spdkmp::Result<Vec<f64>>>()
        })
        .py()?;
    if xb || yb {
        Ok(Array1::from_vec(d).into_pyarray(py).into_any().unbind())
    } else {
        Ok(d[0].into_pyobject(py)?.into_any().unbind())
    }
}

#[pyfunction]
fn bounded_exp_map(
    py: Python<'_>,
    base: &Bound<'_, PyAny>,
    coordinates: &Bound<'_, PyAny>,
    scale: f64,
    max_log_ratio: f64,
) -> PyResult<Py<PyAny>> {
    let (ps, _) = square_matrices(&array(base, "base")?, "base")?;
    if ps.len() != 1 {
        return Err(shape_err("base", "(m, m)", &[ps.len()]));
    }
    let (vs, _) = vectors(&array(coordinates, "coordinates")?, "coordinates")?;
    if vs.len() != 1 {
        return Err(shape_err("coordinates", "(n,)", &[vs.len()]));
    }
    let k = spd::bounded_exp_map(&ps[0], &vs[0], scale, max_log_ratio).py()?;
    let m = k.nrows();
    Ok(out_square(py, &[k], false, m).unbind())
}

#[pyfunction]
fn saturate_eigenvalues(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    low: f64,
    high: f64,
) -> PyResult<(Py<PyAny>, usize)> {
    let (xs, batched) = square_matrices(&array(x, "x")?, "x")?;
    let m = xs[0].nrows();
    let (out, changed) = py
        .detach(|| {
            let mut changed = 0;
            let out = xs
                .into_iter()
                .enumerate()
                .map(|(i, a)| match spd::saturate_eigenvalues(&a, low, high) {
                    Ok(Some(b)) => {
                        changed += 1;
                        Ok(b)
                    }
                    Ok(None) => Ok(a),
                    Err(e) => Err(reindex(e, i)),
                })
                .collect::<spdkmp::Result<Vec<_>>>()?;
            Ok((out, changed))
        })
        .py()?;
    Ok((out_square(py, &out, batched, m).unbind(), changed))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(bounded_exp_map, m)?)?;
    m.add_function(wrap_pyfunction!(saturate_eigenvalues, m)?)?;
    m.add_function(wrap_pyfunction!(chol_vec, m)?)?;
    m.add_function(wrap_pyfunction!(chol_unvec, m)?)?;
    m.add_function(wrap_pyfunction!(mandel, m)?)?;
    m.add_function(wrap_pyfunction!(unmandel, m)?)?;
    m.add_function(wrap_pyfunction!(log_map, m)?)?;
    m.add_function(wrap_pyfunction!(exp_map, m)?)?;
    m.add_function(wrap_pyfunction!(logm, m)?)?;
    m.add_function(wrap_pyfunction!(expm, m)?)?;
    m.add_function(wrap_pyfunction!(sqrtm, m)?)?;
    m.add_function(wrap_pyfunction!(nearest_spd, m)?)?;
    m.add_function(wrap_pyfunction!(check_spd, m)?)?;
    m.add_function(wrap_pyfunction!(is_spd, m)?)?;
    m.add_function(wrap_pyfunction!(karcher_mean, m)?)?;
    m.add_function(wrap_pyfunction!(distance, m)?)?;
    Ok(())
}
