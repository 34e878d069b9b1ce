"""The stiffness action (kmpgym.envs.actions): decode, structure and frame of every action set,
the family/action arguments of the envs, and the registered ids' episodes kept unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kmpgym
from kmpgym import spd
from kmpgym.envs.actions import ACTION_NAMES, StiffnessAction, as_action
from kmpgym.envs.families import FAMILIES, ButtonFamily, as_family
from kmpgym.sim.scene import rotation_from_z
from kmpgym.task.attempts import tilted_axis

REFERENCE = Path(__file__).parent / "data" / "registered_episodes.json"
BASE = np.array([[300.0, 40.0, -20.0], [40.0, 250.0, 10.0], [-20.0, 10.0, 400.0]])

coordinates6 = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)
axes = st.tuples(st.floats(0.0, 60.0), st.floats(0.0, 2 * np.pi))


def frame_diagonal(k: np.ndarray, r: np.ndarray) -> bool:
    inner = r.T @ k @ r
    return bool(np.abs(inner - np.diag(np.diag(inner))).max() <= 1e-9 * np.abs(inner).max())


@settings(max_examples=60, deadline=None)
@given(coordinates6, axes, st.sampled_from(ACTION_NAMES))
def test_decode_is_spd_with_the_structure_in_the_frame(coords, axis, name):
    action = as_action(name, StiffnessAction(tangent_scale=2.0, max_log_ratio=1.5))
    r = action.rotation(tilted_axis(*axis))
    base = action.project(BASE, r)
    k = action.decode(base, np.asarray(coords[: action.tangent_width]), r)
    eig = np.linalg.eigvalsh(k)
    assert eig.min() > 0 and np.allclose(k, k.T)
    # The eigenvalues of K stay within e^±ρ of the base's range (a rotation keeps them).
    b = np.linalg.eigvalsh(base)
    assert eig.min() >= b.min() * np.exp(-1.5) * (1 - 1e-9)
    assert eig.max() <= b.max() * np.exp(1.5) * (1 + 1e-9)
    if action.diagonal:
        assert frame_diagonal(k, r)
        np.testing.assert_allclose(action.project(k, r), k, rtol=1e-9, atol=1e-9)


def test_a_zero_tangent_gives_the_base_and_frames_differ_only_by_the_rotation():
    n = tilted_axis(20.0, 0.7)
    world, task = StiffnessAction(), StiffnessAction(frame="task")
    r = task.rotation(n)
    np.testing.assert_allclose(world.decode(BASE, np.zeros(6), np.eye(3)), BASE, rtol=1e-12)
    a = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # stiffen the frame's z by e
    iso = np.eye(3) * 300.0
    np.testing.assert_allclose(task.decode(iso, a, r) @ n, 300.0 * np.e * n, rtol=1e-9)
    np.testing.assert_allclose(
        world.decode(iso, a, np.eye(3)), np.diag([300.0, 300.0, 300.0 * np.e]), rtol=1e-9
    )
    # The task chart at R is the world chart of the turned coordinates: R S Rᵀ.
    s = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2])
    turned = spd.mandel(r @ spd.unmandel(s) @ r.T)
    np.testing.assert_allclose(task.decode(BASE, s, r), world.decode(BASE, turned, r), rtol=1e-12)


def test_projection_and_observation_in_the_task_frame():
    n = tilted_axis(25.0, 2.0)
    action = StiffnessAction(structure="diagonal", frame="task")
    r = action.rotation(n)
    np.testing.assert_allclose(r @ [0, 0, 1.0], n, atol=1e-12)
    profile = np.stack([BASE, 2 * BASE])
    projected = action.project(profile, r)
    for k, p in zip(profile, projected, strict=True):
        assert frame_diagonal(p, r)
        # the diagonal in the frame is kept: the same axial stiffness along n
        assert n @ p @ n == pytest.approx(n @ k @ n, rel=1e-12)
    observed = action.observed(r @ np.diag([80.0, 90.0, 900.0]) @ r.T, r)
    np.testing.assert_allclose(observed, np.diag([80.0, 90.0, 900.0]), atol=1e-9)
    world = StiffnessAction(structure="diagonal")
    # Exact on any CPU: world-axis projection multiplies by 1.0 and 0.0 (no rounding).
    np.testing.assert_array_equal(world.project(BASE, np.eye(3)), np.diag(np.diag(BASE)))


def test_action_and_family_arguments():
    default = StiffnessAction(tangent_scale=2.5)
    assert as_action(None, default) is default
    assert as_action("diagonal", default) == default.replace(structure="diagonal")
    assert as_action("full-task", default).frame == "task"
    got = as_action({"frame": "task", "stiffness_range": [20, 2000]}, default)
    assert got.tangent_scale == 2.5 and got.stiffness_range == (20.0, 2000.0)
    for bad, message in (
        ("upper", "action must be one of"),
        ({"structure": "upper"}, "structure"),
        ({"scale": 1}, "unknown field"),
        ({"tangent_scale": "1"}, "tangent_scale must be a number"),
        (3, "action must be"),
    ):
        with pytest.raises(ValueError, match=message):
            as_action(bad, default)
    assert as_family(None, "fragile") is FAMILIES["fragile"]
    tilted = as_family({"base": "tilted", "axis_noise": 10}, "v0")
    assert tilted.axis_noise == 10.0 and tilted.tilt_range == (10.0, 25.0)
    assert as_family({"force_range": [8, 9]}, "v0").force_range == (8.0, 9.0)
    assert isinstance(as_family("tilted-task-prior", "v0"), ButtonFamily)
    with pytest.raises(ValueError, match="unknown family"):
        as_family({"base": "nope"}, "v0")


def test_the_task_frame_prior_is_the_demonstration_moved_and_turned():
    """On a tilted button the task-frame prior's nominal K is R K_demo Rᵀ along the press,
    the world-frame prior's is not turned."""
    from kmpgym.sim.scene import TaskContext
    from kmpgym.task.attempts import Perception

    n = tilted_axis(20.0, 0.4)
    context = TaskContext(axis=tuple(n), button_pos=(0.52, 0.01, 0.19))
    perceived = Perception(np.asarray(context.button_pos), n)
    env = gym.make("kmpgym/PushButtonTiltedViaSPD-v1").unwrapped
    task = env.task
    task.set_context(context, perceived)
    vertical = gym.make("kmpgym/PushButtonViaSPD-v0").unwrapped.task
    r = rotation_from_z(n)
    press = slice(round(2.0 / 0.002), round(3.0 / 0.002))
    turned = task.stiffness_profile()[press]
    nominal = vertical.stiffness_profile()[press]
    np.testing.assert_allclose(turned, r @ nominal @ r.T, rtol=0.02, atol=2.0)
    # The queries are the path in the button frame: the demonstrated positions.
    np.testing.assert_allclose(
        task.stiffness_queries[press], vertical.desired_path[press], atol=1e-3
    )


