"""Multi-seed studies: aggregation against values computed by hand, a 2-trial local Ray sweep
(resume, a crashing trial), and bad input refused before any trial."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytest.importorskip("ray")
pytest.importorskip("rliable")

from agents.sweep import (
    aggregate,
    expand_grid,
    main,
    probability_of_improvement,
)


def test_aggregates_match_values_computed_by_hand() -> None:
    a = np.array([0.0, 0.1, 0.2, 0.9, 1.0, 1.0, 1.0, 1.0])[:, None]
    b = np.full((8, 1), 0.5)
    agg = aggregate({"a": a, "b": b}, reps=300)
    assert agg["a"]["mean"]["point"] == pytest.approx(5.2 / 8)
    assert agg["a"]["median"]["point"] == pytest.approx(0.95)
    # IQM: the mean of the middle 50 % (drop the 2 lowest and 2 highest of 8).
    assert agg["a"]["iqm"]["point"] == pytest.approx((0.2 + 0.9 + 1.0 + 1.0) / 4)
    lo, hi = agg["a"]["mean"]["ci95"]
    assert 0.0 <= lo < 5.2 / 8 < hi <= 1.0
    assert agg["b"]["mean"]["ci95"] == pytest.approx([0.5, 0.5])  # no spread, no interval
    # P(X > Y), ties counted half: a beats 0.5 in 5 of 8 runs, loses in 3.
    poi = probability_of_improvement({"a": a, "b": b}, reps=300)
    assert poi["a > b"]["point"] == pytest.approx(5 / 8)
    assert poi["b > a"]["point"] == pytest.approx(3 / 8)


def test_hyperparameter_overrides_are_an_axis_of_the_grid() -> None:
    v0 = "kmpgym/PushButtonViaSPD-v0"
    plain = expand_grid(["sac"], [v0], {}, [64], [0, 1])
    assert plain == expand_grid(["sac"], [v0], {}, [64], [0, 1], hyperparams={})
    assert all("hyperparams" not in t for t in plain)  # older studies keep their names
    trials = expand_grid(["sac"], [v0], {}, [64], [0], hyperparams={"gradient_steps": [2, 8]})
    assert [t["hyperparams"] for t in trials] == [{"gradient_steps": 2}, {"gradient_steps": 8}]
    assert [t["config"] for t in trials] == [
        "sac|PushButtonViaSPD-v0|-|64|gradient_steps=2",
        "sac|PushButtonViaSPD-v0|-|64|gradient_steps=8",
    ]


def test_bad_grids_and_addresses_are_refused_before_any_trial(tmp_path) -> None:
    v0 = "kmpgym/PushButtonViaSPD-v0"
    with pytest.raises(SystemExit, match="unknown algorithm"):
        expand_grid(["dqn"], ["kmpgym/PushButtonViaSPD-v0"], {}, [None], [0])
    with pytest.raises(SystemExit, match="unknown env id"):
        expand_grid(["sac"], ["kmpgym/Nope-v0"], {}, [None], [0])
    with pytest.raises(SystemExit, match="no trial"):
        expand_grid(["sac"], ["kmpgym/PushButtonViaSPD-v0"], {"n_via": []}, [None], [0])
    with pytest.raises(SystemExit, match="are not arguments of SAC"):
        expand_grid(["sac"], [v0], {}, [None], [0], hyperparams={"gradient_stepz": [1]})
    with pytest.raises(SystemExit, match="give --n-timesteps instead"):
        expand_grid(["sac"], [v0], {}, [None], [0], hyperparams={"n_timesteps": [1]})
    with pytest.raises(SystemExit, match="must map to a list"):
        expand_grid(["sac"], [v0], {}, [None], [0], hyperparams={"gradient_steps": 4})
    shared = f"file://{tmp_path / 'shared'}"
    with pytest.raises(SystemExit, match="no Ray cluster answers"):
        main(["--address", "127.0.0.1:9", "--storage", shared, "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="needs --storage"):
        main(["--address", "127.0.0.1:9", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="plain local path"):
        main(["--address", "127.0.0.1:9", "--storage", str(tmp_path), "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="unsupported scheme"):
        main(["--storage", "ftp://host/x", "--out", str(tmp_path)])
    for bad, message in (("", "is empty"), ("file:", "names no folder"), ("s3://", "names no")):
        with pytest.raises(SystemExit, match=message):
            main(["--storage", bad, "--out", str(tmp_path)])
    assert not (tmp_path / "study").exists()


def test_an_unreachable_storage_is_refused_within_seconds(tmp_path) -> None:
    """gs:// without network or credentials hung Tune with no output (#26 item 7)."""
    from agents.sweep import check_storage

    t0 = time.perf_counter()
    with pytest.raises(SystemExit, match="--storage gs://kmpgym-no-such-bucket/x"):
        check_storage("gs://kmpgym-no-such-bucket/x", timeout=15.0)
    assert time.perf_counter() - t0 < 60.0


