"""Algorithm 1 end to end on synthetic rotating stiffness, under both mappings."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kmpgym
from kmpgym import SpdSkill, TrajectorySkill, spd
from kmpgym.datasets import rotating_stiffness, rotation_2d


@pytest.fixture(scope="module")
def demos():
    return rotating_stiffness(n_demos=5, n_steps=100, seed=3)


def per_step_spread(d) -> tuple[np.ndarray, float]:
    """Per-step Karcher means of the demos and the demos' mean distance to them."""
    means = np.stack([spd.karcher_mean(d.spd[:, t])[0] for t in range(d.spd.shape[1])])
    spread = np.mean([spd.distance(d.spd[k], means) for k in range(d.spd.shape[0])])
    return means, float(spread)


@pytest.mark.parametrize("mapping", ["cholesky", "riemannian"])
def test_reproduction_and_adaptation(demos, mapping):
    skill = SpdSkill.learn(demos.inputs, demos.spd, mapping=mapping, n_components=5)
    t = demos.inputs[0]
    pred = skill.predict(t)
    assert pred.shape == (100, 2, 2)
    assert np.all(spd.is_spd(pred))
    _, spread = per_step_spread(demos)
    err = np.mean([spd.distance(demos.spd[k], pred) for k in range(5)])
    assert err <= 1.5 * spread, (err, spread)

    # New start and end stiffness, differing in size and orientation (Fig. 8 style).
    start = rotation_2d(0.6) @ np.diag([300.0, 150.0]) @ rotation_2d(0.6).T
    end = rotation_2d(2.0) @ np.diag([800.0, 60.0]) @ rotation_2d(2.0).T
    skill.adapt([[0.0], [1.0]], np.stack([start, end]), covariances=1e-10)
    assert skill.n_added == 2
    ends = skill.predict([[0.0], [1.0]])
    assert spd.distance(ends[0], start) < 1e-3
    assert spd.distance(ends[1], end) < 1e-3
    q = np.linspace(-0.5, 1.5, 401)
    profile = skill.predict(q[:, None])
    assert np.all(spd.is_spd(profile))
    w_min = np.linalg.eigvalsh(profile).min(axis=1)
    # Inside the demonstrated range the profile stays as stiff as the softest target.
    assert w_min[(q >= 0) & (q <= 1)].min() > 59.0
    # Just outside it, tight end-points that conflict with a confident prior make KMP ring;
    # the Riemannian mapping (the default) keeps that clear of singular, Cholesky does not.
    if mapping == "riemannian":
        assert w_min.min() > 1.0
    skill.clear_adaptation()
    np.testing.assert_allclose(skill.predict(t), pred, rtol=1e-10)


def test_riemannian_decays_to_the_karcher_mean_and_cholesky_stays_spd(demos):
    far = np.array([[50.0]])
    r = SpdSkill.learn(demos.inputs, demos.spd, mapping="riemannian")
    assert spd.distance(r.predict(far)[0], r.base) < 1e-6
    c = SpdSkill.learn(demos.inputs, demos.spd, mapping="cholesky")
    assert np.linalg.eigvalsh(c.predict(far)[0]).min() > 50.0


def test_paper_settings_are_reachable(demos):
    skill = SpdSkill.learn(
        demos.inputs,
        demos.spd,
        mapping="cholesky",
        sigma_f2=1.0,
        r=30.0,
        lam=1.0,
        center_outputs=False,
    )
    assert skill.sigma_f2 == 1.0 and skill.r == 30.0
    assert np.all(spd.is_spd(skill.predict(demos.inputs[0])))


def test_same_seed_same_skill(demos):
    a = SpdSkill.learn(demos.inputs, demos.spd, init="kmeans++", seed=7).predict(demos.inputs[0])
    b = SpdSkill.learn(demos.inputs, demos.spd, init="kmeans++", seed=7).predict(demos.inputs[0])
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("mapping", ["cholesky", "riemannian"])
def test_save_load_round_trip(tmp_path, demos, mapping):
    skill = SpdSkill.learn(demos.inputs, demos.spd, mapping=mapping)
    skill.adapt([[0.3]], np.diag([700.0, 700.0]), covariances=1e-8)
    path = tmp_path / "skill.json"
    skill.save(path)
    back = SpdSkill.load(path)
    q = np.linspace(0, 1, 33)[:, None]
    np.testing.assert_allclose(back.predict(q), skill.predict(q), rtol=1e-12)
    assert back.mapping == mapping and back.n_added == 1
    doc = json.loads(path.read_text())
    assert doc["format"] == "kmpgym-skill" and doc["version"] == kmpgym.SKILL_FORMAT_VERSION


def test_corrupt_or_incompatible_files_are_clear_errors(tmp_path, demos):
    skill = SpdSkill.learn(demos.inputs, demos.spd)
    doc = json.loads(skill.to_json())
    with pytest.raises(kmpgym.SkillFormatError, match="version"):
        SpdSkill.from_json(json.dumps({**doc, "version": 99}))
    with pytest.raises(kmpgym.SkillFormatError, match="JSON"):
        SpdSkill.from_json(skill.to_json()[:-20])
    with pytest.raises(kmpgym.SkillFormatError, match="trajectory"):
        TrajectorySkill.from_json(skill.to_json())
    broken = json.loads(skill.to_json())
    broken["gmm"]["weights"] = [1.0]
    with pytest.raises(kmpgym.SkillFormatError):
        SpdSkill.from_json(json.dumps(broken))
    with pytest.raises(OSError):
        SpdSkill.load(tmp_path / "missing.json")


def test_trajectory_skill_end_point(rng):
    t = np.linspace(0, 1, 80)
    demos_in = np.broadcast_to(t[None, :, None], (4, 80, 1))
    demos_out = np.stack([np.stack([np.sin(t) + 0.01 * k, t**2], -1) for k in range(4)])
    skill = TrajectorySkill.learn(demos_in, demos_out, n_components=4)
    base = skill.predict(t[:, None])
    assert np.abs(base - demos_out.mean(0)).max() < 0.05
    skill.adapt([[1.0]], [[2.0, -1.0]], covariances=1e-10)
    np.testing.assert_allclose(skill.predict([[1.0]]), [[2.0, -1.0]], atol=1e-3)
    _mean, cov = skill.predict_with_covariance(t[:, None])
    assert cov.shape == (80, 2, 2)
    assert np.all(np.linalg.eigvalsh(cov) > -1e-9)


def test_skill_input_errors(demos):
    with pytest.raises(kmpgym.ShapeError):
        SpdSkill.learn(demos.inputs[:, :50], demos.spd)
    with pytest.raises(kmpgym.InvalidParameterError):
        SpdSkill.learn(demos.inputs, demos.spd, mapping="euclid")
    bad = demos.spd.copy()
    bad[2, 10] = -bad[2, 10]
    with pytest.raises(kmpgym.NotSpdError):
        SpdSkill.learn(demos.inputs, bad)
    with pytest.raises(kmpgym.InvalidParameterError):
        SpdSkill.learn(demos.inputs[:1, :3], demos.spd[:1, :3], n_components=5)
    empty = np.zeros((0, 10, 1))
    with pytest.raises(kmpgym.ShapeError):
        SpdSkill.learn(empty, np.zeros((0, 10, 2, 2)))
    skill = SpdSkill.learn(demos.inputs, demos.spd)
    with pytest.raises(kmpgym.NotSpdError):
        skill.adapt([[0.5]], -np.eye(2))
    with pytest.raises(kmpgym.NonFiniteError):
        skill.predict([[np.nan]])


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
