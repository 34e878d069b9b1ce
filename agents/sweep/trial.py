"""One trial: an ``agents.train`` run and the evaluation of its model, in a Ray worker on
whichever node Tune picked; its checkpoints packed for Tune's storage."""

from __future__ import annotations

import shutil
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.common import HELD_OUT_SEED

ROOT = Path(__file__).resolve().parents[2]
"""The checkout (Ray workers import ``agents`` from it)."""
CHECKPOINT_FILES = ("monitor", "eval", "trial.log")
"""What a trial's Tune checkpoint holds besides its newest model checkpoint: the logs that a
resumed run appends to."""


def run_trial(
    trial: dict[str, Any],
    work: Path,
    eval_episodes: int,
    n_envs: int,
    on_checkpoint: Any = None,
) -> dict[str, Any]:
    """Trains (resuming what ``work`` holds) and evaluates one trial in the node-local folder
    ``work``; returns its result: the held-out success, each context's outcome, the learning
    curve, the node it ran on and its wall time. Nothing is read back from disk by the
    driver: the result travels through Ray."""
    import ray

    from agents.evaluate import evaluate
    from agents.train import train

    started = time.time()
    work.mkdir(parents=True, exist_ok=True)
    log = work / "trial.log"
    with open(log, "a") as out:
        stdout, stderr = sys.stdout, sys.stderr
        sys.stdout = sys.stderr = out
        try:
            summary = train(
                trial["algo"],
                trial["n_timesteps"],
                trial["seed"],
                work / "train",
                resume=(work / "train" / "checkpoints").exists(),
                n_envs=None if trial["algo"] == "dagger" else n_envs,  # one env, its teacher
                progress_bar=False,
                verbose=1,
                env_kwargs=trial["env_kwargs"],
                env_id=trial["env_id"],
                on_checkpoint=on_checkpoint,
                hyperparams=trial.get("hyperparams"),
            )
            report = evaluate(
                Path(summary["model"]),
                {"agent"},
                eval_episodes,
                HELD_OUT_SEED,
                work / "evaluate",
                env_kwargs=trial["env_kwargs"],
                figures=False,
                env_id=trial["env_id"],
            )
        finally:
            sys.stdout, sys.stderr = stdout, stderr
    agent = report["methods"]["agent"]
    curve: dict[str, list[float]] = {"timesteps": [], "success": [], "wall_seconds": []}
    npz = work / "train" / "eval" / "evaluations.npz"
    if npz.exists():
        with np.load(npz) as f:
            if "successes" in f:
                curve["timesteps"] = [int(v) for v in f["timesteps"]]
                curve["success"] = [float(v) for v in np.asarray(f["successes"], float).mean(1)]
                if "wall_seconds" in f:
                    curve["wall_seconds"] = [float(v) for v in f["wall_seconds"]]
    node = ray.get_runtime_context().get_node_id() if ray.is_initialized() else None
    return {
        **trial,
        "success_rate": agent["success_rate"],
        "mean_reward": agent["mean_reward"],
        "per_context": [
            {"is_success": e["is_success"], "peak_force": e["peak_force"], "reward": e["reward"]}
            for e in agent["episodes"]
        ],
        "curve": curve,
        "train_seconds": summary["train_seconds"],
        "num_timesteps": summary["num_timesteps"],
        "resumed_from": summary["resumed_from"],  # > 0: continued from a Tune checkpoint
        "node_id": node,
        "hostname": socket.gethostname(),
        "started_at": started,
        "wall_seconds": time.time() - started,
    }


def _pack_checkpoint(work: Path, into: Path) -> None:
    """The newest model checkpoint (zip, replay buffer, env streams) and the logs of
    ``work`` into ``into``: everything a resumed trial needs, on any node."""
    from agents.persistence import checkpoints

    found = checkpoints(work / "train" / "checkpoints")
    if not found and any((work / "train" / "checkpoints").glob("round_*.json")):
        # DAgger: every round is the dataset the next ones refit on (a few MB each).
        shutil.copytree(work / "train" / "checkpoints", into / "train" / "checkpoints")
    elif found:
        steps = found[0][1]
        target = into / "train" / "checkpoints"
        target.mkdir(parents=True)
        for path in (work / "train" / "checkpoints").glob(f"*_{steps}_steps.*"):
            shutil.copy2(path, target / path.name)
    for name in CHECKPOINT_FILES:
        src = (work / name) if name == "trial.log" else (work / "train" / name)
        dst = (into / name) if name == "trial.log" else (into / "train" / name)
        if src.is_dir():
            shutil.copytree(src, dst)
        elif src.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)


def _log_tail(log: Path, lines: int = 40) -> str:
    return "\n".join(log.read_text(errors="replace").splitlines()[-lines:]) if log.exists() else ""


def _ray_trainable(config: dict[str, Any]) -> None:
    # Trials pin BLAS/torch threads as agents.train does (agents.common sets them on import).
    sys.path.insert(0, str(ROOT))
    import tempfile

    from ray import tune

    import agents.common  # noqa: F401

    trial = config["trial"]
    work = Path(tempfile.mkdtemp(prefix="kmpgym-trial-"))
    restored = tune.get_checkpoint()
    if restored is not None:  # resumed by Tune (maybe on another node): continue from it
        with restored.as_directory() as folder:
            shutil.copytree(folder, work, dirs_exist_ok=True)

    def report_checkpoint(steps: int) -> None:
        with tempfile.TemporaryDirectory() as folder:
            _pack_checkpoint(work, Path(folder))
            tune.report(
                {"trial_timesteps": steps, "final": False},
                checkpoint=tune.Checkpoint.from_directory(folder),
            )

    try:
        result = run_trial(
            trial, work, config["eval_episodes"], config["n_envs"], report_checkpoint
        )
    except Exception as e:
        # A builtin type: Ray re-raises it in the driver, which may not import our classes.
        raise RuntimeError(
            f"trial {trial['config']} seed {trial['seed']} failed: {type(e).__name__}: {e}\n"
            f"--- the last lines of its log ---\n{_log_tail(work / 'trial.log')}"
        ) from e
    # Under one key of its own, beside the keys Tune adds to every result; the trial's own
    # fields come back with its config.
    own = {k: v for k, v in result.items() if k not in trial}
    tune.report({"final": True, "trial_result": own})
    shutil.rmtree(work, ignore_errors=True)
