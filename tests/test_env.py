"""The Gymnasium environment: API checks, determinism, vectorisation, reward bookkeeping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import kmpgym
from kmpgym import spd
from kmpgym.envs.push_button import PushButtonViaSPDEnv

ENV_ID = "kmpgym/PushButtonViaSPD-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID)
    yield e
    e.close()


def test_registered_on_import():
    assert ENV_ID in kmpgym.ENV_IDS
    assert ENV_ID in gym.registry


def test_spaces(env):
    assert env.action_space.shape == (14,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert env.observation_space.shape == (4,) and env.observation_space.dtype == np.float32
    three = gym.make(ENV_ID, n_via=3)
    assert three.action_space.shape == (21,)


def test_gymnasium_and_sb3_checkers():
    e = PushButtonViaSPDEnv()
    gym_check_env(e, skip_render_check=True)
    sb3_check_env(e, warn=True)


def test_same_seed_and_action_give_identical_results(env):
    action = np.linspace(-0.8, 0.8, 14).astype(np.float32)
    out = []
    for _ in range(2):
        obs, _ = env.reset(seed=123)
        obs2, reward, terminated, truncated, info = env.step(action)
        out.append((obs, obs2, reward, terminated, truncated, info))
    a, b = out
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2] == b[2] and a[3] is True and b[4] is False
    assert a[5] == b[5]
    other, _ = env.reset(seed=124)
    assert not np.array_equal(other, a[0])


def test_reward_is_the_sum_of_its_terms_and_info_is_complete(env):
    env.reset(seed=5)
    _, reward, terminated, _, info = env.step(env.action_space.sample())
    terms = [k for k in info if k.startswith("reward_")]
    assert set(terms) == {"reward_success", "reward_progress", "reward_force", "reward_effort"}
    assert reward == pytest.approx(sum(info[k] for k in terms))
    for key in ("is_success", "pressed", "peak_force", "travel", "hold_time", "via_points"):
        assert key in info
    assert terminated and len(info["via_points"]) == 2
    for v in info["via_points"]:
        assert 0.3 <= v["phase"] <= 1.0
        assert spd.is_spd(np.array(v["stiffness"]))


def test_zero_tangent_reproduces_the_prior_and_actions_stay_in_the_safe_range():
    e = PushButtonViaSPDEnv()
    e.reset(seed=0)
    zero = e.via_points(np.zeros(14, np.float32))
    prior = e.task.prior.stiffness.predict(
        np.stack([e.task.prior.input_at(v.phase, e.task.desired_path) for v in zero])
    )
    for v, p in zip(zero, prior, strict=True):
        np.testing.assert_allclose(v.stiffness, p, rtol=1e-9)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.choice([-1.0, 1.0], size=14).astype(np.float32)
        for v in e.via_points(a):
            w = np.linalg.eigvalsh(v.stiffness)
            assert w.min() >= 20.0 and w.max() <= 1850.0


def test_weights_are_constructor_arguments():
    e = PushButtonViaSPDEnv(success_bonus=0.0, progress_weight=0.0, effort_weight=0.0)
    e.reset(seed=1)
    _, reward, _, _, info = e.step(np.zeros(14, np.float32))
    assert reward == pytest.approx(info["reward_force"])


def test_subprocess_and_async_vectorisation():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "module:id": the subprocess workers import kmpgym before making the env.
    venv = make_vec_env(f"kmpgym:{ENV_ID}", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        venv.reset()
        _, rewards, dones, infos = venv.step(np.zeros((2, 14), np.float32))
        assert dones.all() and len(infos) == 2 and np.all(np.isfinite(rewards))
    finally:
        venv.close()
    genv = gym.make_vec(f"kmpgym:{ENV_ID}", num_envs=2, vectorization_mode="async")
    try:
        genv.reset(seed=[1, 2])
        _, rewards, terminated, _, _ = genv.step(np.zeros((2, 14), np.float32))
        assert terminated.all() and rewards.shape == (2,)
    finally:
        genv.close()


def test_rgb_array_frames_and_video(tmp_path):
    pytest.importorskip("imageio")
    e = gym.make(ENV_ID, render_mode="rgb_array")
    e.reset(seed=0)
    e.step(np.zeros(14, np.float32))
    frame = e.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 1
    from kmpgym.render import save_episode_video

    path = save_episode_video(e, tmp_path / "episode.mp4")
    assert path.stat().st_size > 1000
    e.close()


def test_bad_arguments():
    with pytest.raises(ValueError):
        PushButtonViaSPDEnv(n_via=0)
    with pytest.raises(ValueError):
        PushButtonViaSPDEnv(render_mode="human-ish")


def test_the_fragile_uncertain_family():
    import gymnasium as gym
    import numpy as np
    from gymnasium.utils.env_checker import check_env as gym_check_env

    env = gym.make("kmpgym/PushButtonFragileViaSPD-v0")
    assert env.observation_space.shape == (3,)  # the spring is not observed
    gym_check_env(env.unwrapped, skip_render_check=True)
    obs_a, _ = env.reset(seed=3)
    obs_b, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs_a, obs_b)  # the perception noise is seeded
    u = env.unwrapped
    true = (np.asarray(u.context.button_pos) - np.array([0.5, 0.0, 0.2])) / 0.03
    assert 0 < np.abs(np.clip(true, -1, 1) - obs_a).max() < 1.5  # ~1 cm noise, in units of 3 cm
    assert u.task.force_limit == min(40.0, u.context.required_force + 8.0)
    _, _, _, _, info = env.step(np.zeros(14, np.float32))
    success = info["pressed"] and info["peak_force"] <= u.task.force_limit
    assert info["is_success"] == success
