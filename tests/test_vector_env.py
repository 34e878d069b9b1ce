"""The native vector env (Gymnasium's vector API) and its SB3 ``VecEnv`` adapter."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

from kmpgym.envs.push_button_vector import PushButtonViaSPDVectorEnv

ENV_ID = "kmpgym/PushButtonViaSPD-v0"


def _actions(n: int, steps: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, (n, 14)).astype(np.float32) for _ in range(steps)]


@pytest.fixture(scope="module")
def venv() -> PushButtonViaSPDVectorEnv:
    env = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(env, PushButtonViaSPDVectorEnv)
    return env


def test_vector_env_equals_single_envs_with_the_same_seeds(venv) -> None:
    """Env i of the vector env seeded with s + i is the single env seeded with s + i."""
    obs, info = venv.reset(seed=10)
    assert obs.shape == (3, 4) and info["_required_force"].all()
    singles = [gym.make(ENV_ID) for _ in range(3)]
    single_obs = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(single_obs))  # same machine, same code
    for actions in _actions(3, 2):
        obs, rewards, terminated, truncated, info = venv.step(actions)
        assert terminated.all() and not truncated.any()
        for i, e in enumerate(singles):
            o, r, *_, inf = e.step(actions[i])
            assert rewards[i] == r  # same machine, same code: identical
            np.testing.assert_array_equal(info["final_obs"][i], o)
            assert info["final_info"]["is_success"][i] == inf["is_success"]
            assert info["final_info"]["peak_force"][i] == inf["peak_force"]
            np.testing.assert_array_equal(obs[i], e.reset()[0])  # SAME_STEP: the next episode


def test_next_step_autoreset_and_disabled_follow_gymnasium() -> None:
    env = gym.make_vec(
        ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="NextStep"
    )
    env.reset(seed=0)
    a = _actions(2, 1)[0]
    _, _, term1, _, info1 = env.step(a)
    assert term1.all() and "final_obs" not in info1
    _, r2, term2, _, _ = env.step(a)  # the reset step: no reward, not terminated
    assert (r2 == 0).all() and not term2.any()
    off = gym.make_vec(
        ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="Disabled"
    )
    off.reset(seed=0)
    off.step(a)
    with pytest.raises(RuntimeError, match="reset"):
        off.step(a)


def test_nan_and_extreme_actions_give_finite_worst_rewards(venv) -> None:
    venv.reset(seed=3)
    a = np.full((3, 14), np.nan, dtype=np.float32)
    a[1] = 1e6
    _, rewards, *_, info = venv.step(a)
    assert np.all(np.isfinite(rewards))
    final = info["final_info"]
    assert "action" in final["failure"][0] and not final["is_success"][0]
    assert rewards[0] == pytest.approx(-1.0 - 0.1 * 3000 / 1000)  # the documented worst
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 14), np.float32))


def test_sb3_adapter_matches_dummy_vec_env() -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.vec_env import NativeVecEnv

    native = NativeVecEnv(ENV_ID, 2)
    dummy = make_vec_env(f"kmpgym:{ENV_ID}", n_envs=2, vec_env_cls=DummyVecEnv)
    for env in (native, dummy):
        env.seed(7)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    for actions in _actions(2, 2, seed=1):
        on, rn, dn, infos_n = native.step(actions)
        od, rd, dd, infos_d = dummy.step(actions)
        np.testing.assert_array_equal(on, od)
        np.testing.assert_array_equal(rn, rd)
        np.testing.assert_array_equal(dn, dd)
        for a, b in zip(infos_n, infos_d, strict=True):
            np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
            assert a["is_success"] == b["is_success"] and a["peak_force"] == b["peak_force"]
    assert native.get_attr("n_via") == [2, 2]
    from kmpgym.sim.scene import TaskContext

    (obs,) = native.env_method("observe", TaskContext(), indices=[1])
    np.testing.assert_array_equal(obs, [0, 0, 0, -0.5])  # nominal: 12 N is (12 - 18) / 12
    native.close()
    dummy.close()


REPLAN_ID = "kmpgym/PushButtonReplanSPD-v0"


def test_closed_loop_vector_env_equals_single_envs_across_episodes() -> None:
    """Env i of the closed-loop vector env seeded with s + i is the single env seeded with
    s + i, decision after decision and across the SAME_STEP autoreset."""
    from kmpgym.envs.push_button_vector import PushButtonReplanSPDVectorEnv

    venv = gym.make_vec(REPLAN_ID, num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(venv, PushButtonReplanSPDVectorEnv)
    singles = [gym.make(REPLAN_ID) for _ in range(2)]
    obs, _ = venv.reset(seed=4)
    expected = np.stack([e.reset(seed=4 + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(obs, expected)  # same machine, same code
    rng = np.random.default_rng(0)
    n_decisions = venv.envs[0].n_decisions
    ended = 0
    for _ in range(n_decisions + 2):  # past the end of the first episodes
        actions = rng.uniform(-1, 1, (2, 7)).astype(np.float32)
        obs, rewards, terminated, truncated, info = venv.step(actions)
        assert not truncated.any()
        for i, e in enumerate(singles):
            o, r, term, _, inf = e.step(actions[i])
            assert rewards[i] == r and terminated[i] == term  # same machine: identical
            if term:
                ended += 1
                np.testing.assert_array_equal(info["final_obs"][i], o)
                assert info["final_info"]["is_success"][i] == inf["is_success"]
                assert info["_final_info"][i]
                o, _ = e.reset()
            else:
                assert not info.get("_final_obs", np.zeros(2, bool))[i]
            np.testing.assert_array_equal(obs[i], o)
    assert ended == 2
    venv.close()
    with pytest.raises(gym.error.ClosedEnvironmentError):
        venv.step(np.zeros((2, 7), np.float32))


def test_reset_mask_resets_only_the_masked_envs() -> None:
    venv = gym.make_vec(REPLAN_ID, num_envs=2, vectorization_mode="vector_entry_point")
    first, _ = venv.reset(seed=1)
    venv.step(np.zeros((2, 7), np.float32))
    stepped = venv.step(np.zeros((2, 7), np.float32))[0]
    obs, info = venv.reset(seed=1, options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(obs[0], first[0])  # env 0 reset with the same seed
    np.testing.assert_array_equal(obs[1], stepped[1])  # env 1 untouched
    assert info["_required_force"].tolist() == [True, False]
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([False, False])})
    venv.close()


def test_closed_loop_sb3_adapter_reports_terminal_observations() -> None:
    from agents.vec_env import NativeVecEnv

    env = NativeVecEnv(REPLAN_ID, 2)
    env.seed(3)
    env.reset()
    n_decisions = env.envs[0].n_decisions
    dones_seen = 0
    for _ in range(n_decisions):
        _, rewards, dones, infos = env.step(np.zeros((2, 7), np.float32))
        assert np.all(np.isfinite(rewards))
        for done, info in zip(dones, infos, strict=True):
            if done:
                dones_seen += 1
                assert info["terminal_observation"].shape == (19,)
                assert "is_success" in info and not info["TimeLimit.truncated"]
    assert dones_seen == 2
    env.close()


def test_async_vector_env_does_not_hang_after_the_core_used_its_thread_pool() -> None:
    """Forked workers must not wait on the parent's rayon threads (no env variable needed)."""
    code = textwrap.dedent(
        """
        import gymnasium as gym
        import kmpgym
        from kmpgym.task import PushButtonTask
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


@pytest.mark.parametrize("env_id", [ENV_ID, REPLAN_ID, "kmpgym/PushButtonTiltedReplanSPD-v5"])
def test_sb3_adapter_infos_equal_the_unbatched_gymnasium_infos(env_id: str) -> None:
    """The adapter takes each env's own info (``step_each``); key for key, value and type
    they are what splitting Gymnasium's batched infos gives, also out of phase (a NaN
    action ends one env's episode early)."""
    from agents.vec_env import NativeVecEnv, sb3_info, unbatch_info

    native = NativeVecEnv(env_id, 2)
    batched = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    native.seed(5)
    native.reset()
    batched.reset(seed=5)
    rng = np.random.default_rng(1)
    compared = 0
    for t in range(26):
        actions = rng.uniform(-1, 1, (2, *native.action_space.shape)).astype(np.float32)
        if t == 3:
            actions[0] = np.nan
        obs, rewards, dones, infos = native.step(actions)
        obs_b, rewards_b, term, trunc, info_b = batched.step(actions)
        np.testing.assert_array_equal(obs, obs_b)
        np.testing.assert_array_equal(rewards, rewards_b.astype(np.float32))
        np.testing.assert_array_equal(dones, term | trunc)
        for i, info in enumerate(infos):
            if dones[i]:
                final = {
                    "final_obs": info_b["final_obs"][i],
                    "final_info": unbatch_info(info_b["final_info"], i),
                }
                expected = sb3_info({}, final, bool(trunc[i] and not term[i]))
                assert native.reset_infos[i] == unbatch_info(
                    {k: v for k, v in info_b.items() if "final" not in k}, i
                )
            else:
                expected = unbatch_info(info_b, i)
            assert info.keys() == expected.keys()
            for key, value in info.items():
                if isinstance(value, np.ndarray):
                    np.testing.assert_array_equal(value, expected[key])
                else:  # NaN only where the refused action left one
                    same = value == expected[key] or (value != value and expected[key] != value)
                    assert same and type(value) is type(expected[key]), key
                compared += 1
    assert compared > 500
    native.close()
    batched.close()
