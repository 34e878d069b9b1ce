"""Agents: baseline/reproduction rates on the fixed evaluation contexts, a short training run
that logs eval/success_rate, checkpoint resume, and a small learning check."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.common import (
    ENV_ID,
    FRAGILE_ID,
    HELD_OUT_SEED,
    REPLAN_ID,
    default_algo,
    evaluation_contexts,
    wilson_interval,
)
from agents.evaluate import evaluate
from agents.persistence import checkpoints, latest_checkpoint
from agents.train import train

N_EVAL = 30


def quiet_train(algo, steps, log, **kwargs):
    """``agents.train.train`` without output, with rare evaluations unless told otherwise."""
    options = {
        "seed": 0,
        "eval_episodes": 2,
        "eval_freq": 10_000,
        "progress_bar": False,
        "verbose": 0,
        **kwargs,
    }
    return train(algo, steps, log_folder=log, **options)


@pytest.fixture(scope="module")
def reference_methods(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    return evaluate(None, {"baseline", "reproduction", "random"}, N_EVAL, 20_241_213, out)


def test_evaluation_contexts_are_fixed():
    a = evaluation_contexts(5)
    b = evaluation_contexts(5)
    assert a == b  # one seed drawn twice in one process: same-machine determinism
    assert len({c.required_force for c in a}) == 5


def test_fixed_contexts_fix_the_env_noise_too():
    import gymnasium as gym

    from agents.common import FixedContexts

    env = FixedContexts(gym.make(REPLAN_ID), evaluation_contexts(3), seed=5)
    first = [env.reset()[0] for _ in range(3)]
    again = [env.reset()[0] for _ in range(3)]
    for a, b in zip(first, again, strict=True):
        # Same context and seed, one process: same-machine determinism, so exact.
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], first[1])


def test_baseline_and_reproduction_rates_are_pinned(reference_methods):
    m = reference_methods["methods"]
    # The bare prior never presses; the hand-set via-points press the softer buttons only.
    assert m["reproduction"]["success_rate"] == 0.0
    assert 0.45 <= m["baseline"]["success_rate"] <= 0.85
    failed = [e for e in m["baseline"]["episodes"] if not e["is_success"]]
    assert min(e["required_force"] for e in failed) > 15.0


def test_evaluate_writes_its_reports(reference_methods, tmp_path):
    report = evaluate(None, {"reproduction"}, 3, 1, tmp_path, env_kwargs={"n_via": 1})
    assert (tmp_path / "evaluate.json").exists() and (tmp_path / "evaluate.md").exists()
    written = json.loads((tmp_path / "evaluate.json").read_text())
    assert written["episodes"] == 3 and written["env_kwargs"] == {"n_via": 1}
    assert report["methods"]["reproduction"]["success_ci95"][0] == 0.0


def test_wilson_interval():
    lo, hi = wilson_interval(9, 10)
    assert lo == pytest.approx(0.5958, abs=1e-3) and hi == pytest.approx(0.9821, abs=1e-3)


def tensorboard_scalars(folder) -> dict[str, list[float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list[float]] = {}
    for events in folder.rglob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            out.setdefault(tag, []).extend(e.value for e in acc.Scalars(tag))
    return out


def monitor_rows(folder) -> list[dict[str, str]]:
    import csv

    rows: list[dict[str, str]] = []
    for f in sorted(folder.glob("*monitor.csv")):
        lines = f.read_text().splitlines()[1:]  # the first line is a JSON header
        rows.extend(csv.DictReader(lines))
    return rows


@pytest.mark.parametrize("algo", ["ppo", "sac", "sbx_sac"])
def test_train_then_evaluate_works_for_every_algorithm(tmp_path, algo):
    from agents.evaluate import algorithm_of

    log = tmp_path / algo
    steps = 128  # one PPO rollout (64 steps x 2 envs); SAC stops exactly there too
    s = quiet_train(algo, steps, log, seed=1)
    assert s["num_timesteps"] == steps
    assert algorithm_of(log / "model.zip") == algo
    report = evaluate(log / "model.zip", {"agent"}, 2, 1, tmp_path / "eval")
    assert 0.0 <= report["methods"]["agent"]["success_rate"] <= 1.0


def test_short_training_logs_success_rate_and_resume_is_a_continuation(tmp_path):
    log = tmp_path / "run"
    first = quiet_train(
        "ppo",
        256,
        log,
        seed=1,
        eval_episodes=4,
        eval_freq=128,  # one PPO rollout (64 steps x 2 envs): a checkpoint per rollout
    )
    assert first["num_timesteps"] == 256
    scalars = tensorboard_scalars(log / "tb")
    assert "eval/success_rate" in scalars and len(scalars["eval/success_rate"]) >= 1
    found = latest_checkpoint(log / "checkpoints")
    assert found is not None and found[1] == 256
    rows_before = monitor_rows(log / "monitor")
    with np.load(log / "eval" / "evaluations.npz") as f:
        assert list(f["timesteps"]) == [128, 256]
    # A kill while writing the newest checkpoint leaves it truncated: fall back to 128.
    newest = found[0]
    newest.write_bytes(newest.read_bytes()[:100])
    with pytest.warns(RuntimeWarning, match="unusable"):
        second = quiet_train("ppo", 512, log, seed=1, resume=True, eval_episodes=4, eval_freq=128)
    assert second["resumed_from"] == 128
    assert second["num_timesteps"] == 512  # the requested total, not 128 + 512
    rows_after = monitor_rows(log / "monitor")
    # The monitor describes the run the model saw: what the 128 checkpoint saw, then the
    # resumed episodes; the 128 episodes logged after it moved to a marked side file.
    assert rows_after[:128] == rows_before[:128] and len(rows_after) == 512
    side = log / "monitor" / "monitor.monitor.after_128_steps.csv"
    assert side.exists() and len(side.read_text().splitlines()) - 2 == 128
    resumed = [r["required_force"] for r in rows_after[128:]]
    # The env streams continue: the resumed run does not replay the first run's contexts.
    first_run = [r["required_force"] for r in rows_before]
    assert resumed[:8] != first_run[:8]
    with np.load(log / "eval" / "evaluations.npz") as f:
        assert list(f["timesteps"]) == [128, 256, 384, 512]  # 256 redone once, not twice
        wall = f["wall_seconds"]  # training wall time at each evaluation, continued
        assert len(wall) == 4 and np.all(np.diff(wall) > 0)


def test_training_off_a_terminal_prints_progress_lines(tmp_path, capsys):
    """Under pytest stdout is not a TTY: SB3's bar does not draw, one line per 10 % does."""
    quiet_train("ppo", 256, tmp_path / "run", eval_episodes=2, eval_freq=128, progress_bar=True)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "decisions" in ln]
    assert len(lines) >= 4, lines
    assert lines[-1].startswith("256/256 decisions") and "min left" in lines[-1]
    assert any("eval success" in ln for ln in lines)


