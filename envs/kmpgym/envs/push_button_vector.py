"""Native vector envs: ``gymnasium.make_vec(ID, num_envs=N,
vectorization_mode="vector_entry_point")`` for ``kmpgym/PushButtonViaSPD-v0`` (and its fragile
family) and ``kmpgym/PushButtonReplanSPD-v0``: N episodes stepped per call on parallel worker
threads with the GIL released, in one process."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from kmpgym.envs.checks import SingleCaller
from kmpgym.envs.push_button import PushButtonViaSPDEnv
from kmpgym.envs.push_button_replan import PushButtonReplanSPDEnv
from kmpgym.sim.scene import TaskContext
from kmpgym.task.prior import PushButtonPrior

F32 = NDArray[np.float32]
StepResult = tuple[F32, float, bool, bool, "dict[str, Any] | None", "dict[str, Any]"]
T = TypeVar("T")


class NativeThreadVectorEnv(VectorEnv[F32, F32, NDArray[Any]]):
    """``num_envs`` copies of one push-button env class, each with its own context,
    simulation and model, sharing one learned prior (predictions and the closed-loop env's
    own skill copies never change it).

    ``step`` runs every env's step on ``threads`` workers (default: one per env; the caller's
    thread is one of them, the others a thread pool): the KMP work and the native execution
    release the GIL, so the episodes run in parallel in one process. Rewards, ``info`` and
    seeding (``seed + i`` for env ``i``) are those of the single envs, batched as
    Gymnasium's vector API prescribes (``info[key]`` with the mask ``info["_" + key]``). A
    worker-per-env pipeline beat executing all episodes in one native batch call: the
    decode, KMP and reset of one env then overlap another's physics.

    ``autoreset_mode`` is ``SAME_STEP`` by default: where an episode ended, the returned
    observation is already the next episode's, the finished one's is in ``info["final_obs"]``
    and its info in ``info["final_info"]``. ``NEXT_STEP`` and ``DISABLED`` behave as in
    :class:`gymnasium.vector.SyncVectorEnv`, and so does ``reset(options={"reset_mask":
    mask})``: only the masked envs are reset.

    A step is all or nothing: what can be refused (a closed env, wrong-shaped or complex
    actions, an env never reset) is checked before any env steps; should a worker still
    raise, the step's results are lost for every env, the error names the env, and the
    vector env must be reset before it steps again. A second thread inside ``step``/``reset``
    gets a :class:`~kmpgym.ConcurrentUseError`.
    """

    def __init__(
        self,
        env_class: type[PushButtonViaSPDEnv] | type[PushButtonReplanSPDEnv],
        num_envs: int = 1,
        threads: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
        prior: PushButtonPrior | None = None,
        **env_kwargs: Any,
    ) -> None:
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if threads is not None and int(threads) < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.num_envs = int(num_envs)
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        first = env_class(prior=prior, **env_kwargs)
        shared = first.task.prior  # built once from the prior's own arguments
        self.envs: list[Any] = [first] + [
            env_class(prior=shared, **env_kwargs) for _ in range(self.num_envs - 1)
        ]
        self.metadata = {**first.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = first.render_mode
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._lost = np.zeros(self.num_envs, dtype=bool)  # a step of these raised midway
        self._closed = False
        self._single_caller = SingleCaller()
        obs_shape = (self.num_envs, *(first.observation_space.shape or ()))
        self._obs: F32 = np.zeros(obs_shape, dtype=np.float32)
        self._workers = min(threads or len(self.envs), self.num_envs)
        # The caller's thread steps one worker's share itself: it would only wait otherwise,
        # and a pool of n - 1 threads saves a hand-off per call.
        helpers = self._workers - 1
        self._pool = ThreadPoolExecutor(max_workers=helpers) if helpers else None

    def _check_open(self) -> None:
        if self._closed:
            raise gym.error.ClosedEnvironmentError("the vector env is closed: make a new one")

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[F32, dict[str, Any]]:
        with self._single_caller("reset"):
            return self._reset(seed, options)

    def _reset(
        self, seed: int | list[int | None] | None, options: dict[str, Any] | None
    ) -> tuple[F32, dict[str, Any]]:
        self._check_open()
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must have {self.num_envs} entries, got {len(seeds)}")
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        options = dict(options or {})
        mask = np.ones(self.num_envs, dtype=bool)
        if "reset_mask" in options:
            mask = np.asarray(options.pop("reset_mask"))
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(
                    f"reset_mask must be {self.num_envs} booleans with at least one True, "
                    f"got {mask!r}"
                )
        shared = options or None
        return self._reset_envs({int(i): (seeds[i], shared) for i in np.flatnonzero(mask)})

    def _reset_envs(
        self, resets: dict[int, tuple[int | None, dict[str, Any] | None]]
    ) -> tuple[F32, dict[str, Any]]:
        """Resets env ``i`` with ``(seed, options) = resets[i]``; the batched observations and
        infos, as ``reset`` returns them."""
        infos: dict[str, Any] = {}
        for i, (env_seed, env_options) in resets.items():
            self._obs[i], info = self.envs[i].reset(seed=env_seed, options=env_options)
            infos = self._add_info(infos, info, i)
            self._needs_reset[i] = self._lost[i] = False
        return self._obs.copy(), infos

    def reset_contexts(
        self,
        contexts: list[TaskContext],
        seed: int | None = None,
        seeds: list[int] | None = None,
    ) -> tuple[F32, dict[str, Any]]:
        """Resets env ``i`` to ``contexts[i]`` (the envs beyond the list to its first
        context): a batch of chosen contexts, as optimisers and evaluations need. Env ``i`` is
        seeded with ``seed + i``, or with ``seeds[i]`` (one per context: the same seed redraws
        the same perception of a context, i.e. the same episode)."""
        if not 1 <= len(contexts) <= self.num_envs:
            raise ValueError(f"give 1 to {self.num_envs} contexts, got {len(contexts)}")
        if seeds is not None and (seed is not None or len(seeds) != len(contexts)):
            raise ValueError("give either seed or one seed per context (seeds), not both")
        with self._single_caller("reset_contexts"):
            self._check_open()
            resets: dict[int, tuple[int | None, dict[str, Any] | None]] = {}
            for i in range(self.num_envs):
                j = i if i < len(contexts) else 0
                env_seed = seeds[j] if seeds is not None else None if seed is None else seed + i
                resets[i] = (env_seed, {"context": contexts[j]})
            return self._reset_envs(resets)

    def step(
        self, actions: F32
    ) -> tuple[F32, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        with self._single_caller("step"):
            results = self._step_results(actions)
            rewards, terminated, truncated = self._batch_results(results)
            infos: dict[str, Any] = {}
            for i, (_, _, _, _, final_info, info) in enumerate(results):
                if final_info is not None:
                    infos = self._add_info(infos, final_info, i)
                infos = self._add_info(infos, info, i)
            return self._obs.copy(), rewards, terminated, truncated, infos

    def step_each(
        self, actions: F32
    ) -> tuple[
        F32,
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        list[dict[str, Any]],
        list[dict[str, Any] | None],
    ]:
        """:meth:`step` with each env's own ``info`` dict instead of Gymnasium's batched one:
        ``(obs, rewards, terminated, truncated, infos, finals)``, ``infos[i]`` env ``i``'s
        info (after an autoreset the new episode's), ``finals[i]`` ``{"final_obs": ...,
        "final_info": ...}`` where its episode ended, else ``None``. The same step as
        :meth:`step`, without batching the infos into masked arrays that an SB3 adapter
        would only split again (Python work that runs while the other workers wait)."""
        with self._single_caller("step"):
            results = self._step_results(actions)
            rewards, terminated, truncated = self._batch_results(results)
            finals = [r[4] for r in results]
            return self._obs.copy(), rewards, terminated, truncated, [r[5] for r in results], finals

    def _batch_results(
        self, results: list[StepResult]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        """Rewards, terminations and truncations of a step's results; the observations into
        ``self._obs``."""
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        for i, (obs, reward, term, trunc, _, _) in enumerate(results):
            rewards[i], terminated[i], truncated[i] = reward, term, trunc
            self._obs[i] = obs
        self._needs_reset = terminated | truncated
        return rewards, terminated, truncated

    def _step_results(self, actions: F32) -> list[StepResult]:
        """Checks the actions and steps every env on the workers: the envs' results."""
        self._check_open()
        if np.iscomplexobj(actions):
            raise ValueError("actions must be real numbers, got a complex array")
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(
                f"actions must have shape {self.action_space.shape}, got {actions.shape}"
            )
        if self._lost.any():
            raise gym.error.ResetNeeded(
                f"the last step of env(s) {np.flatnonzero(self._lost).tolist()} raised: "
                "reset() them before stepping"
            )
        if self.autoreset_mode == AutoresetMode.DISABLED and self._needs_reset.any():
            raise RuntimeError("autoreset is disabled: reset the finished envs before stepping")
        reset_now = (
            self._needs_reset
            if self.autoreset_mode == AutoresetMode.NEXT_STEP
            else np.zeros(self.num_envs, dtype=bool)
        )

        never = [
            i
            for i, env in enumerate(self.envs)
            if not reset_now[i] and getattr(env, "needs_reset", False)
        ]
        if never:
            raise gym.error.ResetNeeded(f"env(s) {never} need reset() before step()")

        def work(i: int) -> StepResult | BaseException:
            try:
                return self._step_one(i, actions[i], bool(reset_now[i]))
            except Exception as e:  # re-raised below, once every worker is done
                return e

        results = self._each_env(work)
        failed = [(i, r) for i, r in enumerate(results) if isinstance(r, BaseException)]
        if failed:
            self._lost[:] = True
            i, error = failed[0]
            raise RuntimeError(
                f"env {i} raised {type(error).__name__} while stepping ({error}); this step's "
                "results are lost for every env: reset() the vector env"
            ) from error
        return [r for r in results if not isinstance(r, BaseException)]  # all of them

    def _each_env(self, work: Callable[[int], T]) -> list[T]:
        """``work(i)`` for every env, in the envs' order: worker ``w`` takes envs ``w, w +
        workers, ...``, worker 0 in the caller's thread, the others on the pool."""
        shares = [range(w, self.num_envs, self._workers) for w in range(self._workers)]

        def run(share: range) -> list[tuple[int, T]]:
            return [(i, work(i)) for i in share]

        pending = [self._pool.submit(run, share) for share in shares[1:]] if self._pool else []
        pairs = run(shares[0])
        for future in pending:
            pairs += future.result()
        return [r for _, r in sorted(pairs, key=lambda pair: pair[0])]

    def _step_one(self, i: int, action: F32, reset_only: bool) -> StepResult:
        """Worker for env ``i``: one step of the single env (its native work releases the
        GIL), then the reset that the autoreset mode asks for."""
        env = self.envs[i]
        if reset_only:
            obs, info = env.reset()
            return obs, 0.0, False, False, None, info
        obs, reward, term, trunc, info = env.step(action)
        if self.autoreset_mode != AutoresetMode.SAME_STEP or not (term or trunc):
            return obs, float(reward), term, trunc, None, info
        final = {"final_obs": obs, "final_info": info}
        obs, info = env.reset()
        return obs, float(reward), term, trunc, final, info

    def render(self) -> tuple[Any, ...] | None:
        self._check_open()
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        with self._single_caller("close"):  # not while another thread steps the envs
            self._close()

    def _close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        for env in self.envs:
            env.close()
        self._closed = True


