"""Studies on a real two-node Ray cluster inside this machine (``ray.cluster_utils.Cluster``:
a head and one more node, each with its own raylet and CPU), and a study whose driver is
killed mid-way and continued with the same command. The sweep runs as its own process, as a
user starts it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("ray")
pytest.importorskip("rliable")

ROOT = Path(__file__).resolve().parents[1]
GRID = [
    "--algos", "ppo",
    "--env-kwargs", '{"n_via": [1, 2]}',
    "--n-timesteps", "128",
    "--eval-episodes", "4",
    "--cpus-per-trial", "1",
    "--n-envs", "1",
    "--no-progress",
]  # fmt: skip
"""2 configurations × 2 seeds of a few hundred steps each."""


UNEVEN = [*GRID[:2], "--env-kwargs", '{"n_via": [1]}', "--n-timesteps", "64", "512", *GRID[6:]]
"""One short and one long trial: the driver is killed while the long one runs."""


def sweep(*args: str, grid: list[str] = GRID) -> list[str]:
    return [sys.executable, "-m", "agents.sweep", *grid, *args]


def environment() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def per_trial(summary: dict[str, Any]) -> dict[tuple[str, int], tuple[float, list[bool]]]:
    return {
        (r["config"], r["seed"]): (
            r["success_rate"],
            [c["is_success"] for c in r["per_context"]],
        )
        for r in summary["results"]
    }


@pytest.fixture(scope="module")
def local_report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("local")
    done = subprocess.run(
        sweep("--seeds", "2", "--out", str(out)),
        capture_output=True,
        text=True,
        timeout=240,
        env=environment(),
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return dict(json.loads((out / "study" / "sweep.json").read_text()))


def test_a_study_on_two_nodes_reports_every_trial_like_a_local_run(
    tmp_path: Path, local_report: dict[str, Any]
) -> None:
    from ray.cluster_utils import Cluster

    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "include_dashboard": False},
        enable_token_auth=False,
    )
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        shared = f"file://{tmp_path / 'shared'}"  # one disk here; NFS or s3:// on a cluster
        done = subprocess.run(
            sweep("--seeds", "2", "--address", cluster.address, "--storage", shared,
                  "--out", str(tmp_path / "out")),
            capture_output=True,
            text=True,
            timeout=300,
            env=environment(),
            cwd=ROOT,
        )  # fmt: skip
    finally:
        cluster.shutdown()
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "out" / "study" / "sweep.json").read_text())
    assert summary["trials"] == 4 and summary["failed"] == 0
    assert len({r["node_id"] for r in summary["results"]}) == 2, summary["nodes"]
    assert "on 2 Ray node(s)" in (tmp_path / "out" / "study" / "sweep.md").read_text()
    # The same trials, the same numbers, wherever they ran (same machine, same seeds).
    assert per_trial(summary) == per_trial(local_report)
    assert summary["configs"] == local_report["configs"]


def experiment_state(storage: Path) -> str:
    return "".join(p.read_text() for p in storage.glob("tune-*/experiment_state-*.json"))


def finished_trials(storage: Path) -> dict[str, float]:
    """``started_at`` of each trial whose final report Tune has persisted."""
    out = {}
    for result in storage.glob("tune-*/*/result.json"):
        for line in result.read_text().splitlines():
            row = json.loads(line)
            if row.get("final"):
                trial = row["config"]["trial"]
                out[f"{trial['config']} seed {trial['seed']}"] = row["trial_result"]["started_at"]
    return out


def test_a_killed_study_continues_with_the_same_command(tmp_path: Path) -> None:
    args = sweep("--seeds", "1", "--out", str(tmp_path), grid=UNEVEN)
    storage = tmp_path / "study" / "ray"
    driver = subprocess.Popen(
        args, env=environment(), cwd=ROOT, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and driver.poll() is None:
            if finished_trials(storage) and "TERMINATED" in experiment_state(storage):
                break
            time.sleep(0.5)
        else:
            pytest.fail(f"no trial finished in time (driver rc={driver.poll()})")
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)  # the driver and the Ray it started
        driver.wait()
    before = finished_trials(storage)
    assert len(before) >= 1
    # A trial with a checkpoint in the storage at the kill must resume from it, not restart.
    checkpointed = any(storage.glob("tune-*/*n_timesteps_512*/checkpoint_*"))
    assert not (tmp_path / "study" / "sweep.json").exists()  # killed before its report
    done = subprocess.run(
        args, capture_output=True, text=True, timeout=240, env=environment(), cwd=ROOT
    )
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "study" / "sweep.json").read_text())
    assert summary["trials"] == 2 and summary["failed"] == 0
    started = {f"{r['config']} seed {r['seed']}": r["started_at"] for r in summary["results"]}
    for name, stamp in before.items():
        assert started[name] == stamp  # finished before the kill: kept, not rerun
    (long,) = [r for r in summary["results"] if r["n_timesteps"] == 512]
    if checkpointed and "512" not in " ".join(before):
        assert long["resumed_from"] > 0 and long["num_timesteps"] >= 512
