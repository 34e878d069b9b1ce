"""OverlappedCrossQ: updates beside the env steps, reproducible, and SBX's CrossQ when off."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sbx")

import jax

from agents.common import REPLAN_ID
from agents.overlap import OverlappedCrossQ
from agents.vec_env import NativeVecEnv

HP = dict(
    learning_starts=40,
    batch_size=16,
    train_freq=2,
    gradient_steps=4,
    policy_delay=1,  # one compilation of the update
    buffer_size=1000,
    policy_kwargs={"net_arch": {"pi": [16], "qf": [16]}},
)


def trained(cls, decisions: int = 72, seed: int = 3, **kwargs) -> list[np.ndarray]:
    env = NativeVecEnv(REPLAN_ID, 2)
    try:
        model = cls("MlpPolicy", env, seed=seed, **HP, **kwargs)
        model.learn(decisions)
        leaves = jax.tree_util.tree_leaves(
            (model.policy.actor_state.params, model.policy.qf_state.params)
        )
        assert model._n_updates > 0
        return [np.asarray(x) for x in leaves]
    finally:
        env.close()


def test_overlapped_updates_are_reproducible_and_change_only_the_acting_lag():
    # Exact compares: the same seed and code on one machine in one process, whatever the
    # threads' timing (not across CPUs).
    a = trained(OverlappedCrossQ)
    b = trained(OverlappedCrossQ)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    sequential = trained(OverlappedCrossQ, overlap_updates=False)
    # The acting policy lags one iteration: after the first updates the runs part.
    assert not all(np.array_equal(x, y) for x, y in zip(a, sequential, strict=True))


def test_without_overlap_it_is_sbx_crossq():
    import sbx

    ours = trained(OverlappedCrossQ, overlap_updates=False)
    theirs = trained(sbx.CrossQ)
    assert all(np.array_equal(x, y) for x, y in zip(ours, theirs, strict=True))


def test_an_update_that_fails_raises_on_the_training_thread(monkeypatch):
    env = NativeVecEnv(REPLAN_ID, 2)
    try:
        model = OverlappedCrossQ("MlpPolicy", env, seed=0, **HP)

        def broken(*args, **kwargs):
            raise FloatingPointError("update diverged")

        monkeypatch.setattr(model, "_train", broken)
        with pytest.raises(FloatingPointError, match="diverged"):
            model.learn(72)
        assert model._pending is None
    finally:
        env.close()