def episode_record(env_id: str, seeds: range) -> list[dict]:
    env = gym.make(env_id)
    rng = np.random.default_rng(7)
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        first = obs.tolist()
        total, done, info = 0.0, False, {}
        while not done:
            a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            obs, r, term, trunc, info = env.step(a)
            total += float(r)
            done = term or trunc
        out.append(
            {
                "first_obs": first,
                "return": total,
                "is_success": bool(info["is_success"]),
                "peak_force": float(info["peak_force"]),
            }
        )
    env.close()
    return out


@pytest.mark.parametrize("env_id", kmpgym.ENV_IDS)
def test_registered_ids_are_unchanged(env_id):
    """Seeded episodes of every registered id against the values recorded when the id was
    registered (the -v0 ids: before the family/action redesign, which kept them bitwise on
    the recording machine; other CPUs round differently, hence the tolerances)."""
    reference = json.loads(REFERENCE.read_text())[env_id]
    got = episode_record(env_id, range(len(reference)))
    for ref, new in zip(reference, got, strict=True):
        np.testing.assert_allclose(new["first_obs"], ref["first_obs"], rtol=1e-6, atol=1e-7)
        assert new["return"] == pytest.approx(ref["return"], rel=1e-4, abs=1e-5)
        assert new["peak_force"] == pytest.approx(ref["peak_force"], rel=1e-4, abs=1e-4)
        assert new["is_success"] == ref["is_success"]


def test_the_prior_anchor_makes_a_zero_action_return_to_the_prior():
    env = gym.make(
        "kmpgym/PushButtonTiltedReplanSPD-v1", action={"frame": "task", "anchor": "prior"}
    ).unwrapped
    env.reset(seed=4)
    env.step(np.ones(7, np.float32))  # move away from the prior first
    step, k = env.via_point(np.zeros(7))
    task = env.task
    prior = task.from_prior_frame(task.prior.stiffness.predict(task.stiffness_queries[[step]]))
    np.testing.assert_allclose(k, prior[0], rtol=1e-9)
    assert not np.allclose(env.executed_stiffness, prior[0], rtol=0.05)
    with pytest.raises(ValueError, match="anchor"):
        gym.make("kmpgym/PushButtonViaSPD-v0", action={"anchor": "executed"})
    with pytest.raises(ValueError, match="anchor"):
        StiffnessAction(anchor="start")


