"""Bad calls of the envs and their vector envs: threads, wrong or non-finite actions, reset
options, out-of-range constructor arguments, pickling; each a typed error or a failed
decision, never a crash (cases that could hang run in a fresh interpreter)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from isolated import expect_line, run_isolated, run_python

import kmpgym
from kmpgym.sim.scene import TaskContext


@pytest.mark.parametrize("env_id", ["kmpgym/PushButtonViaSPD-v0", "kmpgym/PushButtonReplanSPD-v0"])
def test_an_env_stepped_from_four_threads_refuses_the_extra_callers(env_id: str) -> None:
    out = run_isolated(
        f"""
        import threading, gymnasium as gym
        env = gym.make({env_id!r}).unwrapped
        env.reset(seed=0)
        errors, others = [], []
        def work():
            for _ in range(6):
                try:
                    _, _, term, trunc, _ = env.step(env.action_space.sample())
                    if term or trunc:
                        env.reset()
                except kmpgym.ConcurrentUseError:
                    errors.append(1)
                except Exception as e:  # the episode-ended ResetNeeded of a lost race
                    others.append(type(e).__name__)
        threads = [threading.Thread(target=work) for _ in range(4)]
        [t.start() for t in threads]; [t.join() for t in threads]
        print("survived", len(errors) > 0, set(others) <= {{"ResetNeeded"}})
        """,
        timeout=300,
    )
    expect_line(out, "survived True True")


def test_a_vector_env_stepped_from_three_threads_survives() -> None:
    out = run_isolated(
        """
        import threading, gymnasium as gym
        venv = gym.make_vec("kmpgym/PushButtonViaSPD-v0", num_envs=2,
                            vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        refused = []
        def work():
            for _ in range(4):
                try:
                    venv.step(venv.action_space.sample())
                except kmpgym.ConcurrentUseError:
                    refused.append(1)
        threads = [threading.Thread(target=work) for _ in range(3)]
        [t.start() for t in threads]; [t.join() for t in threads]
        print("survived", len(refused) > 0)
        """,
        timeout=300,
    )
    expect_line(out, "survived True")


def test_replan_overflow_in_box_is_a_failed_decision_not_an_escape() -> None:
    env = gym.make(
        "kmpgym/PushButtonReplanSPD-v0", action={"max_log_ratio": 1e6, "tangent_scale": 1e6}
    )
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.ones(7, np.float32))
    assert terminated and info["failure"].startswith("replan:") and np.isfinite(reward)


def test_one_shot_unbuildable_profile_is_a_failed_attempt() -> None:
    env = gym.make("kmpgym/PushButtonViaSPD-v0", action={"via_covariance": 1e-300})
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert terminated and info["failure"] is not None and np.isfinite(reward)
    assert not info["is_success"]


@pytest.mark.parametrize("env_id", ["kmpgym/PushButtonViaSPD-v0", "kmpgym/PushButtonReplanSPD-v0"])
def test_wrong_size_and_complex_actions_raise_nan_actions_fail(env_id: str) -> None:
    env = gym.make(env_id, disable_env_checker=True)
    env.reset(seed=0)
    shape = env.action_space.shape
    with pytest.raises(kmpgym.ShapeError):
        env.step(np.zeros(shape[0] + 3, np.float32))
    with pytest.raises(kmpgym.InvalidParameterError, match="complex"):
        env.step(np.zeros(shape, complex))
    _, _, terminated, _, info = env.step(np.full(shape, np.nan, np.float32))
    assert terminated and info["failure"].startswith("action:")


CLOSED_LOOP_IDS = sorted(i for i in gym.registry if i.startswith("kmpgym/") and "Replan" in i)


@pytest.mark.parametrize("env_id", CLOSED_LOOP_IDS)
@pytest.mark.parametrize("decisions_before", [0, 3])
def test_refused_action_ends_every_closed_loop_episode_cleanly(
    env_id: str, decisions_before: int
) -> None:
    """A NaN action at any decision ends the episode as a failure with a finite observation
    (the ids that observe the last segment's samples raised IndexError: the segment never
    ran)."""
    env = gym.make(env_id, disable_env_checker=True)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    for _ in range(decisions_before):
        env.step(zero)
    obs, reward, terminated, _, info = env.step(np.full_like(zero, np.nan))
    assert terminated and info["failure"].startswith("action:") and not info["is_success"]
    assert np.isfinite(obs).all() and np.isfinite(reward)


@pytest.mark.parametrize("env_id", ["kmpgym/PushButtonViaSPD-v0", "kmpgym/PushButtonReplanSPD-v0"])
def test_reset_options_are_checked(env_id: str) -> None:
    env = gym.make(env_id, disable_env_checker=True)
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(options="context")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="accepted: context"):
        env.reset(options={"contxt": TaskContext()})
    env.reset(options={"context": TaskContext()})


@pytest.mark.parametrize(
    "kwargs",
    [
        {"decision_period": 1e-9},
        {"decision_period": 10.0},
        {"offset_range": (0.25, float("inf"))},
        {"offset_range": (0.0, 0.5)},
        {"first_decision": 3.999},
        {"first_decision": 1e-5},
        {"first_decision": float("nan")},
        {"progress_weight": float("nan")},
        {"success_bonus": float("inf")},
        {"effort_weight": -1.0},
        {"action": {"stiffness_range": (1e307, 1.7e308)}},
        {"family": {"safety_force_limit": float("nan")}},
    ],
)
def test_replan_constructor_refuses_out_of_range_floats(kwargs: dict) -> None:
    name, value = next(iter(kwargs.items()))
    if isinstance(value, dict):  # a field of the family or the action: named itself
        name = next(iter(value))
    with pytest.raises(ValueError, match=name):
        gym.make("kmpgym/PushButtonReplanSPD-v0", **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"force_penalty_weight": float("nan")},
        {"action": {"stiffness_range": (1e307, 1.7e308)}},
        {"n_via": 0},
        {"n_via": 2.5},
        {"family": {"position_range": (0.1,)}},
        {"family": {"force_range": 3.0}},
        {"prior": object()},
    ],
)
def test_one_shot_constructor_refuses_out_of_range_values(kwargs: dict) -> None:
    name, value = next(iter(kwargs.items()))
    if isinstance(value, dict):  # a field of the family or the action: named itself
        name = next(iter(value))
    with pytest.raises(ValueError, match=name):
        gym.make("kmpgym/PushButtonViaSPD-v0", **kwargs)


def test_vector_env_step_is_all_or_nothing() -> None:
    venv = gym.make_vec(
        "kmpgym/PushButtonReplanSPD-v0", num_envs=2, vectorization_mode="vector_entry_point"
    )
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 7), np.float32))  # never reset: refused before any env steps
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="complex"):
        venv.step(np.zeros((2, 7), complex))
    env0 = venv.unwrapped.envs[0]  # type: ignore[attr-defined]
    before = env0.time
    bad = np.zeros((2, 7), np.float32)
    original = venv.unwrapped.envs[1].step  # type: ignore[attr-defined]

    def explode(action: object) -> object:
        raise RuntimeError("boom")

    venv.unwrapped.envs[1].step = explode  # type: ignore[attr-defined]
    with pytest.raises(RuntimeError, match="env 1 raised RuntimeError"):
        venv.step(bad)
    venv.unwrapped.envs[1].step = original  # type: ignore[attr-defined]
    assert env0.time > before  # env 0 did step: its result is declared lost ...
    with pytest.raises(gym.error.ResetNeeded):  # ... and the vector env says so
        venv.step(bad)
    venv.reset(seed=1)
    venv.step(bad)
    venv.close()


def test_low_severity_edges_are_named() -> None:
    """Huge reward weights, axes perceived below the horizon, NativeVecEnv without a prior
    import of kmpgym, closing a vector env that another thread steps (#26, low)."""
    with pytest.raises(ValueError, match="success_bonus must be in"):
        gym.make("kmpgym/PushButtonViaSPD-v0", success_bonus=1e300)
    with pytest.raises(ValueError, match="horizon"):
        gym.make(
            "kmpgym/PushButtonTiltedViaSPD-v1",
            family={"base": "tilted", "tilt_range": (50.0, 60.0), "axis_noise": 30.0},
        )
    out = run_isolated(
        """
        import threading, time
        import gymnasium as gym
        venv = gym.make_vec("kmpgym/PushButtonReplanSPD-v0", num_envs=2,
                            vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        seen = []
        def work():
            for _ in range(40):
                try:
                    venv.step(venv.action_space.sample())
                except (kmpgym.ConcurrentUseError, gym.error.ClosedEnvironmentError) as e:
                    seen.append(type(e).__name__)
                except Exception as e:
                    seen.append("raw " + type(e).__name__)
        t = threading.Thread(target=work); t.start()
        for _ in range(200):
            try:
                venv.close(); break
            except kmpgym.ConcurrentUseError:
                seen.append("close refused"); time.sleep(0.005)
        t.join()
        print("clean", not any(s.startswith("raw") for s in seen))
        """,
        timeout=300,
    )
    expect_line(out, "clean True")
    bare = run_python(  # no `import kmpgym` before the adapter
        "-c",
        "from agents.vec_env import NativeVecEnv\n"
        "env = NativeVecEnv('kmpgym/PushButtonViaSPD-v0', 1); env.close(); print('made')",
    )
    expect_line(bare, "made")


def test_envs_refuse_pickling_and_deep_copies_with_what_to_do() -> None:
    import copy
    import pickle

    env = gym.make("kmpgym/PushButtonReplanSPD-v0").unwrapped
    with pytest.raises(TypeError, match="cannot be pickled or deep-copied"):
        pickle.dumps(env)
    with pytest.raises(TypeError, match=r"gym\.make\(env\.spec\.id"):
        copy.deepcopy(env)


def test_env_arguments_and_options_are_checked() -> None:
    import gymnasium as gym

    with pytest.raises(ValueError, match="tangent_scale"):
        gym.make("kmpgym/PushButtonViaSPD-v0", action={"tangent_scale": float("nan")})
    env = gym.make("kmpgym/PushButtonViaSPD-v0")
    with pytest.raises(kmpgym.InvalidContextError):
        env.reset(options={"context": "x"})
