"""Regression tests of the reliability defects (issue: no aborts, no panics, no silent NaN)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kmpgym
from kmpgym import Gmm, Kmp, SpdSkill, TrajectorySkill, spd
from kmpgym.datasets import rotating_stiffness


def test_async_vector_env_does_not_hang_after_the_core_used_its_thread_pool() -> None:
    """Forked workers must not wait on the parent's rayon threads (no env variable needed)."""
    code = textwrap.dedent(
        """
        import gymnasium as gym
        import kmpgym
        from kmpgym.pushbutton import PushButtonTask
        PushButtonTask()  # dense KMP algebra in the parent: the thread pool exists
        env = gym.make_vec("kmpgym:kmpgym/PushButtonViaSPD-v0", num_envs=2,
                           vectorization_mode="async")
        env.reset(seed=0)
        env.close()
        print("ok")
        """
    )
    environ = {k: v for k, v in os.environ.items() if k != "RAYON_NUM_THREADS"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=240, env=environ
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "ok" in out.stdout


# -- 2, 3: sizes are checked before allocating; no panic across the FFI boundary ------------


def test_a_huge_kmp_is_a_typed_error_not_an_abort() -> None:
    n = 300_000
    with pytest.raises(kmpgym.ProblemTooLargeError) as e:
        Kmp(np.linspace(0, 1, n)[:, None], np.zeros((n, 1)), 1e-3, r=1.0, sigma_f2=1.0)
    assert e.value.size == n and e.value.limit == 32_768


@pytest.fixture(scope="module")
def skill_json() -> dict:
    demos = rotating_stiffness(n_demos=2, n_steps=20, seed=0)
    skill = SpdSkill.learn(demos.inputs, demos.spd, mapping="cholesky", n_components=2)
    return json.loads(skill.to_json())


def _load(doc: dict) -> SpdSkill:
    return SpdSkill.from_json(json.dumps(doc))


def test_skill_files_with_absurd_sizes_are_format_errors(skill_json) -> None:
    doc = json.loads(json.dumps(skill_json))
    doc["spd"]["m"] = 18446744073709551613
    with pytest.raises(kmpgym.SkillFormatError):
        _load(doc)
    big = json.loads(json.dumps(skill_json))
    ref = big["reference"]
    reps = 20_000 // len(ref["inputs"]) + 1
    for key in ("inputs", "means", "covariances"):
        ref[key] = ref[key] * reps
    with pytest.raises(kmpgym.SkillFormatError, match="exceeds the limit"):
        _load(big)


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (("params", "gmm", "n_components"), 0),
        (("params", "gmm", "tol"), -1.0),
        (("params", "gmm", "reg_covar"), -1.0),
        (("params", "output_noise"), -1.0),
        (("kernel", "sigma_f2"), 0.0),
        (("kernel", "r"), -2.0),
    ],
)
def test_skill_file_parameters_are_validated_like_learn(skill_json, path, value) -> None:
    doc = json.loads(json.dumps(skill_json))
    node = doc
    for key in path[:-1]:
        node = node[key]
    assert path[-1] in node, f"skill format changed: no {path}"
    node[path[-1]] = value
    with pytest.raises(kmpgym.SkillFormatError):
        _load(doc)


