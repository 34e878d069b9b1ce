"""GMM/EM against scikit-learn; GMR and KMP against NumPy written from the equations."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

import kmpgym
from kmpgym import Gmm, Kmp

from numpy_reference import NumpyKmp
from numpy_reference import gmr as np_gmr


def blobs(rng: np.random.Generator, n: int = 600, d: int = 3) -> np.ndarray:
    centers = rng.normal(scale=4.0, size=(3, d))
    labels = rng.integers(0, 3, size=n)
    return centers[labels] + rng.normal(size=(n, d)) @ rng.normal(scale=0.5, size=(d, d))


@pytest.mark.parametrize("max_iter", [1, 5, 50])
def test_em_matches_scikit_learn_from_the_same_start(rng, max_iter):
    x = blobs(rng)
    g = 3
    init_w = np.full(g, 1.0 / g)
    init_mu = x[rng.choice(len(x), g, replace=False)]
    init_cov = np.stack([np.cov(x.T) for _ in range(g)])
    ours = Gmm(g, max_iter=max_iter, tol=0.0, reg_covar=1e-6).fit_from(x, init_w, init_mu, init_cov)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        sk = GaussianMixture(
            g,
            covariance_type="full",
            max_iter=max_iter,
            tol=0.0,
            reg_covar=1e-6,
            weights_init=init_w,
            means_init=init_mu,
            precisions_init=np.linalg.inv(init_cov),
        ).fit(x)
    np.testing.assert_allclose(ours.weights, sk.weights_, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(ours.means, sk.means_, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(ours.covariances, sk.covariances_, rtol=1e-7, atol=1e-10)
    assert ours.n_iter == sk.n_iter_
    assert ours.log_likelihood_history[-1] == pytest.approx(sk.lower_bound_, rel=1e-10)
    assert ours.score(x) == pytest.approx(sk.score(x), rel=1e-10)
    np.testing.assert_allclose(ours.predict_proba(x), sk.predict_proba(x), atol=1e-8)


def test_em_is_seeded_monotone_and_converges(rng):
    x = blobs(rng)
    a = Gmm(3, init="kmeans++", seed=4).fit(x)
    b = Gmm(3, init="kmeans++", seed=4).fit(x)
    np.testing.assert_array_equal(a.means, b.means)
    ll = a.log_likelihood_history
    assert np.all(np.diff(ll) >= -1e-10) and a.converged
    assert len(ll) == a.n_iter


def test_gmm_errors(rng):
    x = blobs(rng, n=10)
    with pytest.raises(kmpgym.InvalidParameterError, match="samples"):
        Gmm(20).fit(x)
    with pytest.raises(kmpgym.InvalidParameterError):
        Gmm(2, init="random")
    with pytest.raises(kmpgym.InvalidParameterError):
        Gmm(0)
    with pytest.raises(kmpgym.ConvergenceError, match="collapsed"):
        Gmm(1, reg_covar=0.0).fit(np.ones((20, 2)))
    x[3, 1] = np.inf
    with pytest.raises(kmpgym.NonFiniteError):
        Gmm(2).fit(x)
    with pytest.raises(kmpgym.InvalidParameterError, match="fit"):
        _ = Gmm(2).means


def test_gmr_matches_numpy(rng):
    x = blobs(rng, d=4)
    model = Gmm(4, init="kmeans++", seed=1).fit(x)
    queries = rng.normal(scale=3.0, size=(50, 2))
    for i_in, i_out in [([0], [1, 2, 3]), ([0, 2], [1, 3]), ([3, 1], [0])]:
        q = queries[:, : len(i_in)]
        mean, cov = model.regress(q, i_in, i_out)
        want_mean, want_cov = np_gmr(model.weights, model.means, model.covariances, q, i_in, i_out)
        np.testing.assert_allclose(mean, want_mean, rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(cov, want_cov, rtol=1e-7, atol=1e-9)
        free_mean, _ = kmpgym.gmr(model.weights, model.means, model.covariances, q, i_in, i_out)
        np.testing.assert_array_equal(free_mean, mean)
    with pytest.raises(kmpgym.InvalidParameterError):
        model.regress(queries[:, :1], [0], [0])


def reference_trajectory(t: int = 60, n: int = 3):
    s = np.linspace(0, 1, t)[:, None]
    means = np.hstack([np.sin(3 * s + k) for k in range(n)])
    covs = np.stack([np.eye(n) * (0.01 + 0.02 * si[0]) for si in s])
    return s, means, covs


def test_kmp_matches_numpy_mean_and_covariance():
    s, means, covs = reference_trajectory()
    kmp = Kmp(s, means, covs, sigma_f2=1.0, r=30.0, lam=1.0, lambda_c=20.0)
    ref = NumpyKmp(s, means, covs, 1.0, 30.0, 1.0, lambda_c=20.0)
    q = np.linspace(-0.2, 1.2, 41)[:, None]
    mean, cov = kmp.predict(q, return_cov=True)
    np.testing.assert_allclose(mean, ref.predict(q), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(cov, ref.predict_cov(q), rtol=1e-7, atol=1e-10)


def test_via_points_extend_the_factor_exactly_and_clear_returns_to_prior():
    s, means, covs = reference_trajectory()
    kmp = Kmp(s, means, covs, sigma_f2=1.0, r=30.0, lam=1.0, lambda_c=5.0)
    q = np.linspace(0, 1, 101)[:, None]
    prior = kmp.predict(q)
    via_in = np.array([[0.0], [0.5], [1.0]])
    via_out = np.array([[1.0, -1.0, 0.5], [2.0, 0.0, 0.0], [-1.0, 1.0, 1.0]])
    via_cov = np.stack([np.eye(3) * 1e-6] * 3)
    kmp.add_points(via_in[:1], via_out[:1], via_cov[:1])
    kmp.add_points(via_in[1:], via_out[1:], via_cov[1:])
    assert kmp.n_points == 63 and kmp.n_added == 3
    ref = NumpyKmp(s, means, covs, 1.0, 30.0, 1.0, lambda_c=5.0)
    ref.add_points(via_in, via_out, via_cov)
    mean, cov = kmp.predict(q, return_cov=True)
    want = ref.predict(q)
    assert np.abs(mean - want).max() <= 1e-8 * np.abs(want).max()
    np.testing.assert_allclose(cov, ref.predict_cov(q), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(kmp.predict(via_in), via_out, atol=1e-3)
    kmp.clear_points()
    np.testing.assert_allclose(kmp.predict(q), prior, rtol=1e-12, atol=1e-14)


def test_replace_nearest_mode():
    s, means, covs = reference_trajectory()
    kmp = Kmp(s, means, covs, sigma_f2=1.0, r=30.0, insert_mode="replace_nearest")
    kmp.add_points([[0.5]], [[3.0, 3.0, 3.0]], 1e-8)
    assert kmp.n_points == 60
    np.testing.assert_allclose(kmp.predict([[0.5]]), [[3.0, 3.0, 3.0]], atol=1e-3)


def test_default_kernel_variance_follows_the_data_scale():
    s, means, covs = reference_trajectory()
    kmp = Kmp(s, 100 * means, covs)
    assert kmp.sigma_f2 == pytest.approx(np.mean((100 * means) ** 2))
    assert kmp.r > 0


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(["inputs", "means", "covs"]),
    st.sampled_from([np.nan, np.inf]),
    st.integers(0, 20),
)
def test_kmp_bad_inputs_raise_documented_errors(which, bad, idx):
    s, means, covs = reference_trajectory(t=10)
    arrays = {"inputs": s.copy(), "means": means.copy(), "covs": covs.copy()}
    flat = arrays[which].reshape(-1)
    flat[idx % flat.size] = bad
    with pytest.raises(kmpgym.NonFiniteError):
        Kmp(arrays["inputs"], arrays["means"], arrays["covs"], sigma_f2=1.0, r=10.0)


def test_kmp_shape_and_parameter_errors():
    s, means, covs = reference_trajectory(t=10)
    with pytest.raises(kmpgym.ShapeError):
        Kmp(s, means[:5], covs, r=10.0)
    with pytest.raises(kmpgym.ShapeError):
        Kmp(s, means, covs[:, :2, :2], r=10.0)
    with pytest.raises(kmpgym.InvalidParameterError):
        Kmp(s, means, covs, lam=-1.0)
    with pytest.raises(kmpgym.NotSpdError):
        Kmp(s, means, -covs, r=10.0)
    kmp = Kmp(s, means, covs, r=10.0)
    with pytest.raises(kmpgym.ShapeError):
        kmp.add_points([[0.1, 0.2]], [[0.0, 0.0, 0.0]])
    with pytest.raises(kmpgym.ShapeError):
        kmp.predict(np.ones((3, 2)))


def test_numerics_info_says_how_the_core_runs():
    import platform

    from kmpgym._spdkmp import numerics_info

    info = numerics_info()
    assert set(info) == {"kernel_simd", "threads", "subnormals_flushed"}
    assert info["kernel_simd"] in {"x86-64-v3 (AVX2, FMA)", "scalar", "other"}
    assert info["threads"] >= 1
    assert info["subnormals_flushed"] == (platform.machine() in {"x86_64", "AMD64"})


def test_kmp_with_subnormal_scale_kernels_stays_exact_against_numpy():
    """A short length scale: most kernel entries underflow (flushed below e^-300 in the
    core); the mean still matches the NumPy reference, which keeps them."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 60)[:, None]
    mu = np.sin(6 * t) + 0.01 * rng.standard_normal((60, 1))
    cov = np.tile(np.eye(1) * 1e-2, (60, 1, 1))
    r = 1.0 / (2 * 0.01**2)  # 1 cm length scale over 1 m: e^-5000 between the ends
    kmp = Kmp(t, mu, cov, sigma_f2=1.0, r=r)
    k = np.exp(-r * (t - t.T) ** 2)
    alpha = np.linalg.solve(k + np.diag(cov[:, 0, 0]), mu)
    q = np.linspace(0.0, 1.0, 37)[:, None]
    expected = np.exp(-r * (q - t.T) ** 2) @ alpha
    np.testing.assert_allclose(kmp.predict(q), expected, atol=1e-12)


