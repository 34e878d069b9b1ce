"""SPD geometry of the core against scipy.linalg, and its documented errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import kmpgym
from kmpgym import spd

from conftest import random_spd


@pytest.mark.parametrize("m", [1, 2, 3, 4, 6])
def test_matrix_functions_match_scipy(rng, m):
    xs = random_spd(rng, m, 20)
    np.testing.assert_allclose(spd.logm(xs), np.stack([sla.logm(x).real for x in xs]), atol=1e-9)
    np.testing.assert_allclose(spd.sqrtm(xs), np.stack([sla.sqrtm(x).real for x in xs]), atol=1e-9)
    h = spd.logm(xs)
    np.testing.assert_allclose(spd.expm(h), np.stack([sla.expm(x) for x in h]), rtol=1e-9)


@pytest.mark.parametrize("m", [2, 3, 5])
def test_log_exp_maps_match_scipy_formula(rng, m):
    p, q = random_spd(rng, m), random_spd(rng, m)
    s = sla.sqrtm(p).real
    si = np.linalg.inv(s)
    want_log = s @ sla.logm(si @ q @ si).real @ s
    np.testing.assert_allclose(spd.log_map(p, q), want_log, atol=1e-9)
    np.testing.assert_allclose(spd.exp_map(p, want_log), q, rtol=1e-8, atol=1e-10)


def test_cholesky_vector_convention_matches_scipy(rng):
    xs = random_spd(rng, 3, 10)
    vs = spd.chol_vec(xs)
    assert vs.shape == (10, 6)
    for x, v in zip(xs, vs, strict=True):
        a = sla.cholesky(x, lower=False)  # X = AᵀA, A upper
        np.testing.assert_allclose(v, a[np.triu_indices(3)], rtol=1e-12)
    np.testing.assert_allclose(spd.chol_unvec(vs), xs, rtol=1e-10)
    # 2×2 → [a11, a12, a22]
    a = np.array([[2.0, 1.0], [0.0, 3.0]])
    np.testing.assert_allclose(spd.chol_vec(a.T @ a), [2.0, 1.0, 3.0])


def test_mandel_convention_and_isometry(rng):
    s = np.array([[1.0, 4.0, 6.0], [4.0, 2.0, 5.0], [6.0, 5.0, 3.0]])
    r2 = np.sqrt(2)
    np.testing.assert_allclose(spd.mandel(s), [1, 2, 3, r2 * 4, r2 * 5, r2 * 6])
    np.testing.assert_allclose(spd.mandel(np.array([[1.0, 2.0], [2.0, 3.0]])), [1, 3, 2 * r2])
    h = spd.logm(random_spd(rng, 4, 5))
    v = spd.mandel(h)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), np.linalg.norm(h, axis=(1, 2)))
    np.testing.assert_allclose(spd.unmandel(v), h, atol=1e-14)


def test_distances_match_independent_formulas(rng):
    a, b = random_spd(rng, 3), random_spd(rng, 3)
    le = np.linalg.norm(sla.logm(a).real - sla.logm(b).real)
    ai = np.sqrt((np.log(sla.eigvalsh(b, a)) ** 2).sum())
    jb2 = np.linalg.slogdet((a + b) / 2)[1] - 0.5 * np.linalg.slogdet(a @ b)[1]
    assert spd.distance(a, b, "log_euclidean") == pytest.approx(le, rel=1e-9)
    assert spd.distance(a, b, "affine_invariant") == pytest.approx(ai, rel=1e-9)
    assert spd.distance(a, b, "jbld") == pytest.approx(np.sqrt(jb2), rel=1e-9)
    assert spd.distance(a, b, "jbld_squared") == pytest.approx(jb2, rel=1e-9)
    batch = spd.distance(np.stack([a, b]), b)
    assert batch.shape == (2,) and batch[1] == pytest.approx(0.0, abs=1e-7)


def test_karcher_mean_is_stationary(rng):
    xs = random_spd(rng, 3, 50, spread=1.0)
    mean, iterations = spd.karcher_mean(xs, tol=1e-12)
    assert iterations >= 2
    # The Riemannian gradient Σ Log_M(X_i) vanishes at the mean.
    assert np.linalg.norm(spd.log_map(mean, xs).sum(axis=0)) < 1e-8 * len(xs)
    from numpy_reference import karcher_mean

    np.testing.assert_allclose(mean, karcher_mean(xs, tol=1e-12)[0], rtol=1e-9)


def test_memory_order_and_dtypes_are_accepted(rng):
    x = random_spd(rng, 3)
    want = spd.chol_vec(x)
    np.testing.assert_array_equal(spd.chol_vec(np.asfortranarray(x)), want)
    np.testing.assert_allclose(spd.chol_vec(x.astype(np.float32)), want, rtol=1e-6)
    assert spd.chol_vec(x).ndim == 1
    big = np.zeros((4, 6, 6))
    xs = random_spd(rng, 3, 4)
    big[:, ::2, ::2] = xs
    np.testing.assert_array_equal(spd.chol_vec(big[:, ::2, ::2]), spd.chol_vec(xs))


def test_nearest_spd_is_explicit(rng):
    bad = np.array([[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(kmpgym.NotSpdError):
        spd.chol_vec(bad)
    fixed = spd.nearest_spd(bad, min_eigenvalue=1e-3)
    assert spd.is_spd(fixed)
    assert np.linalg.eigvalsh(fixed).min() == pytest.approx(1e-3)


def test_errors_are_typed_and_informative():
    with pytest.raises(kmpgym.NotSpdError) as e:
        spd.log_map(np.eye(2), np.stack([np.eye(2), -np.eye(2)]))
    assert e.value.index == 1 and e.value.min_eigenvalue == pytest.approx(-1.0)
    assert isinstance(e.value, ValueError) and isinstance(e.value, kmpgym.KmpgymError)
    with pytest.raises(kmpgym.NotSymmetricError):
        spd.chol_vec(np.array([[1.0, 0.3], [0.0, 1.0]]))
    with pytest.raises(kmpgym.ShapeError) as s:
        spd.chol_vec(np.ones((2, 3)))
    assert "(m, m)" in s.value.expected
    with pytest.raises(kmpgym.NonFiniteError):
        spd.chol_vec(np.array([[np.nan, 0.0], [0.0, 1.0]]))
    with pytest.raises(kmpgym.InvalidParameterError):
        spd.distance(np.eye(2), np.eye(2), "euclid")
    with pytest.raises(kmpgym.ShapeError):
        spd.unmandel(np.ones(4))
    with pytest.raises(kmpgym.ShapeError):
        spd.karcher_mean(np.zeros((0, 2, 2)))


finite = st.floats(-1e3, 1e3, allow_nan=False)
bad_values = st.sampled_from([np.nan, np.inf, -np.inf])


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (3, 3), elements=finite), st.integers(0, 8), bad_values)
def test_non_finite_input_always_raises_non_finite_error(x, pos, bad):
    x = 0.5 * (x + x.T) + 10 * np.eye(3)
    x.flat[pos] = bad
    for fn in (spd.chol_vec, spd.logm, spd.sqrtm, spd.check_spd):
        with pytest.raises(kmpgym.NonFiniteError):
            fn(x)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (3, 3), elements=finite))
def test_any_symmetric_input_gives_spd_result_or_not_spd_error(x):
    x = 0.5 * (x + x.T)
    w_min = np.linalg.eigvalsh(x).min()
    try:
        v = spd.chol_vec(x)
    except kmpgym.NotSpdError as e:
        assert e.min_eigenvalue <= 1e-9 * max(1.0, np.abs(x).max())
    else:
        assert w_min > 0
        np.testing.assert_allclose(spd.chol_unvec(v), x, atol=1e-8 * max(1.0, np.abs(x).max()))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=1, max_size=4))
def test_wrong_shapes_raise_shape_error(shape):
    x = np.ones(shape)
    square = len(shape) in (2, 3) and shape[-1] == shape[-2] and shape[-1] > 0
    if len(shape) == 3 and shape[0] == 0:
        square = False
    if square:
        return
    with pytest.raises(kmpgym.ShapeError):
        spd.logm(x)


def test_overflow_is_an_error_not_a_nan() -> None:
    eye = np.eye(3)
    with pytest.raises(kmpgym.NumericalOverflowError):
        spd.expm(1000 * eye)
    with pytest.raises(kmpgym.NumericalOverflowError):
        spd.exp_map(eye, 1e6 * eye)
    big = spd.log_map(eye, np.diag([1.7e308] * 3))
    np.testing.assert_allclose(np.diag(big), np.log(1.7e308), rtol=1e-12)
    assert np.all(np.isfinite(spd.chol_vec(1e300 * eye)))


finite_big = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(finite_big, min_size=9, max_size=9), st.sampled_from(["expm", "logm", "sqrtm"]))
def test_matrix_functions_never_return_non_finite(values, name) -> None:
    a = np.array(values).reshape(3, 3)
    a = 0.5 * a + 0.5 * a.T
    try:
        out = getattr(spd, name)(a)
    except kmpgym.KmpgymError:
        return
    assert np.all(np.isfinite(out))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.floats(min_value=-1e8, max_value=1e8, allow_nan=False), min_size=4, max_size=4))
def test_nearest_spd_always_passes_check_spd(values) -> None:
    a = np.array(values).reshape(2, 2)
    spd.check_spd(spd.nearest_spd(a))  # raises if not


def test_nearest_spd_of_the_reported_case() -> None:
    spd.check_spd(spd.nearest_spd(np.diag([-1.0, 1e6])))
