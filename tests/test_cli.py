"""The commands (``python -m agents.*``): bad arguments, files and addresses are one-line
refusals before any work, and a run's own env is read back from it."""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path

import pytest
from isolated import one_line_refusal, run_command, run_python


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["agents.train", "--n-timesteps", "-5"], "--n-timesteps must be > 0"),
        (["agents.train", "--eval-freq", "-5"], "--eval-freq must be > 0"),
        (["agents.train", "--eval-episodes", "0"], "--eval-episodes must be > 0"),
        (["agents.train", "--env", "CartPole-v1"], "unknown env id 'CartPole-v1'"),
        (["agents.evaluate", "--episodes", "0"], "--episodes must be > 0"),
        (["agents.evaluate", "--episodes", "-3"], "--episodes must be > 0"),
        (["agents.optimize", "--env-kwargs", "[1]"], "must be a JSON object"),
        (["agents.optimize", "--env-kwargs", "null"], "must be a JSON object"),
        (["agents.sweep", "--env-kwargs", "[1]"], "must be a JSON object"),
        (["agents.sweep", "--env-kwargs", '{"n_via": [2, 2]}'], "lists 2 twice"),
        (["agents.sweep", "--algos", "sac", "sac"], "--algos lists 'sac' twice"),
        (["agents.sweep", "--n-timesteps", "100", "100"], "lists 100 twice"),
        (["agents.sweep", "--n-timesteps", "-5"], "--n-timesteps must be >= 1"),
        (["agents.sweep", "--cpus-per-trial", "64"], "exceeds the"),
        (["agents.sweep", "--cpus-per-trial", "nan"], "--cpus-per-trial must be > 0"),
        (
            ["agents.sweep", "--algos", "ppo", "--env-ids", "kmpgym/PushButtonTiltedReplanSPD-v1"],
            "has no entry for kmpgym/PushButtonTiltedReplanSPD-v1",
        ),
        (["agents.sweep", "--name", "../elsewhere"], "give a plain folder name"),
        (["agents.optimize", "--env", "kmpgym/PushButtonReplanSPD-v0"], "closed-loop id"),
        (["agents.optimize", "--env-kwargs", '{"n_via": 99}'], "n_via must be an integer"),
        (["agents.tilted", "--runs", "/nonexistent/run"], "not a finished agents.train run"),
        (["agents.train", "--env-kwargs", '{"action": "upper"}'], "action must be one of"),
        (["agents.train", "--env-kwargs", '{"family": {"tilt": 3}}'], "unknown field"),
        (["agents.grid_oracle", "--env", "kmpgym/PushButtonTiltedReplanSPD-v1"], "closed-loop"),
        (
            ["agents.structured_oracle", "--env", "kmpgym/PushButtonTiltedReplanSPD-v1"],
            "closed-loop",
        ),
        (["agents.structured_oracle", "--budget", "0"], "--budget must be >= 1"),
        (["agents.oracle_rollouts", "--env", "kmpgym/PushButtonTiltedViaSPD-v1"], "one-shot"),
        (["agents.oracle_rollouts", "--max-tries", "0"], "--max-tries must be >= 1"),
        (["agents.train", "--algo", "sac", "--demos", "/x.npz"], "the overlapped updates"),
        (
            ["agents.train", "--env", "kmpgym/PushButtonTiltedReplanSPD-v1", "--demos", "/no.npz"],
            "no such file",
        ),
        (["agents.feedback_rule", "--env", "kmpgym/PushButtonTiltedViaSPD-v1"], "one-shot"),
    ],
)
def test_bad_command_arguments_are_one_line_refusals(args: list[str], text: str) -> None:
    one_line_refusal(run_command(*args), text)


