"""The tilted, perceived family (``kmpgym/PushButtonTiltedViaSPD-v0``, its closed-loop
sibling): scene, perception, planning to the perceived pose, the side-load rule, per-axis
gains, the env API, and the physics that makes the stiffness's orientation matter."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import kmpgym
from kmpgym.envs import TILTED_KWARGS
from kmpgym.envs.push_button import PushButtonViaSPDEnv
from kmpgym.envs.push_button_replan import OBSERVATION_DIM_TILTED, PushButtonReplanSPDEnv
from kmpgym.errors import InvalidContextError
from kmpgym.sim.scene import ConeGuide, TaskContext, rotation_from_z
from kmpgym.task.attempts import Perception, PushButtonTask, tilted_axis
from kmpgym.task.demonstrations import PRESS_DEPTH
from kmpgym.task.prior import ViaPoint

ONE_SHOT = "kmpgym/PushButtonTiltedViaSPD-v0"
CLOSED_LOOP = "kmpgym/PushButtonTiltedReplanSPD-v0"


def tilted_context(tilt: float = 20.0, force: float = 20.0) -> TaskContext:
    c = TaskContext(axis=tuple(tilted_axis(tilt, 0.3)))
    return c.replace(spring_stiffness=force / (c.preload + c.press_threshold))


def constant(k: np.ndarray) -> list[ViaPoint]:
    return [ViaPoint(phase, k) for phase in (0.45, 0.7, 0.95)]


@pytest.mark.parametrize("env_id", [ONE_SHOT, CLOSED_LOOP])
@pytest.mark.parametrize("structure", ["full", "diagonal"])
def test_checkers_and_spaces(env_id, structure):
    env = gym.make(env_id, action=structure)
    e = env.unwrapped
    width = 6 if structure == "full" else 3
    if env_id == ONE_SHOT:
        assert env.action_space.shape == (2 * (1 + width),)
        assert env.observation_space.shape == (6,)  # perceived seat offset and axis
    else:
        assert env.action_space.shape == (1 + width,)
        assert env.observation_space.shape == (OBSERVATION_DIM_TILTED,)
    gym_check_env(e, skip_render_check=True)
    sb3_check_env(e, warn=True)
    assert env_id in kmpgym.ENV_IDS


@pytest.mark.parametrize("env_class", [PushButtonViaSPDEnv, PushButtonReplanSPDEnv])
def test_same_seed_same_episode(env_class):
    runs = []
    for _ in range(2):
        env = env_class(**TILTED_KWARGS)
        rng = np.random.default_rng(1)
        obs, _ = env.reset(seed=11)
        trace = [obs]
        done = False
        while not done:
            obs, reward, done, _, info = env.step(
                rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            )
            trace += [obs, reward, info["side_load"], info["peak_force"]]
        runs.append(trace)
    # The same seed twice on one machine: compared exactly.
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_contexts_are_tilted_and_perceived_with_noise():
    env = PushButtonViaSPDEnv(**TILTED_KWARGS)
    tilts, angle_errors, seat_errors = [], [], []
    for seed in range(60):
        obs, _ = env.reset(seed=seed)
        tilts.append(env.context.tilt_deg)
        p = env.perception
        np.testing.assert_allclose(obs[3:6], p.axis, atol=1e-6)  # the perceived axis
        angle_errors.append(np.degrees(np.arccos(np.clip(p.axis @ env.context.axis, -1, 1))))
        seat_errors.append(p.position - env.context.button_pos)
    assert 10.0 <= min(tilts) and max(tilts) <= 25.0 and max(tilts) - min(tilts) > 8.0
    # σ = 3 deg about two directions: the angle is Rayleigh, mean 3 √(π/2) ≈ 3.8 deg.
    assert 2.5 < np.mean(angle_errors) < 5.0
    assert 0.003 < np.std(seat_errors) < 0.007  # σ = 5 mm per axis


def test_the_path_is_planned_to_the_perceived_pose():
    env = PushButtonViaSPDEnv(**TILTED_KWARGS)
    env.reset(seed=4)
    p, n = env.perception.position, env.perception.axis
    path = env.task.desired_path
    # The press ends PRESS_DEPTH beyond the perceived seat along the perceived axis, and the
    # approach (1.4 s) is 5 cm out along it; the demonstrations' own spread is ±3 mm.
    np.testing.assert_allclose(path[-1], p - PRESS_DEPTH * n, atol=4e-3)
    np.testing.assert_allclose(path[round(1.4 / env.task.sim.dt) - 1], p + 0.05 * n, atol=4e-3)
    true_end = np.asarray(env.context.button_pos) - PRESS_DEPTH * np.asarray(env.context.axis)
    assert np.linalg.norm(path[-1] - true_end) > 1e-3  # not to the true one


def test_bad_arguments_name_what_was_wrong():
    family_cases = [
        ({"tilt_range": (0.0, 95.0)}, "tilt_range"),
        ({"tilt_range": (20.0, 10.0)}, "tilt_range"),
        ({"axis_noise": -1.0}, "axis_noise"),
        ({"position_noise": -0.01}, "position_noise"),
        ({"guide": {"top_radius": 0.04}}, "wider than the cap"),
        ({"guide": {"floor_radius": 0.03}}, "floor_radius"),
        ({"guide": {"depth": -0.01}}, "depth"),
        ({"guide": {"chamfer": 1.0}}, "guide"),
        ({"lateral_force_limit": 0.0}, "lateral_force_limit"),
        ({"plan_to_perceived": "False"}, "plan_to_perceived"),
        ({"prior_frame": "tool"}, "prior_frame"),
        ({"tilt": 3.0}, "unknown field"),
    ]
    action_cases = [
        ({"structure": "upper"}, "structure"),
        ({"frame": "tool"}, "frame"),
        ({"tangent_scale": float("nan")}, "tangent_scale"),
        ({"scale": 1.0}, "unknown field"),
        ("upper", "action must be one of"),
    ]
    for env_class in (PushButtonViaSPDEnv, PushButtonReplanSPDEnv):
        for changes, message in family_cases:
            with pytest.raises(ValueError, match=message):
                env_class(**{**TILTED_KWARGS, "family": {"base": "tilted", **changes}})
        for action, message in action_cases:
            with pytest.raises(ValueError, match=message):
                env_class(**{**TILTED_KWARGS, "action": action})
        with pytest.raises(ValueError, match="unknown family"):
            env_class(family="tilted-v9")
    with pytest.raises(InvalidContextError, match="at most"):
        TaskContext(axis=(1.0, 0.0, 0.2))
    with pytest.raises(InvalidContextError, match="axis"):
        TaskContext(axis=(0.0, 0.0, 0.0))
    env = PushButtonReplanSPDEnv(**TILTED_KWARGS)
    with pytest.raises(InvalidContextError):
        env.reset(options={"context": {"axis": (0, 0, 1)}})
    env.reset(options={"context": tilted_context()})  # a valid one is taken as is
    assert env.context.tilt_deg == pytest.approx(20.0)


def test_per_axis_gains_execute_diagonal_stiffness():
    env = PushButtonReplanSPDEnv(**{**TILTED_KWARGS, "action": "diagonal"})
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(4):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        k = np.asarray(info["stiffness"])
        np.testing.assert_array_equal(k, np.diag(np.diag(k)))
        if "via_point" in info:
            v = np.asarray(info["via_point"]["stiffness"])
            np.testing.assert_allclose(v, np.diag(np.diag(v)), atol=1e-9)
    traces = env.attempt().traces
    off = traces.stiffness - np.einsum("sij,ij->sij", traces.stiffness, np.eye(3))
    assert np.abs(off).max() == 0.0
    one_shot = PushButtonViaSPDEnv(**{**TILTED_KWARGS, "action": "diagonal"})
    one_shot.reset(seed=2)
    points = one_shot.via_points(rng.uniform(-1, 1, 8))
    profile, _ = one_shot.task.executed_profile(points)
    assert np.abs(profile - np.einsum("sij,ij->sij", profile, np.eye(3))).max() == 0.0


def test_contacts_with_the_guide_press_the_button_in_both_runners():
    context = tilted_context()
    guide = ConeGuide()
    n = np.asarray(context.axis)
    k = rotation_from_z(n) @ np.diag([80.0, 80.0, 900.0]) @ rotation_from_z(n).T
    outcomes = []
    for runner in ("native", "python"):
        task = PushButtonTask(context=context, runner=runner, guide=guide)
        task.set_context(context, Perception(np.asarray(context.button_pos), n))
        outcomes.append(task.attempt(constant(k), record=True).state)
    native, python = outcomes
    assert native.pressed and python.pressed
    assert native.peak_force == pytest.approx(python.peak_force, rel=0.05)
    assert native.max_travel == pytest.approx(python.max_travel, abs=3e-4)


def test_the_orientation_of_the_stiffness_decides_the_side_load():
    """The family's physics: a tip that lands 8 mm off the seat of a 20 deg tilted button
    (the perception error) is centred by the guide if the arm is compliant across the axis
    and stiff along it; a stiffness stiff across it (isotropic) or with world-axis gains
    side-loads the cap past the 3 N limit, at the same stiffness along the axis."""
    context = tilted_context(tilt=20.0, force=20.0)
    task = PushButtonTask(context=context, guide=ConeGuide(), lateral_force_limit=3.0)
    n = np.asarray(context.axis)
    r = rotation_from_z(n)
    off_seat = r @ np.array([0.008, 0.0, 0.0])
    task.set_context(context, Perception(np.asarray(context.button_pos) + off_seat, n))
    along = 900.0
    aligned = task.attempt(constant(r @ np.diag([80.0, 80.0, along]) @ r.T))
    isotropic = task.attempt(constant(np.eye(3) * along))
    # World-axis gains as close to the aligned matrix as a diagonal gets: its diagonal.
    per_axis = task.attempt(constant(np.diag(np.diag(r @ np.diag([80.0, 80.0, along]) @ r.T))))
    assert aligned.success and aligned.side_load < 2.0
    assert aligned.state.pressed and isotropic.state.pressed
    assert not isotropic.success and isotropic.side_load > 4.0
    assert not per_axis.success
    assert per_axis.side_load > 3.0 or not per_axis.state.pressed


def test_vertical_family_is_unchanged_by_the_new_arguments():
    """Vertical contexts plan exactly the v0 path and draw the v0 random streams."""
    env = PushButtonViaSPDEnv()
    env.reset(seed=5)
    assert env.observation_space.shape == (4,) and env.action_space.shape == (14,)
    prior = env.task.prior
    np.testing.assert_array_equal(
        prior.desired_path(env.context),
        prior.desired_path_to(env.context.button_pos, (0.0, 0.0, 1.0)),
    )
    _, _, _, _, info = env.step(np.zeros(14, np.float32))
    assert "side_load" not in info  # not judged: absent (a masked entry in vector envs)
    assert "reward_side_load" not in info


def test_agents_evaluate_and_optimise_on_the_tilted_contexts():
    """Training-time evaluation, the optimisers and held-out episodes draw the env's own
    (tilted) contexts; a seed per context fixes the perception of a held-out episode."""
    from agents.optimize import Scorer
    from agents.train import make_eval_env

    venv = make_eval_env(3, 0, None, ONE_SHOT)
    contexts = venv.envs[0].env.contexts
    assert all(c.tilt_deg >= 10.0 for c in contexts)
    venv.close()
    scorer = Scorer(2, {}, ONE_SHOT)
    assert scorer.distribution.tilt_range == (10.0, 25.0)
    vec = scorer.venv.unwrapped
    context = tilted_context()
    seen = []
    for _ in range(2):
        vec.reset_contexts([context, context], seeds=[5, 6])
        seen.append([e.perception.position.copy() for e in vec.envs])
    np.testing.assert_array_equal(seen[0][0], seen[1][0])
    assert not np.array_equal(seen[0][0], seen[0][1])
    with pytest.raises(ValueError, match="seeds"):
        vec.reset_contexts([context], seed=1, seeds=[1])
    scorer.close()


def test_comparison_rows_and_hand_set_axis_via_points(tmp_path):
    import json

    from agents.tilted import axis_via_points, learned_rows, markdown, optimizer_rows

    n = tilted_axis(20.0, 1.0)
    for v, along in zip(axis_via_points(n), (1500.0, 900.0), strict=True):
        np.testing.assert_allclose(v.stiffness @ n, along * n, atol=1e-9)  # stiff along n
        across = np.cross(n, [0.0, 0.0, 1.0])
        across /= np.linalg.norm(across)
        np.testing.assert_allclose(v.stiffness @ across, 200.0 * across, atol=1e-9)
    from agents.sweep import report

    trial = {  # what agents.sweep's trial returns, written by its own report()
        "config": "crossq diagonal",
        "algo": "crossq",
        "env_id": CLOSED_LOOP,
        "env_kwargs": {"action": "diagonal"},
        "seed": 0,
        "n_timesteps": 100,
        "success_rate": 0.25,
        "mean_reward": 0.0,
        "per_context": [{"is_success": s} for s in (True, False, False, False)],
        "curve": {"timesteps": [], "success": [], "wall_seconds": []},
        "node_id": None,
    }
    failed = {**trial, "seed": 1, "failed": True, "error": "boom", "log": None}
    # No action argument: the id's registered one (v4: full SPD in the task frame).
    registered = {**trial, "seed": 2, "env_id": "kmpgym/PushButtonTiltedReplanSPD-v4"}
    registered["env_kwargs"] = {}
    report([trial, failed, registered], tmp_path)
    rows = learned_rows(tmp_path / "sweep.json")
    (name, r) = next(iter(rows.items()))
    assert "closed-loop" in name and "diagonal-world" in name and r["success_rate"] == 0.25
    assert any("full-task, seed 2" in name for name in rows)
    lo, hi = r["success_ci95"]
    assert lo < 0.25 < hi
    optimised = {
        "oracle": {"success_rate": 0.975, "n_contexts": 400},
        "blind": {"success_rate": 0.5, "n_contexts": 400},
    }
    (tmp_path / "optimize.json").write_text(json.dumps(optimised))
    both = optimizer_rows(tmp_path / "optimize.json", "full")
    assert [r["success_rate"] for r in both.values()] == [0.975, 0.5]
    assert "97.5 %" in markdown(both)


def test_the_perceived_action_frame_turns_the_via_points_onto_the_perceived_axis():
    env = PushButtonReplanSPDEnv(**{**TILTED_KWARGS, "action": "full-task"})
    env.reset(seed=3)
    n = env.perception.axis
    env._k_now = np.eye(3) * 300.0  # an isotropic executed stiffness, to read the rotation
    a = np.zeros(7, np.float32)
    a[3] = 1.0  # the third tangent coordinate: stiffen along the frame's z
    _, k = env.via_point(a)
    np.testing.assert_allclose(k @ n, 300.0 * np.e * n, rtol=1e-9)
    world = PushButtonReplanSPDEnv(**TILTED_KWARGS)
    world.reset(seed=3)
    world._k_now = np.eye(3) * 300.0
    _, k_world = world.via_point(a)
    np.testing.assert_allclose(k_world, np.diag([300.0, 300.0, 300.0 * np.e]), rtol=1e-9)
    with pytest.raises(ValueError, match="frame"):
        PushButtonViaSPDEnv(**{**TILTED_KWARGS, "action": {"frame": "tool"}})


def test_grid_oracle_candidates_span_every_action_set_and_frame():
    from agents.grid_oracle import AXIAL_GRID, candidates, failure_kind, solve_context

    assert len(AXIAL_GRID) == 13 and AXIAL_GRID[0] == 250.0 and AXIAL_GRID[-1] == 2500.0
    perceived, true = tilted_axis(18.0, 2.0), tilted_axis(21.0, 2.1)
    sets = {name: candidates(name, perceived, true) for name in ("full", "diagonal-task")}
    sets["diagonal-world"] = candidates("diagonal-world", perceived, true)
    sets["full-true-axis"] = candidates("full-true-axis", perceived, true)
    assert [len(v) for v in sets.values()] == [741, 117, 117, 39]
    r = rotation_from_z(perceived)
    for k in sets["full"][:39]:  # the first 39: turned onto the perceived axis
        np.testing.assert_allclose(
            k @ perceived, (perceived @ k @ perceived) * perceived, atol=1e-9
        )
    stiff = []
    for k in sets["full"]:
        w, v = np.linalg.eigh(k)
        if w[2] > 2 * w[1]:  # stiff along one direction: its eigenvector is d
            stiff.append(v[:, 2])
    angles = {round(np.degrees(np.arccos(np.clip(abs(d @ perceived), 0, 1)))) for d in stiff}
    assert angles == {0, 5, 10, 15}
    for k in sets["diagonal-task"]:  # diagonal in the perceived frame
        inner = r.T @ k @ r
        np.testing.assert_allclose(inner, np.diag(np.diag(inner)), atol=1e-9)
    for k in sets["diagonal-world"]:
        np.testing.assert_array_equal(k, np.diag(np.diag(k)))
    for k in sets["full-true-axis"]:
        np.testing.assert_allclose(k @ true, (true @ k @ true) * true, atol=1e-9)
    # One real context: an easy one is solved by the first candidates; a failure is named.
    env = gym.make(ONE_SHOT, action="full-world")
    result = solve_context(env, "full", 0, tilted_context(15.0, 15.0), 3)
    assert result["solved"] and result["episodes"] < 200
    task = env.unwrapped.task
    assert failure_kind([], task) == "never pressed"
    env.close()


def test_structured_oracle_profiles_have_each_sets_structure_and_frame():
    from agents.structured_oracle import (
        ACROSS_RANGE,
        ALONG_RANGE,
        DIMENSIONS,
        MAX_TURN_DEG,
        START,
        solve_context,
        stiffnesses,
    )

    perceived = tilted_axis(18.0, 2.0)
    r = rotation_from_z(perceived)
    rng = np.random.default_rng(0)
    for _ in range(20):
        for name, dim in DIMENSIONS.items():
            x = rng.uniform(-1.2, 1.2, dim)  # outside the box too: clipped onto it
            ks = stiffnesses(name, x, perceived)
            assert len(ks) == 3
            for k in ks:
                w = np.linalg.eigvalsh(k)
                assert ACROSS_RANGE[0] * (1 - 1e-9) <= w[0] and w[-1] <= ALONG_RANGE[1] * (1 + 1e-9)
                np.testing.assert_allclose(k, k.T, atol=1e-9)
            if name == "full":  # one stiff direction for all three, within the turn bound
                for k in ks:
                    w, v = np.linalg.eigh(k)
                    d = v[:, np.argmax(np.abs(v.T @ perceived))]
                    k_along = d @ k @ d
                    np.testing.assert_allclose(k @ d, k_along * d, atol=1e-6 * k_along)
                    angle = np.degrees(np.arccos(min(1.0, abs(d @ perceived))))
                    assert angle <= np.hypot(MAX_TURN_DEG, MAX_TURN_DEG) + 1e-6
            elif name == "diagonal-task":
                for k in ks:
                    inner = r.T @ k @ r
                    np.testing.assert_allclose(inner, np.diag(np.diag(inner)), atol=1e-9)
            else:
                for k in ks:
                    np.testing.assert_array_equal(k, np.diag(np.diag(k)))
    # The centre: the stiff direction on the perceived axis, the ranges' geometric means.
    k = stiffnesses("full", np.asarray(START["full"]), perceived)[0]
    np.testing.assert_allclose(perceived @ k @ perceived, np.sqrt(np.prod(ALONG_RANGE)))
    np.testing.assert_allclose(k @ perceived, (perceived @ k @ perceived) * perceived, atol=1e-9)
    with pytest.raises(ValueError, match="8 numbers"):
        stiffnesses("full", np.zeros(9), perceived)
    # One real context: solved within a small budget; a zero budget reports why not.
    env = gym.make(ONE_SHOT, action="full-world")
    result = solve_context(env, "full", 0, tilted_context(15.0, 15.0), 3, budget=120)
    assert result["solved"] and result["episodes"] <= 120 and len(result["x"]) == 8
    assert solve_context(env, "full", 0, tilted_context(15.0, 15.0), 3, budget=0) == {
        "solved": False,
        "episodes": 0,
        "failure": "never pressed",
    }
    env.close()


def test_oracle_rollouts_are_successful_closed_loop_episodes_as_the_agent_sees_them():
    from agents.oracle_rollouts import candidate_set, oracle_rollouts

    assert candidate_set(gym.make("kmpgym/PushButtonTiltedReplanSPD-v1")) == "full"
    for action, name in (("diagonal-task", "diagonal-task"), ("diagonal-world", "diagonal-world")):
        assert candidate_set(gym.make("kmpgym/PushButtonTiltedReplanSPD-v1", action=action)) == name
    data = oracle_rollouts("kmpgym/PushButtonTiltedReplanSPD-v1", 2, seed=31, max_tries=80)
    env = gym.make("kmpgym/PushButtonTiltedReplanSPD-v1")
    n = len(data["rewards"])
    assert data["observations"].shape == (n, env.observation_space.shape[0])
    assert data["actions"].shape == (n, env.action_space.shape[0])
    assert np.all(np.abs(data["actions"]) <= 1.0) and np.all(np.abs(data["observations"]) <= 1.0)
    for i in np.flatnonzero(data["solved"]):
        rows = np.flatnonzero(data["episode"] == i)
        assert len(rows) == env.unwrapped.n_decisions  # whole episodes, ending terminated
        assert data["terminated"][rows[-1]] and not data["terminated"][rows[:-1]].any()
        # each episode succeeded: its success bonus is in its last reward
        assert data["rewards"][rows[-1]] > 0.5
        np.testing.assert_array_equal(
            data["observations"][rows[1:]], data["next_observations"][rows[:-1]]
        )
    assert data["solved"].sum() >= 1 and data["episodes_spent"] >= data["solved"].sum()


def test_the_body_quaternion_and_the_path_rotation_agree():
    import mujoco

    from kmpgym.sim.scene import axis_quat

    for tilt, azimuth in ((0.0, 0.0), (12.0, 0.4), (25.0, 2.5), (60.0, -1.0)):
        n = tilted_axis(tilt, azimuth)
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, axis_quat(n))
        np.testing.assert_allclose(m.reshape(3, 3), rotation_from_z(n), atol=1e-12)


def test_report_readers_refuse_another_envs_reports_and_keep_every_run(tmp_path):
    import json

    from agents.evaluate import read_optimizer_rows
    from agents.tilted import optimizer_rows, report_rows, unique

    opt = {"env_id": "kmpgym/PushButtonFragileViaSPD-v0", "contexts_seed": 1, "contexts": 4}
    (tmp_path / "optimize.json").write_text(json.dumps(opt))
    with pytest.raises(SystemExit, match="was made on kmpgym/PushButtonFragileViaSPD-v0"):
        read_optimizer_rows(tmp_path / "optimize.json", 4, 1, "kmpgym/PushButtonViaSPD-v0")
    with pytest.raises(SystemExit, match="was made on"):
        optimizer_rows(tmp_path / "optimize.json", "full", ONE_SHOT)
    (tmp_path / "grid.json").write_text(json.dumps({"env_id": CLOSED_LOOP, "rows": {}}))
    assert report_rows(tmp_path / "grid.json", ONE_SHOT, "grid") == {}  # its sibling: fine
    structured = {"env_id": ONE_SHOT, "budget": 8, "rows": {"full": {"success_rate": 1.0}}}
    (tmp_path / "structured.json").write_text(json.dumps(structured))
    assert list(report_rows(tmp_path / "structured.json", ONE_SHOT, "grid")) == [
        "structured CMA-ES oracle (true episode), full"
    ]
    rule = {"env_id": CLOSED_LOOP, "kind": "constant", "rule": {"along": 1.0}, "solved": [True]}
    (tmp_path / "constant.json").write_text(json.dumps(rule))
    (constant,) = report_rows(tmp_path / "constant.json", ONE_SHOT, "rule").values()
    assert constant["method"] == "blind" and constant["success_rate"] == 1.0
    v4 = "kmpgym/PushButtonTiltedReplanSPD-v4"  # another id of the family: the same episodes
    told = {"env_id": v4, "env_kwargs": {}, "kind": "told", "rule": {}, "solved": [True, False]}
    (tmp_path / "told.json").write_text(json.dumps(told))
    (name,) = report_rows(tmp_path / "told.json", "kmpgym/PushButtonTiltedViaSPD-v1", "rule")
    assert name.startswith("sensed-spring controller told the true spring (")
    noisy = {**told, "env_kwargs": {"family": "tilted-noisy-axis-over-time"}}
    (tmp_path / "noisy.json").write_text(json.dumps(noisy))
    with pytest.raises(SystemExit, match="buttons and perception differ"):
        report_rows(tmp_path / "noisy.json", "kmpgym/PushButtonTiltedViaSPD-v1", "rule")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(SystemExit, match="not a readable"):
        report_rows(tmp_path / "bad.json", ONE_SHOT, "grid")
    rows = {"agent, seed 0": {}}
    assert unique(rows, "agent, seed 0") == "agent, seed 0 (2)"
    assert unique(rows, "other") == "other"


def test_a_cap_that_would_sink_into_the_floor_is_refused():
    with pytest.raises(ValueError, match="cap_radius must be at most"):
        ConeGuide(cap_radius=0.5, top_radius=0.4)
    from kmpgym.errors import InvalidContextError
    from kmpgym.sim.scene import button_placement

    low = TaskContext(button_pos=(0.5, 0.0, 0.06), axis=tuple(tilted_axis(55.0, 0.0)))
    with pytest.raises(InvalidContextError, match="pedestal"):
        button_placement(low, ConeGuide(cap_radius=0.08, top_radius=0.07))


def test_the_spring_controller_rows_count_every_failure_once():
    from agents.tilted import SPRING_ACTION_SETS, markdown, spring_rows

    rows = spring_rows(6)
    assert len(rows) == len(SPRING_ACTION_SETS)
    for name, r in rows.items():
        failed = round((1.0 - r["success_rate"]) * r["n_contexts"])
        assert sum(r["failures"].values()) == failed, name
    assert "never pressed" in markdown(rows)
    noisy = spring_rows(2, "tilted-noisy-axis-over-time")
    assert all("tilted-noisy-axis-over-time" in name for name in noisy)