def test_closed_loop_resume_keeps_the_replay_buffer_for_every_off_policy_algorithm(tmp_path):
    """CrossQ (the closed-loop default) checkpoints its replay buffer and resumes from it."""
    log = tmp_path / "crossq"
    quiet_train("crossq", 400, log, env_id=REPLAN_ID, eval_episodes=1, eval_freq=200)
    # With 3-step returns SB3 counts a few steps fewer per call window: read the newest.
    found = latest_checkpoint(log / "checkpoints")
    assert found is not None and found[1] > 300
    assert (log / "checkpoints" / f"model_replay_buffer_{found[1]}_steps.pkl").exists()
    with pytest.raises(SystemExit, match="another run"):  # SBX SAC loads CrossQ's zip
        quiet_train(
            "sbx_sac", 600, log, env_id=REPLAN_ID, eval_episodes=1, eval_freq=200, resume=True
        )
    s = quiet_train(
        "crossq", 600, log, env_id=REPLAN_ID, eval_episodes=1, eval_freq=200, resume=True
    )
    assert s["resumed_from"] == found[1] and s["num_timesteps"] >= 600
    from agents.evaluate import algorithm_of

    assert algorithm_of(log / "model.zip") == "crossq"


def test_resume_without_a_usable_checkpoint_refuses_unless_restart(tmp_path):
    log = tmp_path / "run"
    (log / "checkpoints").mkdir(parents=True)
    (log / "checkpoints" / "model_64_steps.zip").write_bytes(b"not a zip")
    (log / "monitor").mkdir()
    (log / "monitor" / "0.monitor.csv").write_text("#{}\nr,l,t\n1,1,1\n")
    with (
        pytest.warns(RuntimeWarning, match="unusable"),
        pytest.raises(SystemExit, match="--restart"),
    ):
        quiet_train("ppo", 128, log, seed=1, resume=True)
    assert (log / "monitor" / "0.monitor.csv").read_text() == "#{}\nr,l,t\n1,1,1\n"
    with pytest.warns(RuntimeWarning, match="unusable"):
        s = quiet_train("ppo", 128, log, seed=1, resume=True, restart=True)
    assert s["resumed_from"] == 0 and s["num_timesteps"] == 128