@pytest.mark.parametrize("structure", ["full", "diagonal"])
def test_the_nominal_anchor_makes_the_action_a_residual_about_a_task_frame_constant(structure):
    action = {"frame": "task", "anchor": "nominal", "structure": structure}
    action["nominal_stiffness"] = [150.0, 1200.0]  # a JSON list is accepted
    env = gym.make("kmpgym/PushButtonTiltedReplanSPD-v1", action=action).unwrapped
    env.reset(seed=4)
    width = env.action_space.shape[0]
    env.step(np.ones(width, np.float32))  # the executed stiffness moves away first
    axis = np.asarray(env.perception.axis)
    _, k = env.via_point(np.zeros(width))
    # A zero action: the nominal itself, turned onto the perceived axis, whatever was executed.
    np.testing.assert_allclose(k @ axis, 1200.0 * axis, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.eigvalsh(k), [150.0, 150.0, 1200.0], rtol=1e-9)
    # A constant action, a constant stiffness (the base does not drift with the execution).
    a = np.full(width, 0.3, np.float32)
    _, k1 = env.via_point(a)
    env.step(a)
    _, k2 = env.via_point(a)
    np.testing.assert_allclose(k1, k2, rtol=1e-12)
    if structure == "diagonal":  # still diagonal in the task frame
        r = env.action_rotation()
        inner = r.T @ k1 @ r
        np.testing.assert_allclose(inner, np.diag(np.diag(inner)), atol=1e-9)
    for bad in ([1.0, 1000.0], [200.0], "stiff"):
        with pytest.raises(ValueError, match="nominal_stiffness"):
            StiffnessAction(anchor="nominal", nominal_stiffness=bad)  # type: ignore[arg-type]


def test_the_feedback_rule_targets_its_stiffness_and_acts_within_the_box():
    from agents.feedback_rule import FeedbackRule

    env = gym.make("kmpgym/PushButtonTiltedReplanSPD-v1")
    e = env.unwrapped
    rule = FeedbackRule(approach=600.0, press=1500.0, across=150.0)
    obs, _ = env.reset(seed=0)
    n = e.perception.axis
    k = rule.target(e, obs)  # before contact: stiff along the perceived axis, soft across
    np.testing.assert_allclose(k @ n, 600.0 * n, rtol=1e-9)
    assert sorted(np.linalg.eigvalsh(k).round(6)) == [150.0, 150.0, 600.0]
    along, done = [], False
    while not done:
        action = rule.act(env, obs)
        assert env.action_space.contains(action)
        along.append(float(n @ rule.target(e, obs) @ n))
        obs, _, done, _, _ = env.step(action)
    assert e.contact_onset is not None and max(along) == pytest.approx(1500.0)  # pressed
    assert rule._spring is not None and rule._spring > 50.0  # the spring was sensed
    # The action moves the executed stiffness towards the target (the decode inverted).
    env.reset(seed=1)
    k0 = e.executed_stiffness
    _, k1 = e.via_point(rule.act(env, obs))
    target = rule.target(e, obs)
    assert spd.distance(k1, target) < spd.distance(k0, target)
    # The blind peer: the same tracking of one constant target, whatever is sensed.
    from agents.feedback_rule import ConstantTarget

    blind = ConstantTarget(across=80.0, along=900.0)
    obs, _ = env.reset(seed=2)
    r = e.action_rotation()
    target = r @ np.diag([80.0, 80.0, 900.0]) @ r.T
    done, closest = False, np.inf
    while not done:
        before = spd.distance(e.executed_stiffness, target)
        action = blind.act(env, obs)
        assert env.action_space.contains(action)
        obs, _, done, _, info = env.step(action)
        closest = min(closest, spd.distance(e.executed_stiffness, target))
        if info["decision"] == 1:  # the first step moves towards it
            assert spd.distance(e.executed_stiffness, target) < before
    # It gets there (where the path stands still at the end, no via-point is placed and the
    # plan relaxes towards the prior: the executed K at the very end is not the target).
    assert closest < 0.05 * spd.distance(k0, target)


def test_the_off_diagonal_scale_scales_the_turning_coordinates_only():
    r = rotation_from_z(tilted_axis(15.0, 1.0))
    a = np.array([0.3, -0.2, 0.5, 0.8, -0.6, 0.4])
    scaled = StiffnessAction(frame="task", off_diagonal_scale=0.25)
    plain = StiffnessAction(frame="task")
    expected = plain.decode(BASE, np.concatenate([a[:3], 0.25 * a[3:]]), r)
    np.testing.assert_allclose(scaled.decode(BASE, a, r), expected, rtol=1e-12)
    with pytest.raises(ValueError, match="off_diagonal_scale"):
        StiffnessAction(off_diagonal_scale=0.0)
