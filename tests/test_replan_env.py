"""The closed-loop env ``kmpgym/PushButtonReplanSPD-v0``: API, determinism, incremental KMP,
continuity of the executed stiffness, reward bookkeeping, segments rendered in order."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import kmpgym
from kmpgym.envs.push_button_replan import OBSERVATION_DIM, PushButtonReplanSPDEnv
from kmpgym.sim.scene import TaskContext

ENV_ID = "kmpgym/PushButtonReplanSPD-v0"
TERMS = ("reward_success", "reward_progress", "reward_force", "reward_effort")


@pytest.fixture(scope="module")
def env() -> PushButtonReplanSPDEnv:
    return PushButtonReplanSPDEnv()


def rollout(env, seed, policy, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    steps = [(obs, 0.0, {})]
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert not truncated
        steps.append((obs, reward, info))
        done = terminated
    return steps


def test_registered_with_its_spaces():
    assert ENV_ID in kmpgym.ENV_IDS and ENV_ID in gym.registry
    e = gym.make(ENV_ID)
    assert e.action_space.shape == (7,) and e.observation_space.shape == (OBSERVATION_DIM,)
    assert e.unwrapped.n_decisions == 11  # every 0.25 s from 1.4 s to the end at 4 s


def test_gymnasium_and_sb3_checkers():
    e = PushButtonReplanSPDEnv()
    gym_check_env(e, skip_render_check=True)
    sb3_check_env(e, warn=True)


def test_same_seed_same_episode(env):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (11, 7)).astype(np.float32)
    runs = []
    for _ in range(2):
        count = iter(range(len(actions)))
        runs.append(rollout(env, 7, lambda _o, c=count: actions[next(c)]))
    # Two runs of one seed in one process: same-machine determinism, so compared exactly.
    for (o1, r1, i1), (o2, r2, i2) in zip(*runs, strict=True):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and i1 == i2
    other = rollout(env, 8, lambda _o: actions[0])
    assert not np.array_equal(other[0][0], runs[0][0][0])


def test_decisions_extend_the_kmp_and_pin_the_executed_stiffness():
    env = PushButtonReplanSPDEnv()
    env.reset(seed=3)
    assert env.skill.n_added == 0 and env.time == pytest.approx(1.4)
    knots = []
    boundaries = []
    for k in range(env.n_decisions):
        before = env._k_now.copy()
        a = np.zeros(7, np.float32)
        a[3] = 1.0 if k % 2 == 0 else -1.0  # alternate: stiffen, soften along z
        _, _, terminated, _, info = env.step(a)
        knots.append(info["knots"])
        traces = env.attempt().traces
        i = round(info["time"] / env.dt) - env.period_steps
        if "via_point" in info and i > 0 and not terminated:
            boundaries.append((before, traces.stiffness[i]))
    # Two knots (pin + via) per decision while the path moves; never refit: counts only grow.
    assert knots[0] == 2 and all(b >= a for a, b in itertools.pairwise(knots))
    assert knots[-1] <= 2 * env.n_decisions
    assert len(boundaries) >= 4
    for before, first in boundaries:
        # The first step after a decision continues the stiffness executed before it.
        assert np.abs(first - before).max() <= 0.05 * np.abs(before).max()
    # A stiffening decision raised the z stiffness well above the prior's 200 N/m.
    assert max(np.asarray(env.attempt().traces.stiffness)[:, 2, 2]) > 400


def test_rewards_are_the_sum_of_the_terms_and_sum_like_the_one_shot_env(env):
    steps = rollout(env, 11, lambda _o: np.zeros(7, np.float32))
    totals = dict.fromkeys(TERMS, 0.0)
    for _, reward, info in steps[1:]:
        assert reward == pytest.approx(sum(info[t] for t in TERMS))
        for t in TERMS:
            totals[t] += info[t]
    final = steps[-1][2]
    assert "is_success" in final and all("is_success" not in s[2] for s in steps[1:-1])
    # Telescoping potentials: the episode's progress term is the one-shot formula.
    ctx = env.context
    progress = min(1.0, final["travel"] / ctx.press_threshold) * min(
        1.0, final["hold_time"] / ctx.hold_time
    )
    assert totals["reward_progress"] == pytest.approx(0.3 * progress, abs=1e-12)
    assert totals["reward_effort"] == pytest.approx(-0.1 * final["mean_stiffness"] / 1000, rel=1e-9)


def test_the_contact_term_telescopes_to_the_peak_over_the_required_force():
    env = gym.make("kmpgym/PushButtonTiltedReplanSPD-v1", contact_weight=0.5)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    total, done = 0.0, False
    while not done:
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        _, reward, terminated, truncated, info = env.step(action)
        terms = [k for k in info if k.startswith("reward_")]
        assert "reward_contact" in terms and reward == pytest.approx(sum(info[k] for k in terms))
        total += info["reward_contact"]
        done = terminated or truncated
    expected = 0.5 * min(1.0, info["peak_force"] / info["required_force"])
    assert total == pytest.approx(expected, abs=1e-12) and total > 0
    # Off by default: no such term, so the registered ids' rewards and info are unchanged.
    plain = gym.make("kmpgym/PushButtonTiltedReplanSPD-v1")
    plain.reset(seed=3)
    assert "reward_contact" not in plain.step(np.zeros(7, np.float32))[4]
    with pytest.raises(ValueError, match="contact_weight must be in"):
        gym.make("kmpgym/PushButtonReplanSPD-v0", contact_weight=-1.0)


def test_the_sensed_contact_drives_the_press():
    """Stiffening along z once the force sensor reports contact presses a 20 N button that
    the prior alone (a zero action holds the stiffness) cannot move past the threshold."""
    env = PushButtonReplanSPDEnv()
    ctx = TaskContext().replace(spring_stiffness=20.0 / 0.012)

    def on_contact(obs):
        a = np.zeros(7, np.float32)
        a[3] = 1.0 if obs[10] * 40 > 1.0 or obs[12] > 0 else 0.0
        return a

    held = rollout(env, 0, lambda _o: np.zeros(7, np.float32), {"context": ctx})[-1][2]
    pushed = rollout(env, 0, on_contact, {"context": ctx})
    assert held["travel"] < ctx.press_threshold <= pushed[-1][2]["travel"]
    # The contact shows in the observation before the press: force, then depth.
    forces = [obs[10] * 40 for obs, _, _ in pushed]
    depths = [obs[12] * 15 for obs, _, _ in pushed]
    assert forces[0] < 1.0 < max(forces) and depths[0] == 0.0 and max(depths) > 8.0


def test_bad_actions_and_arguments():
    env = PushButtonReplanSPDEnv()
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.full(7, np.nan, np.float32))
    assert terminated and info["is_success"] is False and "action" in info["failure"]
    assert np.isfinite(reward) and reward <= -0.99
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(7, np.float32))
    for bad in (
        {"decision_period": 0.0},
        {"offset_range": (0.5, 0.2)},
        {"first_decision": 5.0},
        {"force_noise": -1.0},
        {"stiffness_length_scale": float("nan")},
        {"family": {"force_range": (20.0, 10.0)}},
        {"family": {"position_range": 0.0}},
        {"offset_range": 0.3},
        {"prior": object()},
        {"action": {"via_covariance": 0.0}},
    ):
        with pytest.raises(ValueError):
            PushButtonReplanSPDEnv(**bad)
    with pytest.raises(kmpgym.InvalidContextError):
        env.reset(options={"context": "not a context"})


def test_the_context_ranges_are_arguments():
    env = PushButtonReplanSPDEnv(family={"position_range": 0.01, "force_range": (12.0, 14.0)})
    nominal = np.asarray(TaskContext().button_pos)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert 12.0 <= info["required_force"] <= 14.0
        assert np.abs(np.asarray(env.context.button_pos) - nominal).max() <= 0.01


def test_segments_render_in_order_into_one_video(tmp_path):
    pytest.importorskip("moviepy")
    from kmpgym.wrappers import RecordVideo

    env = RecordVideo(
        gym.make(ENV_ID, render_mode="rgb_array_list"),
        str(tmp_path / "videos"),
        episode_trigger=lambda _e: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    done = False
    while not done:
        _, _, done, _, _ = env.step(np.zeros(7, np.float32))
    n_frames = len(env.recorded_frames)
    env.close()
    # 4 s at 30 fps: the approach before the first decision, then every segment once.
    assert n_frames == 120
    assert list((tmp_path / "videos").glob("*.mp4"))