def test_resume_falls_back_past_a_corrupt_buffer_and_refuses_another_algorithm(tmp_path):
    """Off-policy checkpoints are usable only with their replay buffer and env streams; a
    PPO resume of a SAC run finds no usable checkpoint and changes nothing."""
    log = tmp_path / "sac"
    quiet_train("sac", 256, log, seed=1, eval_episodes=1, eval_freq=128)
    ckpt = log / "checkpoints"
    assert [c[1] for c in checkpoints(ckpt)] == [256, 128]
    monitor = {p.name: p.read_text() for p in (log / "monitor").glob("*.csv")}
    evaluations = (log / "eval" / "evaluations.npz").read_bytes()
    # One resume contract (run.json): another algorithm, env, seed or evaluation size is
    # refused before anything loads, the logs untouched (#26 items 2, 4).
    for changed in (
        {"algo": "ppo"},
        {"eval_episodes": 3},
        {"seed": 2},
        {"env_kwargs": {"n_via": 3}},
        {"hyperparams": {"gradient_steps": 2}},
    ):
        options = {"algo": "sac", "seed": 1, "eval_episodes": 1, **changed}
        with pytest.raises(SystemExit, match="another run"):
            quiet_train(options.pop("algo"), 512, log, resume=True, eval_freq=128, **options)
        assert {p.name: p.read_text() for p in (log / "monitor").glob("*.csv")} == monitor
        assert (log / "eval" / "evaluations.npz").read_bytes() == evaluations
    (ckpt / "model_replay_buffer_256_steps.pkl").write_bytes(b"\x80\x04truncated")
    with pytest.warns(RuntimeWarning, match="model_256_steps.zip is unusable"):
        s = quiet_train("sac", 384, log, seed=1, resume=True, eval_episodes=1, eval_freq=128)
    assert s["resumed_from"] == 128 and s["num_timesteps"] == 384


def test_hyperparameter_overrides_reach_the_learner_and_bad_ones_are_refused(tmp_path):
    """``--hyperparams`` (RL Zoo's overrides of the YAML entry): checked like the entry,
    applied to the learner, recorded for resumes."""
    from stable_baselines3 import SAC

    log = tmp_path / "run"
    s = quiet_train("sac", 64, log, hyperparams={"gradient_steps": 3, "batch_size": 32})
    model = SAC.load(s["model"])
    assert (model.gradient_steps, model.batch_size) == (3, 32)
    assert json.loads((log / "run.json").read_text())["hyperparams"] == {
        "gradient_steps": 3,
        "batch_size": 32,
    }
    with pytest.raises(SystemExit, match=r"\['gradient_stepz'\] are not arguments of SAC"):
        quiet_train("sac", 64, tmp_path / "typo", hyperparams={"gradient_stepz": 3})
    with pytest.raises(SystemExit, match="batch_size must be a number > 0"):
        quiet_train("sac", 64, tmp_path / "zero", hyperparams={"batch_size": 0})
    with pytest.raises(SystemExit, match="give --n-timesteps instead"):
        quiet_train("sac", 64, tmp_path / "budget", hyperparams={"n_timesteps": 10})
    assert not (tmp_path / "typo").exists() and not (tmp_path / "zero").exists()