@pytest.mark.parametrize(
    "data", ["[1, 2]", '"a string"', None], ids=["list", "string", "no-policy"]
)
def test_evaluate_refuses_bad_model_zips_before_evaluating(tmp_path: Path, data: str | None):
    import zipfile

    path = tmp_path / "model.zip"
    with zipfile.ZipFile(path, "w") as z:
        if data is not None:
            z.writestr("data", data)
        else:  # a real SAC data block but no (or a truncated) policy.pth
            z.writestr(
                "data",
                json.dumps(
                    {
                        "policy_class": {"__module__": "x"},
                        "ent_coef": 1,
                        "target_entropy": 1,
                        "tau": 0.005,
                    }
                ),
            )
            z.writestr("policy.pth", b"\x80\x02truncated")
    out = run_command("agents.evaluate", "--model", str(path), "--out", str(tmp_path / "e"))
    one_line_refusal(out, str(path))
    assert not (tmp_path / "e" / "evaluate.json").exists()


@pytest.mark.parametrize(
    "content",
    [
        "not json",
        json.dumps([1]),
        json.dumps({"contexts_seed": 20241213, "contexts": 50, "oracle": "x", "blind": {}}),
    ],
)
def test_evaluate_refuses_a_bad_optimize_report_before_evaluating(tmp_path, content) -> None:
    path = tmp_path / "optimize.json"
    path.write_text(content)
    out = run_command("agents.evaluate", "--optimize", str(path), "--out", str(tmp_path / "e"))
    one_line_refusal(out, "--optimize")
    assert not (tmp_path / "e").exists()


def test_sweep_refuses_a_tcp_port_that_is_not_ray() -> None:
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    port = server.getsockname()[1]
    accepted: list[socket.socket] = []

    def accept() -> None:  # answer TCP, never speak Ray
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            accepted.append(conn)

    threading.Thread(target=accept, daemon=True).start()
    try:
        from agents.sweep import probe_cluster

        with pytest.raises(SystemExit, match=r"no Ray handshake|cannot join"):
            probe_cluster(f"127.0.0.1:{port}", timeout=20)
    finally:
        server.close()
        for conn in accepted:
            conn.close()


def test_evaluate_reads_the_runs_env_and_refuses_another(tmp_path: Path) -> None:
    """A model is evaluated with the env kwargs its run recorded (a per-axis or task-frame
    model on the env it acts in); a model of another env id is a one-line refusal."""
    from agents.evaluate import recorded_env_kwargs

    run = tmp_path / "run"
    (run / "best").mkdir(parents=True)
    record = {
        "env_id": "kmpgym/PushButtonTiltedReplanSPD-v1",
        "env_kwargs": {"action": "diagonal-task"},
    }
    (run / "run.json").write_text(json.dumps(record))
    (run / "model.zip").write_bytes(b"")
    kwargs = recorded_env_kwargs(run / "best" / "best_model.zip", record["env_id"])
    assert kwargs == {"action": "diagonal-task"}
    out = run_command("agents.evaluate", "--env", "kmpgym/PushButtonViaSPD-v0", "--model",
                      str(run / "model.zip"))  # fmt: skip
    one_line_refusal(out, "was trained on kmpgym/PushButtonTiltedReplanSPD-v1")


def test_episode_digests_are_the_same_for_the_same_build_and_name_what_differs(tmp_path: Path):
    """``scripts/episode_digests.py``, the bitwise check of a refactor: one build against
    itself is the same everywhere; a changed digest is named and fails the comparison."""
    script = str(Path(__file__).parents[1] / "scripts" / "episode_digests.py")
    first, second = tmp_path / "a.json", tmp_path / "b.json"
    out = run_python(script, str(first), "--episodes", "1")
    assert out.returncode == 0, out.stderr[-2000:]
    out = run_python(script, str(second), "--episodes", "1", "--compare", str(first))
    assert out.returncode == 0, out.stderr[-2000:]
    digests = json.loads(first.read_text())
    assert out.stdout.count("bitwise the same") == len(digests) >= 9
    digests["kmpgym/PushButtonReplanSPD-v0"][0] = "0" * 64
    first.write_text(json.dumps(digests))
    out = run_python(script, str(second), "--episodes", "1", "--compare", str(first))
    assert out.returncode == 1
    assert "kmpgym/PushButtonReplanSPD-v0: episodes [0] differ" in out.stdout