def test_studies_sharing_a_storage_get_their_own_experiments(tmp_path) -> None:
    """Two studies on one --storage root restored each other's Tune experiment (#26 item 5):
    the experiment is named by the study's identity (grid, evaluation and env settings)."""
    from agents.sweep import check_same_grid, experiment_path, study_identity

    a = expand_grid(["sac"], ["kmpgym/PushButtonViaSPD-v0"], {}, [64], [0])
    b = expand_grid(["sac"], ["kmpgym/PushButtonViaSPD-v0"], {"n_via": [1]}, [64], [0])
    root = "file:///mnt/nfs/kmpgym"
    paths = {
        experiment_path(root, study_identity(a, 100, 2)),
        experiment_path(root, study_identity(b, 100, 2)),
        experiment_path(root, study_identity(a, 50, 2)),
        experiment_path(root, study_identity(a, 100, 1)),
    }
    assert len(paths) == 4 and all(p.startswith(root + "/tune-") for p in paths)
    assert study_identity(a, 100, 2) == study_identity(a, 100, 2)
    check_same_grid(tmp_path / "s", a, 100, 2)
    check_same_grid(tmp_path / "s", a, 100, 2)  # the same study: continues
    with pytest.raises(SystemExit, match="other settings"):  # was silently ignored
        check_same_grid(tmp_path / "s", a, 50, 2)
    with pytest.raises(SystemExit, match="another grid"):
        check_same_grid(tmp_path / "s", b, 100, 2)


def test_a_two_trial_local_sweep_reports_resumes_and_survives_a_crash(tmp_path) -> None:
    args = [
        "--algos", "sac",
        "--seeds", "1",
        "--env-kwargs", '{"n_via": [0, 1]}',  # n_via = 0 is refused by the env: that trial fails
        "--n-timesteps", "64",
        "--eval-episodes", "4",
        "--cpus-per-trial", "1",
        "--n-envs", "1",
        "--out", str(tmp_path),
        "--no-progress",
    ]  # fmt: skip
    main(args)
    study = tmp_path / "study"
    summary = json.loads((study / "sweep.json").read_text())
    assert summary["trials"] == 2 and summary["failed"] == 1
    (error,) = summary["errors"].values()
    assert "n_via must be an integer" in error and "last lines of its log" in error
    (name,) = summary["configs"]
    assert "n_via=1" in name and summary["configs"][name]["n_seeds"] == 1
    assert "1 failed" in (study / "sweep.md").read_text()
    (ok,) = [r for r in summary["results"] if not r["failed"]]
    assert len(ok["per_context"]) == 4 and ok["node_id"] and "timesteps" in ok["curve"]
    main(args)  # restarted: Tune restores the study, the finished trial is not rerun
    again = json.loads((study / "sweep.json").read_text())
    (ok_again,) = [r for r in again["results"] if not r["failed"]]
    assert ok_again["started_at"] == ok["started_at"]
    assert ok_again["success_rate"] == ok["success_rate"]

    def errors() -> int:
        return len(list((study / "ray").glob("tune-*/*n_via_0*/error.txt")))

    assert errors() == 1  # the failed trial was not rerun either ...
    main([*args, "--retry-failed"])  # ... until asked: it runs afresh (and fails) again
    assert errors() == 2
    assert json.loads((study / "sweep.json").read_text())["failed"] == 1
    with pytest.raises(SystemExit, match="another grid"):
        main([*args[:-3], "--seeds", "2", "--out", str(tmp_path), "--no-progress"])


def test_a_dagger_trial_trains_evaluates_held_out_and_packs_its_rounds(tmp_path) -> None:
    """DAgger (the tilted v5's default learner) is an algorithm of the grid like the SB3 ones:
    its trial evaluates the saved student on held-out contexts and its Tune checkpoint holds
    the rounds a resumed trial refits on."""
    pytest.importorskip("torch")
    from agents.sweep.trial import _pack_checkpoint, run_trial

    v5 = "kmpgym/PushButtonTiltedReplanSPD-v5"
    (trial,) = expand_grid(["dagger"], [v5], {}, [22], [0], {"episodes_per_round": [2]})
    assert trial["config"] == "dagger|PushButtonTiltedReplanSPD-v5|-|22|episodes_per_round=2"
    result = run_trial(trial, tmp_path / "work", eval_episodes=2, n_envs=2)
    assert result["num_timesteps"] == 22 and len(result["per_context"]) == 2
    assert result["curve"]["timesteps"] == [22]
    _pack_checkpoint(tmp_path / "work", tmp_path / "packed")
    packed = sorted(p.name for p in (tmp_path / "packed/train/checkpoints").iterdir())
    assert packed == ["round_0.json", "round_0.npz", "student_0.pt"]
    with pytest.raises(SystemExit, match="history must be an integer"):
        expand_grid(["dagger"], [v5], {}, [22], [0], {"history": [0]})
