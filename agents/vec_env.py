"""An SB3 ``VecEnv`` over kmpgym's native vector env (one process, parallel native threads).

``NativeVecEnv`` adapts :class:`kmpgym.envs.push_button_vector.PushButtonViaSPDVectorEnv`
(Gymnasium's vector API, ``SAME_STEP`` autoreset) to Stable-Baselines3's ``VecEnv``: after a
finished episode the returned observation is the next episode's, and the finished one's is
``info["terminal_observation"]``, exactly as ``DummyVecEnv``/``SubprocVecEnv`` report it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

import kmpgym  # noqa: F401  (registers the envs: NativeVecEnv works without a prior import)
from kmpgym.envs.push_button_vector import NativeThreadVectorEnv


def unbatch_info(infos: dict[str, Any], i: int) -> dict[str, Any]:
    """Env ``i``'s entries of a Gymnasium vector ``info`` dict (``key`` with mask ``_key``)."""
    out: dict[str, Any] = {}
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get(f"_{key}")
        if mask is not None and not mask[i]:
            continue
        if isinstance(value, dict):
            out[key] = unbatch_info(value, i)
        else:
            item = value[i]
            out[key] = item.item() if isinstance(item, np.generic) else item
    return out


def plain_info(info: dict[str, Any]) -> dict[str, Any]:
    """A copy of an env's ``info`` with NumPy scalars as Python ones (as
    :func:`unbatch_info` gives them)."""
    return {
        k: plain_info(v) if isinstance(v, dict) else v.item() if isinstance(v, np.generic) else v
        for k, v in info.items()
    }


def sb3_info(
    info: dict[str, Any], final: dict[str, Any] | None, time_limit: bool
) -> dict[str, Any]:
    """SB3's ``info`` of one env: where its episode ended (``final``), the finished
    episode's info with ``terminal_observation`` and ``TimeLimit.truncated``."""
    if final is None:
        return plain_info(info)
    out = plain_info(final["final_info"])
    out["terminal_observation"] = final["final_obs"]
    out["TimeLimit.truncated"] = time_limit
    return out


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a Gymnasium vector env with ``SAME_STEP`` autoreset.

    Parameters
    ----------
    env_id
        A registered id with a ``vector_entry_point`` (``kmpgym/PushButtonViaSPD-v0``).
    n_envs
        Number of parallel envs.
    env_kwargs
        Passed to every env.
    """

    def __init__(self, env_id: str, n_envs: int, env_kwargs: dict[str, Any] | None = None):
        self.venv = gym.make_vec(
            env_id,
            num_envs=n_envs,
            vectorization_mode="vector_entry_point",
            autoreset_mode=AutoresetMode.SAME_STEP,
            **(env_kwargs or {}),
        )
        super().__init__(n_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions: np.ndarray | None = None

    @property
    def envs(self) -> list[gym.Env]:  # type: ignore[type-arg]
        return list(self.venv.unwrapped.envs)  # type: ignore[attr-defined]

    def reset(self) -> VecEnvObs:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = next((o for o in self._options if o), None)
        # Gymnasium's vector envs take one seed per env; its type hint says int only.
        obs, infos = self.venv.reset(seed=seeds, options=options)  # type: ignore[arg-type]
        self.reset_infos = [unbatch_info(infos, i) for i in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None, "step_async first"
        if isinstance(self.venv, NativeThreadVectorEnv):  # each env's info as it gave it
            obs, rewards, terminated, truncated, each, finals = self.venv.step_each(self._actions)
            sb3_infos = []
            for i, final in enumerate(finals):
                time_limit = bool(truncated[i] and not terminated[i])
                sb3_infos.append(sb3_info(each[i], final, time_limit))
                if final is not None:
                    self.reset_infos[i] = plain_info(each[i])
            return obs, rewards.astype(np.float32), terminated | truncated, sb3_infos
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        out: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            if dones[i]:
                info = unbatch_info(infos["final_info"], i)
                info["terminal_observation"] = infos["final_obs"][i]
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                self.reset_infos[i] = unbatch_info(infos, i)
            else:
                info = unbatch_info(infos, i)
            out.append(info)
        return obs, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.envs[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        return [
            getattr(self.envs[i], method_name)(*method_args, **kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(
        self,
        wrapper_class: type[gym.Wrapper],  # type: ignore[type-arg]
        indices: VecEnvIndices = None,
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [env.render() for env in self.envs]  # type: ignore[misc]
