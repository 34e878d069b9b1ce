"""agents.distill: the told teacher, DAgger's rounds, resume, and the report."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import kmpgym  # noqa: F401
from agents.common import EVAL_SEED, evaluation_contexts

V4 = "kmpgym/PushButtonTiltedReplanSPD-v4"


def test_the_teacher_acts_as_the_told_controller_through_the_action_box():
    """Acting its own labels, the teacher's shadow controller and the env's sensed one read
    the same segments; its target is the told controller's, its action that target's
    residual about the env's base (clipped)."""
    from agents.distill import ToldTeacher, student_env_kwargs
    from agents.feedback_rule import action_towards

    env = gym.make(V4, **student_env_kwargs(V4, {}))
    ctx = evaluation_contexts(1, EVAL_SEED, env.unwrapped.contexts)[0]
    env.reset(seed=EVAL_SEED, options={"context": ctx})
    teacher = ToldTeacher(env)
    teacher.begin(env)
    done = False
    while not done:
        label = teacher.label(env)
        press = teacher.press
        assert press.told_spring == ctx.spring_stiffness
        np.testing.assert_allclose(press.direction, ctx.axis)
        target = press.target(np.asarray(env.unwrapped.perception.axis))
        np.testing.assert_array_equal(label, action_towards(env.unwrapped, target))
        assert np.all(np.abs(label) <= 1.0)
        _, _, terminated, truncated, _ = env.step(label)
        done = terminated or truncated
    if press.spring is not None:  # once sensed, the shadow's spring is the true one
        assert press.spring == ctx.spring_stiffness
    env.close()
    v2 = gym.make("kmpgym/PushButtonTiltedReplanSPD-v2")
    with pytest.raises(ValueError, match="anchored"):
        ToldTeacher(v2)
    v2.close()


def test_dagger_rounds_resume_to_the_same_student_and_report(tmp_path):
    from agents.distill import main

    pytest.importorskip("torch")
    args = ["--episodes", "3", "--contexts", "2", "--seeds", "0"]
    main([*args, "--rounds", "1", "--out", str(tmp_path / "resumed")])
    first = (tmp_path / "resumed" / "seed_0" / "round_0.json").read_text()
    main([*args, "--rounds", "2", "--out", str(tmp_path / "resumed")])  # round 0 is kept
    assert (tmp_path / "resumed" / "seed_0" / "round_0.json").read_text() == first
    main([*args, "--rounds", "2", "--out", str(tmp_path / "fresh")])
    resumed = json.loads((tmp_path / "resumed" / "distill.json").read_text())
    fresh = json.loads((tmp_path / "fresh" / "distill.json").read_text())
    for report in (resumed, fresh):
        assert report["env_kwargs"]["action"]["observe_anchor"] is True
        assert report["history"] == 3  # the default
        (seed,) = report["seeds"]
        assert [r["round"] for r in seed["rounds"]] == [0, 1]
        assert seed["rounds"][0]["beta"] == 1.0 and seed["rounds"][1]["beta"] == 0.5
        assert seed["decisions"] == sum(r["decisions"] for r in seed["rounds"]) > 0
        assert len(seed["solved"]) == 2
        assert sum(seed["held_out"]["failures"].values()) == 2 - sum(seed["solved"])
    strip = ("seconds",)
    rounds = [{k: v for k, v in r.items() if k not in strip} for r in fresh["seeds"][0]["rounds"]]
    again = [{k: v for k, v in r.items() if k not in strip} for r in resumed["seeds"][0]["rounds"]]
    # Same data and the same student up to float32 rounding (BLAS kernels may take another
    # path for arrays loaded from disk): the resumed run is the fresh one.
    assert [{**r, "loss": pytest.approx(r["loss"], rel=1e-5)} for r in rounds] == again
    assert fresh["seeds"][0]["solved"] == resumed["seeds"][0]["solved"]


def test_distill_refuses_envs_without_the_controller():
    from agents.distill import main

    with pytest.raises(SystemExit, match='not "spring"'):
        main(["--env", "kmpgym/PushButtonTiltedReplanSPD-v2", "--rounds", "1"])
    with pytest.raises(SystemExit, match="one-shot"):
        main(["--env", "kmpgym/PushButtonTiltedViaSPD-v1"])


def test_the_history_holds_the_last_observations_newest_last():
    from agents.distill import History

    stack = History(3, 2)
    np.testing.assert_array_equal(stack.start(np.array([1.0, 2.0])), [0, 0, 0, 0, 1, 2])
    stack.push(np.array([3.0, 4.0]))
    np.testing.assert_array_equal(stack.push(np.array([5.0, 6.0])), [1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(stack.push(np.array([7.0, 8.0])), [3, 4, 5, 6, 7, 8])
    np.testing.assert_array_equal(stack.start(np.array([9.0, 9.0])), [0, 0, 0, 0, 9, 9])