def test_a_checkpoints_file_is_refused_before_any_log_is_touched(tmp_path):
    log = tmp_path / "run"
    (log / "monitor").mkdir(parents=True)
    (log / "monitor" / "0.monitor.csv").write_text("kept")
    (log / "checkpoints").write_text("a file where the folder goes")
    with pytest.raises(SystemExit, match="is a file"):
        quiet_train("ppo", 128, log, seed=1, resume=True)
    assert (log / "monitor" / "0.monitor.csv").read_text() == "kept"


def test_trained_agent_beats_a_random_policy(tmp_path, reference_methods):
    log = tmp_path / "learn"
    # 1000 steps (~15 s on 2 cores): the same seed and settings as the main job's first
    # 1000 steps. Seeds 0-4 on the 2-core AVX-512 Xeon (pressed of 30, mean reward): 27,
    # 1.15; 26, 1.10; 25, 1.04; 24, 1.01; 20, 0.85, against random's 9, 0.345: the weakest
    # clears the reward margin (random + 0.2) by 0.30 and the success one by 11. CI runs seed 0.
    quiet_train("sac", 1000, log)
    report = evaluate(log / "model.zip", {"agent"}, N_EVAL, 20_241_213, tmp_path / "eval")
    agent = report["methods"]["agent"]
    random = reference_methods["methods"]["random"]
    assert agent["mean_reward"] > random["mean_reward"] + 0.2
    assert agent["success_rate"] > random["success_rate"]
    assert np.isfinite(agent["mean_peak_force"])


@pytest.mark.expensive
def test_the_default_budget_reaches_95_percent_on_held_out_contexts(tmp_path):
    """The main job's training (the id's learner, SBX SAC, at its default budget; 2-2.5 min
    on the 2-core AMD VM) against 200 held-out contexts (never seen in training or its
    evaluations): ``pytest -m expensive``."""
    quiet_train(default_algo(ENV_ID), None, tmp_path / "run", eval_episodes=30, eval_freq=None)
    model = tmp_path / "run" / "model.zip"
    report = evaluate(model, {"agent"}, 200, HELD_OUT_SEED, tmp_path / "e")
    assert report["methods"]["agent"]["success_rate"] >= 0.95


def test_baseline_cli_scores_every_context_through_the_batch(tmp_path):
    from agents.baseline import evaluate as evaluate_baseline
    from agents.baseline import main as baseline_main

    report = evaluate_baseline(4, 0)
    assert report["reproduction"]["success_rate"] == 0.0
    assert report["baseline"]["nominal_success"] is True
    assert len(report["baseline"]["contexts"]) == 5  # nominal + 4
    baseline_main(["--contexts", "2", "--out", str(tmp_path)])
    assert (tmp_path / "baseline.json").exists()


@pytest.mark.parametrize("env_id", [ENV_ID, FRAGILE_ID])
def test_optimize_runs_on_two_contexts_with_a_tiny_budget(tmp_path, env_id):
    pytest.importorskip("cma")
    from agents.optimize import main as optimize_main

    optimize_main(
        ["--env", env_id, "--contexts", "2", "--budget", "16", "--blind-train", "2",
         "--blind-generations", "2", "--out", str(tmp_path)]
    )  # fmt: skip
    report = json.loads((tmp_path / "optimize.json").read_text())
    assert report["env_id"] == env_id
    for name in ("oracle", "blind"):
        assert report[name]["n_contexts"] == 2 and report[name]["episodes"] > 0
        assert 0.0 <= report[name]["success_rate"] <= 1.0
    per_context = report["oracle"]["per_context"]
    assert len(per_context) == 2 and all(0 < c["episodes"] <= 16 for c in per_context)
    assert len(report["blind"]["action"]) == 14


@pytest.mark.parametrize(("algo", "steps"), [("ppo", 2200), ("sac", 300)])
def test_both_algorithms_train_on_the_closed_loop_env(tmp_path, algo, steps):
    """The YAML hyperparameters of kmpgym/PushButtonReplanSPD-v0 build and run (PPO: one
    rollout of 1100 steps per env)."""
    s = quiet_train(
        algo,
        steps,
        tmp_path / algo,
        eval_episodes=1,
        eval_freq=1_000_000,
        env_id=REPLAN_ID,
    )
    assert s["env_id"] == REPLAN_ID and s["vec_env"] == "native"
    assert s["num_timesteps"] >= steps


