"""SBX's CrossQ and SAC with their gradient updates beside the env steps: training's wall time
approaches max(env, learner) instead of their sum.

SB3's off-policy loop alternates ``collect_rollouts`` (the envs step, ``train_freq`` calls)
and ``train`` (``gradient_steps`` updates), so on a 2-core machine one core idles while the
other steps the envs or runs the update. :class:`OverlappedCrossQ` and :class:`OverlappedSAC`
change one thing: ``train``
samples its batch from the replay buffer at once (on the caller's thread, so the buffer's
random stream stays in order) and then runs the compiled update on a worker thread; the
updated parameters are committed when the *next* ``collect_rollouts`` returns. While the update
runs, the envs (native, GIL released) and the policy's forward passes (JAX runs independent
computations at the same time) go on with the parameters committed before.

What this changes in the algorithm: the data each update sees are exactly SB3's (everything
collected before it); the policy that acts in iteration ``i + 1`` is the one before update
``i`` (one iteration, i.e. ``train_freq`` calls and ``gradient_steps`` updates, staler than in
SB3). Actor-learner lags of this kind are what distributed off-policy learners run with (e.g.
Ape-X, Horgan et al., ICLR 2018; IMPALA's actors, Espeholt et al., ICML 2018); here the lag is
one iteration. The results stay exactly reproducible for a seed on one machine: the update is a
pure function of inputs fixed before the worker starts, and the commit happens at a fixed
point of the loop, whatever the threads' timing. ``overlap_updates=False`` gives SBX's CrossQ
or SAC unchanged (the sequential mode).

A checkpoint saved by a callback inside ``collect_rollouts`` holds the parameters committed
so far; the update then in flight is not in it (a resumed run goes on from the saved state,
one iteration of updates short).
"""

from __future__ import annotations

import threading
from functools import partial
from typing import TYPE_CHECKING, Any, ClassVar

import jax
import numpy as np
import sbx
import sbx.crossq.policies
import sbx.sac.policies
from sbx.common.type_aliases import ReplayBufferSamplesNp

# The mixin reads the SBX algorithm's attributes (replay buffer, policy states, logger): typed
# as the algorithm it is mixed into.
_Algorithm: Any = object
if TYPE_CHECKING:
    _Algorithm = Any


