"""agents.distill: the told teacher, DAgger's rounds, resume, and the report."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import kmpgym  # noqa: F401
from agents.common import EVAL_SEED, HELD_OUT_SEED, evaluation_contexts, load_hyperparams

V4 = "kmpgym/PushButtonTiltedReplanSPD-v4"
V5 = "kmpgym/PushButtonTiltedReplanSPD-v5"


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
        assert report["history"] == load_hyperparams("dagger", V5)["history"]  # the default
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


TINY = {"episodes_per_round": 2}
"""A DAgger round of 2 episodes (22 labelled decisions): what the tests can afford."""


def test_the_student_policy_remembers_its_last_observations_until_an_episode_starts():
    from agents.distill import History, Student, StudentPolicy

    pytest.importorskip("torch")
    student = Student(obs_dim=3 * 2, act_dim=2, seed=0)
    policy = StudentPolicy(student, history=3)
    stack, state = History(3, 2), None
    for t, obs in enumerate(np.arange(10.0).reshape(5, 2)):
        start = t in (0, 3)
        expected = student.act(stack.start(obs) if start else stack.push(obs))
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]))
        np.testing.assert_array_equal(action, expected)
    with pytest.raises(ValueError, match="observations of 2 entries"):
        policy.predict(np.zeros(3))


def test_dagger_through_agents_train_is_the_distill_run_resumes_and_evaluates(tmp_path):
    """``agents.train --algo dagger`` (v5's default learner): the rounds are agents.distill's
    bit for bit, a stopped run resumes at its next round to the same student, the rounds'
    evaluations are its learning curve against labelled decisions, and ``agents.evaluate``
    evaluates the student it saved."""
    pytest.importorskip("torch")
    from agents.common import default_algo
    from agents.distill import main as distill
    from agents.evaluate import evaluate
    from agents.train import train

    assert default_algo(V5) == "dagger"
    kw = dict(seed=0, eval_episodes=2, env_id=V5, progress_bar=False, verbose=0)
    first = train("dagger", 22, log_folder=tmp_path / "resumed", hyperparams=TINY, **kw)
    assert first["rounds"] == 1 and first["num_timesteps"] == 22
    resumed = train(
        "dagger", 44, log_folder=tmp_path / "resumed", resume=True, hyperparams=TINY, **kw
    )
    assert resumed["resumed_from"] == 22 and resumed["num_timesteps"] == 44
    fresh = train("dagger", 44, log_folder=tmp_path / "fresh", hyperparams=TINY, **kw)
    distill(["--episodes", "2", "--rounds", "2", "--contexts", "2", "--out", str(tmp_path / "d")])
    for k in (0, 1):
        rounds = [
            np.load(tmp_path / f"{run}/checkpoints/round_{k}.npz") for run in ("resumed", "fresh")
        ]
        rounds.append(np.load(tmp_path / f"d/seed_0/round_{k}.npz"))
        for other in rounds[1:]:
            np.testing.assert_array_equal(other["obs"], rounds[0]["obs"])
            np.testing.assert_array_equal(other["labels"], rounds[0]["labels"])
    with np.load(tmp_path / "fresh/eval/evaluations.npz") as curve:
        np.testing.assert_array_equal(curve["timesteps"], [22, 44])
        assert curve["successes"].shape == (2, 2)
    report = evaluate(
        Path(fresh["model"]),
        {"agent"},
        2,
        HELD_OUT_SEED,
        tmp_path / "eval",
        figures=False,
        env_id=V5,
    )
    distilled = json.loads((tmp_path / "d/distill.json").read_text())["seeds"][0]["solved"]
    assert [e["is_success"] for e in report["methods"]["agent"]["episodes"]] == distilled


def test_dagger_refuses_what_it_cannot_do_in_one_line(tmp_path):
    pytest.importorskip("torch")
    from agents.train import train

    kw = dict(seed=0, eval_episodes=2, env_id=V5, progress_bar=False, verbose=0)
    with pytest.raises(SystemExit, match="less than one round"):
        train("dagger", 21, log_folder=tmp_path / "a", hyperparams=TINY, **kw)
    with pytest.raises(SystemExit, match="leave out --vec-env and --n-envs"):
        train("dagger", 22, log_folder=tmp_path / "a", n_envs=2, hyperparams=TINY, **kw)
    with pytest.raises(SystemExit, match="not arguments of DAgger"):
        train("dagger", 22, log_folder=tmp_path / "a", hyperparams={"gamma": 0.9}, **kw)
    with pytest.raises(SystemExit, match="history must be an integer"):
        train("dagger", 22, log_folder=tmp_path / "a", hyperparams={**TINY, "history": 0}, **kw)
    with pytest.raises(SystemExit, match="no complete dagger round"):
        train("dagger", 22, log_folder=tmp_path / "a", resume=True, hyperparams=TINY, **kw)
    train("dagger", 22, log_folder=tmp_path / "a", hyperparams=TINY, **kw)
    with pytest.raises(SystemExit, match="pass --resume to continue it"):
        train("dagger", 22, log_folder=tmp_path / "a", hyperparams=TINY, **kw)
    with pytest.raises(SystemExit, match="has no entry for kmpgym/PushButtonTiltedReplanSPD-v4"):
        train("dagger", 22, log_folder=tmp_path / "b", **{**kw, "env_id": V4})