GATE_DECISIONS = 16_000


def test_closed_loop_training_learns_on_fixed_contexts(tmp_path):
    """The closed-loop learning gate: CrossQ (the default of kmpgym/PushButtonReplanSPD-v0,
    YAML hyperparameters) for 16k decisions (~80 s alone on the 2-core Xeon VM, 180 s alone
    on the AMD EPYC VM; the default 50k reach 98-99 % on held-out contexts), then the agent
    against random and hold on 30 fixed contexts (seed 20241213). Fewer decisions would land
    where learning takes off (the main job's evaluation: 8 % at 10k, 98 % at 20k) and lose
    the margin below.

    Seeds passed on the 2-core AVX-512 Xeon (pressed of 30, mean reward), remeasured after
    the runner's new failure checks: seed 0: 16, 0.70; seed 1: 28, 1.19; seed 2: 10, 0.42;
    seed 3: 11, 0.45; seed 4: 16, 0.69. Random: 1, 0.043; hold: 0, -0.020. Thresholds: at
    least 4 pressed and 3 more than random and hold, and a mean reward of at least random +
    0.15 (0.19): the weakest seed clears both by 6 contexts and 0.23. CI runs seed 0.
    With the updates beside the env steps (agents.overlap, the default since #25), on the
    2-core AMD EPYC VM: seed 0: 18, 0.79; 1: 23, 0.96; 2: 14, 0.61; 3: 9, 0.37; 4: 20, 0.88
    (the weakest clears both by 5 contexts and 0.17). After the banded α solve and the
    reach-limited predictions (#25; results within 1e-12, trajectories not bitwise), on the
    AMD EPYC VM (2026-12-17, 162-253 s of training each beside a CI run): seed 0: 21, 0.90;
    1: 17, 0.74; 2: 15, 0.63; 3: 13, 0.54; 4: 23, 1.00; random and hold as above (the
    weakest clears both by 9 contexts and 0.35).
    """
    log = tmp_path / "replan"
    quiet_train("crossq", GATE_DECISIONS, log, eval_freq=1_000_000, env_id=REPLAN_ID)
    report = evaluate(
        log / "model.zip",
        {"agent", "random", "hold"},
        N_EVAL,
        20_241_213,
        tmp_path / "eval",
        env_id=REPLAN_ID,
        figures=False,
    )
    m = report["methods"]
    pressed = {k: round(v["success_rate"] * N_EVAL) for k, v in m.items()}
    assert pressed["agent"] >= 4 and pressed["agent"] >= max(pressed["random"], pressed["hold"]) + 3
    assert m["agent"]["mean_reward"] >= m["random"]["mean_reward"] + 0.15
    pytest.importorskip("matplotlib")
    from agents.evaluate import plot_replan_episode

    png = plot_replan_episode(log / "model.zip", 20_241_213, tmp_path / "replan.png")
    assert png is not None and png.stat().st_size > 10_000


def test_optimizer_rows_join_only_on_the_same_contexts(tmp_path):
    from agents.evaluate import markdown, read_optimizer_rows

    row = {"success_rate": 1.0, "success_ci95": [0.9, 1.0], "n_contexts": 4, "episodes": 9}
    path = tmp_path / "optimize.json"
    path.write_text(json.dumps({"contexts_seed": 5, "contexts": 4, "oracle": row, "blind": row}))
    with pytest.raises(SystemExit, match="same contexts"):
        read_optimizer_rows(path, 4, 6)
    report = {"methods": read_optimizer_rows(path, 4, 5)}
    assert set(report["methods"]) == {"CMA-ES oracle", "CMA-ES blind"}
    assert "| CMA-ES blind | 100% | [90, 100]% | - | - | - |" in markdown(report["methods"])