def test_gmm_far_from_the_data_is_typed_not_nan() -> None:
    gmm = Gmm(2, seed=0)
    gmm.fit(np.random.default_rng(0).normal(size=(100, 2)))
    assert np.all(np.isfinite(gmm.predict_proba(np.array([[1e10, 0.0]]))))
    with pytest.raises(kmpgym.NumericalOverflowError):
        gmm.predict_proba(np.array([[1e200, 0.0]]))


def test_a_huge_kmp_is_a_typed_error_not_an_abort() -> None:
    n = 300_000
    with pytest.raises(kmpgym.ProblemTooLargeError) as e:
        Kmp(np.linspace(0, 1, n)[:, None], np.zeros((n, 1)), 1e-3, r=1.0, sigma_f2=1.0)
    assert e.value.size == n and e.value.limit == 32_768


def test_gmm_score_on_nothing_and_regression_far_away_are_typed() -> None:
    g = Gmm(2).fit(np.random.default_rng(0).normal(size=(100, 2)))
    with pytest.raises(kmpgym.ShapeError):
        g.score(np.zeros((0, 2)))
    with pytest.raises(kmpgym.NumericalOverflowError):
        g.regress(np.array([[1e200]]), [0], [1])
    mean, cov = g.regress(np.array([[30.0]]), [0], [1])  # far, but representable
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))


def test_subnormal_lambda_c_is_refused() -> None:
    x = np.linspace(0, 1, 10)[:, None]
    with pytest.raises(kmpgym.InvalidParameterError, match="lambda_c"):
        Kmp(x, np.zeros((10, 1)), 1e-3, lambda_c=5e-324)


def test_gmr_dimension_indices_must_be_non_negative() -> None:
    g = Gmm(2).fit(np.random.default_rng(0).normal(size=(50, 2)))
    with pytest.raises(kmpgym.InvalidParameterError):
        g.regress(np.zeros((1, 1)), [-1], [1])