def test_zero_added_covariances_and_non_utf8_files_are_format_errors(skill_json, tmp_path):
    demos = rotating_stiffness(n_demos=2, n_steps=20, seed=0)
    skill = SpdSkill.learn(demos.inputs, demos.spd, mapping="cholesky", n_components=2)
    skill.adapt([[0.5]], np.diag([300.0, 100.0]), covariances=1e-6)
    doc = json.loads(skill.to_json())
    doc["added"]["covariances"] = [[[0.0] * 3] * 3]
    with pytest.raises(kmpgym.SkillFormatError):
        _load(doc)
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\xff\xfe{not utf-8")
    with pytest.raises(kmpgym.SkillFormatError, match="UTF-8"):
        SpdSkill.load(bad)


# -- 4: finite input gives a finite result or a typed error --------------------------------


def test_overflow_is_an_error_not_a_nan() -> None:
    eye = np.eye(3)
    with pytest.raises(kmpgym.NumericalOverflowError):
        spd.expm(1000 * eye)
    with pytest.raises(kmpgym.NumericalOverflowError):
        spd.exp_map(eye, 1e6 * eye)
    big = spd.log_map(eye, np.diag([1.7e308] * 3))
    np.testing.assert_allclose(np.diag(big), np.log(1.7e308), rtol=1e-12)
    assert np.all(np.isfinite(spd.chol_vec(1e300 * eye)))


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


# -- 5: one definition of "SPD enough" ------------------------------------------------------


@settings(max_examples=80, deadline=None)
@given(st.lists(st.floats(min_value=-1e8, max_value=1e8, allow_nan=False), min_size=4, max_size=4))
def test_nearest_spd_always_passes_check_spd(values) -> None:
    a = np.array(values).reshape(2, 2)
    spd.check_spd(spd.nearest_spd(a))  # raises if not


def test_nearest_spd_of_the_reported_case() -> None:
    spd.check_spd(spd.nearest_spd(np.diag([-1.0, 1e6])))


# -- 7: typed errors for wrong types --------------------------------------------------------


@pytest.mark.parametrize(
    "call",
    [
        lambda: Gmm(-1),
        lambda: Gmm(2, seed=-1),
        lambda: Gmm(2, max_iter=2**70),
        lambda: Gmm(2, init=None),
        lambda: spd.distance(np.eye(2), np.eye(2), metric=None),
        lambda: spd.karcher_mean(np.stack([np.eye(2)] * 2), max_iter=-3),
        lambda: Kmp(np.zeros((3, 1)), np.zeros((3, 1)), 1e-3, insert_mode=None),
        lambda: TrajectorySkill.learn(np.zeros((1, 5, 1)), np.zeros((1, 5, 1)), seed=-1),
        lambda: spd.chol_vec(np.eye(2) * (1 + 1j)),
    ],
)
def test_wrong_argument_types_are_invalid_parameter_errors(call) -> None:
    with pytest.raises(kmpgym.InvalidParameterError):
        call()


def test_gmr_dimension_indices_must_be_non_negative() -> None:
    g = Gmm(2).fit(np.random.default_rng(0).normal(size=(50, 2)))
    with pytest.raises(kmpgym.InvalidParameterError):
        g.regress(np.zeros((1, 1)), [-1], [1])


def test_env_arguments_and_options_are_checked() -> None:
    import gymnasium as gym

    with pytest.raises(ValueError, match="tangent_scale"):
        gym.make("kmpgym/PushButtonViaSPD-v0", action={"tangent_scale": float("nan")})
    env = gym.make("kmpgym/PushButtonViaSPD-v0")
    with pytest.raises(kmpgym.InvalidContextError):
        env.reset(options={"context": "x"})


def test_skill_files_use_the_api_spellings_and_old_files_still_load(skill_json) -> None:
    text = json.dumps(skill_json)
    assert '"equal_bins"' in text and '"append"' in text
    assert "EqualBins" not in text and '"Append"' not in text
    old = text.replace('"equal_bins"', '"EqualBins"').replace('"append"', '"Append"')
    skill = SpdSkill.from_json(old)
    assert json.loads(skill.to_json())["params"] == skill_json["params"]


def test_learn_options_have_one_set_of_defaults_and_unknown_ones_are_refused() -> None:
    assert kmpgym.LEARN_DEFAULTS["n_components"] == 5
    assert kmpgym.LEARN_DEFAULTS["mapping"] == "riemannian"
    demos = rotating_stiffness(n_demos=2, n_steps=20, seed=0)
    a = SpdSkill.learn(demos.inputs, demos.spd, n_components=2)
    b = SpdSkill.learn(demos.inputs, demos.spd, **{**kmpgym.LEARN_DEFAULTS, "n_components": 2})
    assert a.to_json() == b.to_json()
    with pytest.raises(kmpgym.InvalidParameterError, match="unknown option"):
        SpdSkill.learn(demos.inputs, demos.spd, n_component=2)
    with pytest.raises(kmpgym.InvalidParameterError, match="unknown option"):
        TrajectorySkill.learn(demos.inputs, demos.inputs, mapping="cholesky")