def test_a_resume_logs_only_the_episodes_its_checkpoint_saw(tmp_path):
    """After a kill past a checkpoint (here: the newest checkpoint removed), the episodes
    logged after the checkpoint resumed from move to a marked side file, so the monitor holds
    exactly the episodes the model trained on (one-shot: one step each) (#26 item 3)."""
    log = tmp_path / "sac"
    quiet_train("sac", 256, log, seed=1, eval_episodes=1, eval_freq=128)
    ckpt = log / "checkpoints"
    for name in ("model_256_steps.zip", "model_replay_buffer_256_steps.pkl"):
        (ckpt / name).unlink()
    monitor = log / "monitor" / "monitor.monitor.csv"
    assert len(monitor.read_text().splitlines()) - 2 == 256
    s = quiet_train("sac", 384, log, seed=1, eval_episodes=1, eval_freq=128, resume=True)
    assert s["resumed_from"] == 128
    assert len(monitor.read_text().splitlines()) - 2 == 384  # 128 + the 256 trained since
    side = log / "monitor" / "monitor.monitor.after_128_steps.csv"
    assert len(side.read_text().splitlines()) - 2 == 128  # kept, marked, not lost


def test_resume_refuses_missing_or_corrupt_logs(tmp_path):
    """A deleted monitor/ or a corrupt evaluations.npz is refused on resume, nothing changed
    (#26, medium); --restart starts afresh on purpose."""
    import shutil

    log = tmp_path / "sac"
    quiet_train("sac", 128, log, seed=1, eval_episodes=1, eval_freq=64)
    npz = log / "eval" / "evaluations.npz"
    kept = npz.read_bytes()
    npz.write_bytes(b"not a zip")
    with pytest.raises(SystemExit, match=r"evaluations\.npz is unreadable"):
        quiet_train("sac", 256, log, seed=1, eval_episodes=1, eval_freq=64, resume=True)
    assert npz.read_bytes() == b"not a zip"
    npz.write_bytes(kept)
    shutil.rmtree(log / "monitor")
    with pytest.raises(SystemExit, match="holds no monitor CSV"):
        quiet_train("sac", 256, log, seed=1, eval_episodes=1, eval_freq=64, resume=True)
    s = quiet_train(
        "sac", 128, log, seed=1, eval_episodes=1, eval_freq=64, resume=True, restart=True
    )
    assert s["resumed_from"] == 0


def test_bad_yaml_hyperparameters_are_refused():
    from agents.train import algo_class, check_hyperparams

    sac = algo_class("sac")
    check_hyperparams(sac, "sac", "id", {"batch_size": 64, "gamma": 0.9})
    for bad, message in (
        ({"batchsize": 64}, "not arguments of SAC"),
        ({"batch_size": -1}, "batch_size must be a number > 0"),
        ({"learning_rate": "fast"}, "learning_rate must be a number > 0"),
        ({"gamma": 1.5}, "gamma must be in"),
    ):
        with pytest.raises(SystemExit, match=message):
            check_hyperparams(sac, "sac", "id", bad)


def test_a_replay_buffer_of_other_observations_makes_its_checkpoint_unusable(tmp_path):
    """A foreign replay buffer (another env's observations) loads into SB3 and would crash
    at the first update: the checkpoint counts as unusable and the resume falls back."""
    v0, fragile = tmp_path / "v0", tmp_path / "fragile"
    quiet_train("sac", 128, v0, seed=1, eval_episodes=1, eval_freq=64)
    quiet_train(
        "sac", 128, fragile, seed=1, eval_episodes=1, eval_freq=64, env_id=FRAGILE_ID
    )  # 3 observations instead of 4
    name = "model_replay_buffer_128_steps.pkl"
    (v0 / "checkpoints" / name).write_bytes((fragile / "checkpoints" / name).read_bytes())
    with pytest.warns(RuntimeWarning, match="another run's"):
        s = quiet_train("sac", 192, v0, seed=1, eval_episodes=1, eval_freq=64, resume=True)
    assert s["resumed_from"] == 64


def test_the_policy_class_is_read_from_its_pickle_without_unpickling_it():
    import base64
    import pickle

    from agents.evaluate import pickled_class_name
    from agents.overlap import CrossQPolicy

    serialized = base64.b64encode(pickle.dumps(CrossQPolicy)).decode()
    assert pickled_class_name(serialized) == "agents.overlap.CrossQPolicy"
    # Not base64, or base64 of something else: no name, and nothing was executed.
    assert pickled_class_name("not base64!") is None
    assert pickled_class_name(base64.b64encode(pickle.dumps([1, 2])).decode()) is None