class PushButtonViaSPDVectorEnv(NativeThreadVectorEnv):
    """The one-shot :class:`~kmpgym.envs.push_button.PushButtonViaSPDEnv`, ``num_envs`` at a
    time (every episode is one step)."""

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        super().__init__(PushButtonViaSPDEnv, num_envs, **kwargs)


class PushButtonReplanSPDVectorEnv(NativeThreadVectorEnv):
    """The closed-loop :class:`~kmpgym.envs.push_button_replan.PushButtonReplanSPDEnv`,
    ``num_envs`` at a time: one decision of every env per call (pin and via-point inserted
    into each env's own skill copy, the rest of its profile predicted, its segment executed
    and sensed, all on that env's worker thread)."""

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        super().__init__(PushButtonReplanSPDEnv, num_envs, **kwargs)


def make_vector_env(num_envs: int = 1, **kwargs: Any) -> PushButtonViaSPDVectorEnv:
    """The ``vector_entry_point`` of ``kmpgym/PushButtonViaSPD-v0``."""
    kwargs.pop("vectorization_mode", None)
    return PushButtonViaSPDVectorEnv(num_envs=num_envs, **kwargs)


def make_replan_vector_env(num_envs: int = 1, **kwargs: Any) -> PushButtonReplanSPDVectorEnv:
    """The ``vector_entry_point`` of ``kmpgym/PushButtonReplanSPD-v0``."""
    kwargs.pop("vectorization_mode", None)
    return PushButtonReplanSPDVectorEnv(num_envs=num_envs, **kwargs)