class OverlappedUpdates(_Algorithm):
    """The overlap for an SBX off-policy algorithm (mixed in before it): its ``train``
    samples at once and runs the compiled ``_train`` on a worker thread (see the module
    doc). Takes the algorithm's arguments, ``overlap_updates`` (default ``True``; ``False``:
    the algorithm's sequential loop) and ``demos``/``demo_fraction`` (RLPD-style batches).
    :meth:`_update_inputs` gives the arguments CrossQ's ``_train`` takes; SAC adds ``tau``."""

    def __init__(
        self,
        *args: Any,
        overlap_updates: bool = True,
        demos: str | None = None,
        demo_fraction: float = 0.5,
        **kwargs: Any,
    ) -> None:
        self.overlap_updates = bool(overlap_updates)
        self._pending: threading.Thread | None = None
        self._pending_result: dict[str, Any] = {}
        self._pending_steps = 0
        if demos is not None and not overlap_updates:
            raise ValueError("demos are mixed into the overlapped updates' batches: keep overlap")
        if not 0.0 < demo_fraction < 1.0:
            raise ValueError(f"demo_fraction must be in (0, 1), got {demo_fraction!r}")
        self.demos = None if demos is None else str(demos)
        self.demo_fraction = float(demo_fraction)
        self._demo: ReplayBufferSamplesNp | None = None
        super().__init__(*args, **kwargs)
        if self.demos is not None:
            self._load_demos()

    def _excluded_save_params(self) -> list[str]:
        # The demonstrations stay in their file (``demos`` names it): loaded again on resume.
        return [
            *super()._excluded_save_params(),
            "_pending",
            "_pending_result",
            "_pending_steps",
            "_demo",
        ]

    def _load_demos(self) -> ReplayBufferSamplesNp:
        """The demonstrations (``agents.oracle_rollouts``) as n-step transitions, with the
        replay buffer's n and γ (what SB3's n-step buffer computes at sampling)."""
        if self._demo is not None:
            return self._demo
        assert self.demos is not None
        self._demo = demo_transitions(
            self.demos,
            self.observation_space,
            self.action_space,
            int(getattr(self, "n_steps", 1)),
            float(self.gamma),
        )
        return self._demo

    def _batch(self, gradient_steps: int, batch_size: int) -> ReplayBufferSamplesNp:
        """``gradient_steps`` batches at once, as numpy arrays (as SBX's ``train`` samples);
        with ``demos``, each batch takes ``demo_fraction`` of its rows from them (RLPD's
        symmetric sampling, Ball et al., ICML 2023), the rest from the replay buffer."""
        if self.demos is None:
            return self._replay_batch(batch_size * gradient_steps)
        demo = self._load_demos()
        n_demo = max(1, round(self.demo_fraction * batch_size))
        online = self._replay_batch((batch_size - n_demo) * gradient_steps)
        # SB3's buffer samples from NumPy's global stream; drawing right after it keeps the
        # demo rows as reproducible (and as restored on resume) as the buffer's own.
        rows = np.random.randint(0, len(demo.rewards), size=n_demo * gradient_steps)  # noqa: NPY002
        parts = []
        for field in ReplayBufferSamplesNp._fields:
            a = getattr(online, field).reshape(gradient_steps, batch_size - n_demo, -1)
            b = getattr(demo, field)[rows].reshape(gradient_steps, n_demo, -1)
            whole = np.concatenate([a, b], axis=1).reshape(gradient_steps * batch_size, -1)
            parts.append(whole[:, 0] if getattr(online, field).ndim == 1 else whole)
        return ReplayBufferSamplesNp(*parts)

    def _replay_batch(self, size: int) -> ReplayBufferSamplesNp:
        assert self.replay_buffer is not None
        data = self.replay_buffer.sample(size, env=self._vec_normalize_env)
        if isinstance(data.observations, dict):
            keys = list(self.observation_space.keys())  # type: ignore[attr-defined]
            obs = np.concatenate([data.observations[k].numpy() for k in keys], axis=1)
            next_obs = np.concatenate([data.next_observations[k].numpy() for k in keys], axis=1)
        else:
            obs, next_obs = data.observations.numpy(), data.next_observations.numpy()
        if data.discounts is None:
            discounts = np.full((size,), self.gamma, dtype=np.float32)
        else:  # n-step returns
            discounts = data.discounts.numpy().flatten()
        return ReplayBufferSamplesNp(
            obs,
            data.actions.numpy(),
            next_obs,
            data.dones.numpy().flatten(),
            data.rewards.numpy().flatten(),
            discounts,
        )

    def _update_inputs(self, gradient_steps: int, data: ReplayBufferSamplesNp) -> tuple[Any, ...]:
        """The arguments of the algorithm's compiled ``_train``, from the committed state:
        those CrossQ's and SAC's share (SAC's ``tau`` goes before them)."""
        self._maybe_reset_params()
        return (
            self.target_entropy,
            gradient_steps,
            data,
            self.policy_delay,
            (self._n_updates + 1) % self.policy_delay,
            self.policy.qf_state,
            self.policy.actor_state,
            self.ent_coef_state,
            self.key,
        )

    def train(self, gradient_steps: int, batch_size: int) -> None:
        if not self.overlap_updates:
            super().train(gradient_steps, batch_size)
            return
        self._commit()  # at most one update in flight
        data = self._batch(gradient_steps, batch_size)
        inputs = self._update_inputs(gradient_steps, data)
        result = self._pending_result
        result.clear()

        def update() -> None:
            try:
                out = self._train(*inputs)
                jax.block_until_ready(out)
                result["out"] = out
            except BaseException as e:  # re-raised on the training thread at the commit
                result["error"] = e

        self._pending = threading.Thread(target=update, name="crossq-update", daemon=True)
        self._pending.start()
        self._pending_steps = gradient_steps

    def _commit(self) -> None:
        """Waits for the update in flight, if any, and takes its parameters."""
        if self._pending is None:
            return
        self._pending.join()
        self._pending = None
        if "error" in self._pending_result:
            raise self._pending_result.pop("error")
        (
            self.policy.qf_state,
            self.policy.actor_state,
            self.ent_coef_state,
            self.key,
            (actor_loss, qf_loss, ent_coef_loss, ent_coef),
        ) = self._pending_result.pop("out")
        self._n_updates += self._pending_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/actor_loss", actor_loss.item())
        self.logger.record("train/critic_loss", qf_loss.item())
        self.logger.record("train/ent_coef_loss", ent_coef_loss.item())
        self.logger.record("train/ent_coef", ent_coef.item())

    def collect_rollouts(self, *args: Any, **kwargs: Any) -> Any:
        rollout = super().collect_rollouts(*args, **kwargs)
        self._commit()
        return rollout

    def learn(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().learn(*args, **kwargs)
        finally:
            self._commit()


@partial(jax.jit, static_argnums=0)
def _split_and_sample(sample_action: Any, actor_state: Any, observations: Any, key: Any) -> Any:
    """SBX's exploration step in one compiled call: ``key, noise_key = split(key)`` (its
    ``reset_noise``) and the policy's ``sample_action`` with ``noise_key``."""
    key, noise_key = jax.random.split(key, 2)
    return key, noise_key, sample_action(actor_state, observations, noise_key)


def fused_exploration(policy: Any, observation: np.ndarray, deterministic: bool) -> Any:
    """An SBX policy's ``_predict`` with its stochastic action's key split and sample in one
    compiled call: SBX splits the noise key op by op outside its compiled ``sample_action``
    (~0.2 ms a call of the envs, a third of the action's cost on the AMD EPYC VM). The keys
    and actions are bitwise SBX's (threefry is integer arithmetic; tested through the
    sequential mode's equality with SBX)."""
    if deterministic or policy.use_sde:
        return None
    policy.key, policy.noise_key, action = _split_and_sample(
        type(policy).sample_action, policy.actor_state, observation, policy.key
    )
    return action


class CrossQPolicy(sbx.crossq.policies.CrossQPolicy):
    """SBX's CrossQ policy with the fused exploration step (:func:`fused_exploration`)."""

    def _predict(self, observation: np.ndarray, deterministic: bool = False) -> np.ndarray:  # type: ignore[override]
        action = fused_exploration(self, observation, deterministic)
        return super()._predict(observation, deterministic) if action is None else action


class SACPolicy(sbx.sac.policies.SACPolicy):
    """SBX's SAC policy with the fused exploration step (:func:`fused_exploration`)."""

    def _predict(self, observation: np.ndarray, deterministic: bool = False) -> np.ndarray:  # type: ignore[override]
        action = fused_exploration(self, observation, deterministic)
        return super()._predict(observation, deterministic) if action is None else action


class OverlappedCrossQ(OverlappedUpdates, sbx.CrossQ):
    """:class:`sbx.CrossQ` whose updates run beside the next iteration's env steps (see the
    module doc); ``overlap_updates=False``: SBX's sequential CrossQ. ``"MlpPolicy"`` is
    :class:`CrossQPolicy` (the fused exploration step)."""

    policy_aliases: ClassVar[dict[str, type[Any]]] = {
        **sbx.CrossQ.policy_aliases,
        "MlpPolicy": CrossQPolicy,
        "MultiInputPolicy": CrossQPolicy,
    }


class OverlappedSAC(OverlappedUpdates, sbx.SAC):
    """:class:`sbx.SAC` whose updates run beside the next iteration's env steps (see the
    module doc); ``overlap_updates=False``: SBX's sequential SAC. The learning rates are
    set on the committed optimiser states before each update starts, as SBX sets them.
    ``"MlpPolicy"`` is :class:`SACPolicy` (the fused exploration step)."""

    policy_aliases: ClassVar[dict[str, type[Any]]] = {
        **sbx.SAC.policy_aliases,
        "MlpPolicy": SACPolicy,
        "MultiInputPolicy": SACPolicy,
    }

    def _update_inputs(self, gradient_steps: int, data: ReplayBufferSamplesNp) -> tuple[Any, ...]:
        self._update_learning_rate(
            self.policy.actor_state.opt_state,
            learning_rate=self.lr_schedule(self._current_progress_remaining),
            name="learning_rate_actor",
        )
        self._update_learning_rate(
            self.policy.qf_state.opt_state,
            learning_rate=self.initial_qf_learning_rate
            or self.lr_schedule(self._current_progress_remaining),
            name="learning_rate_critic",
        )
        return (self.tau, *super()._update_inputs(gradient_steps, data))


def demo_transitions(
    path: str, observation_space: Any, action_space: Any, n_steps: int, gamma: float
) -> ReplayBufferSamplesNp:
    """The transitions of an ``agents.oracle_rollouts`` file as n-step samples: the return of
    up to ``n_steps`` rewards within the episode, the observation and termination where they
    end, the discount γ^m of the m steps taken. A file whose spaces differ is refused."""
    with np.load(path) as f:
        obs = np.asarray(f["observations"], np.float32)
        actions = np.asarray(f["actions"], np.float32)
        rewards = np.asarray(f["rewards"], np.float32)
        next_obs = np.asarray(f["next_observations"], np.float32)
        terminated = np.asarray(f["terminated"], bool)
        episode = np.asarray(f["episode"])
    if obs.shape[1:] != observation_space.shape or actions.shape[1:] != action_space.shape:
        raise ValueError(
            f"{path}: demonstrations of observations {obs.shape[1:]} and actions "
            f"{actions.shape[1:]}, the env has {observation_space.shape} and "
            f"{action_space.shape}: record them on this env (agents.oracle_rollouts)"
        )
    n = len(rewards)
    returns = np.zeros(n, np.float32)
    last = np.arange(n)
    steps = np.zeros(n, np.int64)
    for t in range(n):
        g, m = 0.0, 0
        while m < n_steps and t + m < n and episode[t + m] == episode[t]:
            g += gamma**m * float(rewards[t + m])
            m += 1
            if terminated[t + m - 1]:
                break
        returns[t], last[t], steps[t] = g, t + m - 1, m
    return ReplayBufferSamplesNp(
        obs,
        actions,
        next_obs[last],
        terminated[last].astype(np.float32),
        returns,
        (gamma**steps).astype(np.float32),
    )
