"""OverlappedCrossQ and OverlappedSAC: updates beside the env steps, reproducible, and SBX's
CrossQ and SAC when off."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sbx")

import jax

from agents.common import REPLAN_ID
from agents.overlap import OverlappedCrossQ, OverlappedSAC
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


def test_sac_overlaps_reproducibly_and_is_sbx_sac_when_off():
    import sbx

    # A learning-rate schedule: the overlapped loop must set it on the committed states as
    # SBX does, so the sequential mode stays bitwise SBX's.
    schedule = {"learning_rate": lambda progress: 1e-3 * progress}
    a = trained(OverlappedSAC, **schedule)
    b = trained(OverlappedSAC, **schedule)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    ours = trained(OverlappedSAC, overlap_updates=False, **schedule)
    theirs = trained(sbx.SAC, **schedule)
    assert all(np.array_equal(x, y) for x, y in zip(ours, theirs, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, ours, strict=True))


def test_sac_updates_take_the_scheduled_learning_rate():
    env = NativeVecEnv(REPLAN_ID, 2)
    try:
        model = OverlappedSAC(
            "MlpPolicy", env, seed=0, learning_rate=lambda progress: 1e-3 * progress, **HP
        )
        model.learn(72)
        for state in (model.policy.actor_state, model.policy.qf_state):
            # The last update's: the schedule at the progress then (the end: 0), not 1e-3.
            rate = float(state.opt_state.hyperparams["learning_rate"])
            assert rate == pytest.approx(1e-3 * model._current_progress_remaining, abs=1e-12)
    finally:
        env.close()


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


def write_demos(path, obs_dim: int, act_dim: int) -> dict[str, np.ndarray]:
    """Two episodes (3 and 2 transitions) in agents.oracle_rollouts' format."""
    rng = np.random.default_rng(0)
    n = 5
    data = {
        "observations": rng.uniform(-1, 1, (n, obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
        "rewards": np.array([0.1, 0.2, 1.0, -0.5, 0.3], np.float32),
        "next_observations": rng.uniform(-1, 1, (n, obs_dim)).astype(np.float32),
        "terminated": np.array([False, False, True, False, True]),
        "episode": np.array([0, 0, 0, 1, 1]),
    }
    np.savez(path, **data)
    return data


def test_demo_transitions_are_the_n_step_returns_within_each_episode(tmp_path):
    from gymnasium import spaces

    from agents.overlap import demo_transitions

    data = write_demos(tmp_path / "d.npz", 3, 2)
    obs_space, act_space = spaces.Box(-1, 1, (3,)), spaces.Box(-1, 1, (2,))
    g = 0.9
    d = demo_transitions(str(tmp_path / "d.npz"), obs_space, act_space, 2, g)
    # t = 0: r0 + g r1, bootstrapped from next_obs[1] with g²; t = 2 and t = 4 end their
    # episodes (one step, terminal); t = 3: r3 + g r4, terminal at 4.
    np.testing.assert_allclose(d.rewards, [0.1 + g * 0.2, 0.2 + g * 1.0, 1.0, -0.5 + g * 0.3, 0.3])
    np.testing.assert_allclose(d.discounts, [g**2, g**2, g, g**2, g], rtol=1e-6)
    np.testing.assert_array_equal(d.dones, [0, 1, 1, 1, 1])
    np.testing.assert_array_equal(d.next_observations, data["next_observations"][[1, 2, 2, 4, 4]])
    one = demo_transitions(str(tmp_path / "d.npz"), obs_space, act_space, 1, g)
    np.testing.assert_allclose(one.rewards, data["rewards"])
    with pytest.raises(ValueError, match="record them on this env"):
        demo_transitions(str(tmp_path / "d.npz"), spaces.Box(-1, 1, (4,)), act_space, 1, g)


def test_demos_fill_their_share_of_every_batch_and_stay_reproducible(tmp_path):
    env = NativeVecEnv(REPLAN_ID, 2)
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    data = write_demos(tmp_path / "d.npz", obs_dim, act_dim)
    try:
        with pytest.raises(ValueError, match="keep overlap"):
            OverlappedCrossQ("MlpPolicy", env, overlap_updates=False, demos="x", **HP)
        with pytest.raises(ValueError, match="demo_fraction"):
            OverlappedCrossQ("MlpPolicy", env, demos="x", demo_fraction=1.0, **HP)
        model = OverlappedCrossQ(
            "MlpPolicy", env, seed=3, demos=str(tmp_path / "d.npz"), demo_fraction=0.25, **HP
        )
        model.learn(60)
        np.random.seed(5)  # noqa: NPY002 (the stream SB3's buffer samples from)
        batch = model._batch(4, 16)
        assert batch.observations.shape == (64, obs_dim) and batch.rewards.shape == (64,)
        demo_rows = {tuple(np.round(o, 6)) for o in data["observations"]}
        for step in range(4):  # 4 of each batch's 16 rows are demonstrations, at its end
            rows = batch.observations[16 * step : 16 * (step + 1)]
            from_demos = [tuple(np.round(o, 6)) in demo_rows for o in rows]
            assert from_demos == [False] * 12 + [True] * 4
        np.random.seed(5)  # noqa: NPY002 (the stream SB3's buffer samples from)
        again = model._batch(4, 16)
        assert all(np.array_equal(x, y) for x, y in zip(batch, again, strict=True))
    finally:
        env.close()


@pytest.mark.parametrize("name", ["CrossQ", "SAC"])
def test_the_fused_exploration_step_draws_sbxs_keys_and_actions(name: str) -> None:
    import sbx

    import agents.overlap as overlap

    env = NativeVecEnv(REPLAN_ID, 2)
    try:
        ours = getattr(overlap, f"Overlapped{name}")("MlpPolicy", env, seed=5, **HP)
        theirs = getattr(sbx, name)("MlpPolicy", env, seed=5, **HP)
        assert type(ours.policy) is getattr(overlap, f"{name}Policy")
        obs = env.reset()
        # Exact compares: both draw the same bits on one machine in one process (threefry is
        # integer arithmetic; the sample is the same compiled function in both).
        for _ in range(12):
            a, _ = ours.predict(obs)
            b, _ = theirs.predict(obs)
            np.testing.assert_array_equal(a, b)
            obs = obs + 0.01 * a[:, :1]  # other observations, same in both
        assert np.array_equal(np.asarray(ours.policy.key), np.asarray(theirs.policy.key))
        np.testing.assert_array_equal(
            ours.predict(obs, deterministic=True)[0], theirs.predict(obs, deterministic=True)[0]
        )
    finally:
        env.close()
