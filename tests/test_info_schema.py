"""Every env's info keeps one type per key in every step, so vector envs whose episodes are
out of phase batch it (an absent value is a masked entry, never ``None`` in place of a dict)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import kmpgym

CLOSED_LOOP_IDS = [i for i in kmpgym.ENV_IDS if "Replan" in i]
ONE_SHOT_IDS = [i for i in kmpgym.ENV_IDS if "Replan" not in i]


def kind(value: object) -> str:
    """A value's schema type: dicts by their keys' kinds, numbers by family."""
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{kind(v)}" for k, v in sorted(value.items())) + "}"
    if isinstance(value, (bool, np.bool_)):
        return "bool"
    if isinstance(value, (int, np.integer)):
        return "int"
    if isinstance(value, (float, np.floating)):
        return "float"
    if value is None or isinstance(value, str):
        return "str|None"  # failure reasons: an object entry either way
    return type(value).__name__


def schema_of(env_id: str, episodes: int = 4) -> dict[str, set[str]]:
    env = gym.make(env_id)
    seen: dict[str, set[str]] = {}
    rng = np.random.default_rng(0)
    for seed in range(episodes):
        _, info = env.reset(seed=seed)
        done = False
        while not done:
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            if seed == 1:
                action[:] = np.nan  # a failed decision reports the same schema
            _, _, term, trunc, info = env.step(action)
            for key, value in info.items():
                seen.setdefault(key, set()).add(kind(value))
            done = term or trunc
    env.close()
    return seen


@pytest.mark.parametrize("env_id", kmpgym.ENV_IDS)
def test_each_info_key_has_one_type(env_id: str) -> None:
    schema = schema_of(env_id)
    mixed = {k: v for k, v in schema.items() if len(v) > 1}
    assert not mixed, f"{env_id}: keys with several types: {mixed}"


@pytest.mark.parametrize("mode", ["SameStep", "NextStep", "Disabled"])
@pytest.mark.parametrize("env_id", CLOSED_LOOP_IDS)
def test_closed_loop_vector_env_out_of_phase(env_id: str, mode: str) -> None:
    """Env 0 restarts mid-episode (reset_mask) and env 1 fails a decision early: the envs
    are at different decisions from then on, through the hold and the episode's end."""
    venv = gym.make_vec(
        env_id, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode=mode
    )
    venv.reset(seed=5)
    width = venv.single_action_space.shape[0]
    n = venv.unwrapped.envs[0].n_decisions
    rng = np.random.default_rng(1)
    finished = 0
    for step in range(3 * n):
        if step == 3:
            venv.reset(seed=9, options={"reset_mask": np.array([True, False])})
        actions = rng.uniform(-1, 1, (2, width)).astype(np.float32)
        if step == 1:
            actions[1] = np.nan  # env 1's episode ends now
        _, rewards, term, trunc, info = venv.step(actions)
        assert np.isfinite(rewards).all()
        if "via_point" in info:
            assert isinstance(info["via_point"], dict)
            assert set(info["via_point"]) <= {"phase", "stiffness", "_phase", "_stiffness"}
        finished += int(term.sum())
        if mode == "Disabled" and (term | trunc).any():
            venv.reset(options={"reset_mask": term | trunc})
    assert finished >= 3
    venv.close()


def test_sb3_adapter_out_of_phase() -> None:
    from agents.vec_env import NativeVecEnv

    env = NativeVecEnv("kmpgym/PushButtonReplanSPD-v0", 2)
    env.seed(3)
    env.reset()
    rng = np.random.default_rng(2)
    dones = 0
    for step in range(30):
        actions = rng.uniform(-1, 1, (2, 7)).astype(np.float32)
        if step == 2:
            actions[0] = np.nan
        _, rewards, done, infos = env.step(actions)
        assert np.isfinite(rewards).all()
        for info in infos:
            assert all(isinstance(k, str) for k in info)
            if "via_point" in info:
                assert set(info["via_point"]) == {"phase", "stiffness"}
        dones += int(done.sum())
    assert dones >= 4
    env.close()
