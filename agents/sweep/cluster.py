"""Ray: the cluster (address, probe, resources), Tune's storage, the study's identity and
the run of its trials (restartable), and the results read from Tune's ``ResultGrid``."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

from agents.sweep.trial import ROOT, _ray_trainable


def check_address(address: str, timeout: float = 5.0) -> None:
    """A clear error, before any trial, when nothing answers at ``host:port``."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise SystemExit(f"--address must be HOST:PORT (e.g. 10.0.0.5:6379), got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as e:
        raise SystemExit(
            f"no Ray cluster answers at {address} ({e}); start one with `ray start --head` "
            "on the head node, or leave --address out to run locally"
        ) from e


PROBE = """
import json, ray
ray.init(address={address!r}, log_to_driver=False, configure_logging=False)
cpus = [n["Resources"].get("CPU", 0) for n in ray.nodes() if n["Alive"]]
print(json.dumps({{"nodes": len(cpus), "max_node_cpus": max(cpus, default=0)}}))
"""


def probe_cluster(address: str, timeout: float = 60.0) -> dict[str, Any]:
    """Joins the cluster at ``address`` in a child process (a Ray handshake that cannot hang
    this one: a port where something other than Ray answers leaves ``ray.init`` waiting);
    returns its live nodes and the most CPUs one node has."""
    check_address(address)
    code = PROBE.format(address=address)
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired as e:
        raise SystemExit(
            f"something answers at {address}, but no Ray handshake completed within "
            f"{timeout:.0f} s: is it the GCS port of `ray start --head` (default 6379), not "
            "the dashboard's?"
        ) from e
    lines = out.stdout.strip().splitlines()
    if out.returncode != 0 or not lines:
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"cannot join the Ray cluster at {address}: {tail}")
    return dict(json.loads(lines[-1]))


def check_resources(cpus_per_trial: float, address: str | None) -> None:
    """Every trial must fit on one node: otherwise Ray waits for resources forever."""
    if address:
        info = probe_cluster(address)
        most, where = float(info["max_node_cpus"]), f"the largest node of {address}"
    else:
        most, where = float(os.cpu_count() or 1), "this machine"
    if cpus_per_trial > most:
        raise SystemExit(
            f"--cpus-per-trial {cpus_per_trial:g} exceeds the {most:g} CPUs of {where}: no "
            f"trial could ever start; use --cpus-per-trial {most:g} or less"
        )


URI_SCHEMES = ("file://", "s3://", "gs://", "abfs://", "hdfs://")


def resolve_storage(storage: str | None, study: Path, address: str | None) -> str:
    """Tune's ``storage_path``: where every trial's results and checkpoints go.

    Local runs default to ``STUDY/ray``. A multi-node run needs storage that every node
    writes to and the driver reads (Ray does not copy trial folders to the head): a URI, e.g.
    ``file:///mnt/nfs/kmpgym`` for a folder mounted on every node (NFS) or ``s3://bucket/x``;
    a plain path is refused, because on another node it names another disk."""
    if storage is None and not address:
        return str((study / "ray").resolve())
    if storage is not None and not storage.strip():
        raise SystemExit("--storage is empty: give a folder or a URI such as file:///mnt/nfs/x")
    if storage is not None and storage.startswith(URI_SCHEMES):
        if not storage.split("://", 1)[1].strip("/"):
            raise SystemExit(f"--storage {storage!r} names no folder or bucket")
        return storage
    if storage is not None and storage.rstrip(":/") == "file":
        raise SystemExit(f"--storage {storage!r} names no folder: use file:///path/to/folder")
    if storage is not None and "://" in storage:
        raise SystemExit(f"--storage {storage!r}: unsupported scheme; use one of {URI_SCHEMES}")
    if address:
        raise SystemExit(
            "--address needs --storage that every node can write and the driver can read: "
            "Ray does not copy trial results to the head node. Pass shared storage as a URI, "
            "e.g. --storage file:///mnt/nfs/kmpgym (a folder mounted on every node) or "
            "--storage s3://bucket/prefix"
            + (f"; {storage!r} is a plain local path" if storage else "")
        )
    return str(Path(storage or "").resolve())


def start_ray(address: str | None) -> None:
    import ray

    # Workers import agents from this checkout (and whatever the caller's PYTHONPATH adds).
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    env = {"working_dir": None, "env_vars": {"PYTHONPATH": path}}
    if address:
        check_address(address)
        ray.init(address=address, runtime_env=env, log_to_driver=False)
    else:
        ray.init(
            num_cpus=os.cpu_count() or 1,
            include_dashboard=False,
            runtime_env=env,
            log_to_driver=False,
            configure_logging=False,
        )


EXPERIMENT = "tune"
"""The prefix of a Tune experiment's folder inside the storage (``tune-<study id>``)."""


def _trainable(cpus_per_trial: float) -> Any:
    from ray import tune

    return tune.with_resources(_ray_trainable, {"cpu": cpus_per_trial})


def study_identity(trials: list[dict[str, Any]], eval_episodes: int, n_envs: int) -> str:
    """A study is its grid and the arguments every trial runs with: 12 hex digits of their
    hash. Two studies share a Tune experiment only if they are the same study."""
    import hashlib

    blob = json.dumps(
        {"trials": trials, "eval_episodes": eval_episodes, "n_envs": n_envs}, sort_keys=True
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def experiment_name(identity: str) -> str:
    return f"{EXPERIMENT}-{identity}"


def experiment_path(storage: str, identity: str) -> str:
    """The study's own Tune experiment inside ``storage`` (studies sharing a storage root,
    as on a cluster's NFS, never restore each other's)."""
    return storage.rstrip("/") + "/" + experiment_name(identity)


def check_same_grid(
    study: Path, trials: list[dict[str, Any]], eval_episodes: int | None = None, n_envs: int = 2
) -> None:
    """A study folder holds one study: a restarted one must ask for the same trials and the
    same evaluation and env settings (else a rerun would silently keep the old results)."""
    grid = study / "grid.json"
    settings = {"eval_episodes": eval_episodes, "n_envs": n_envs}
    if grid.exists():
        old = json.loads(grid.read_text())
        old_trials = old["trials"] if isinstance(old, dict) else old
        old_settings = old.get("settings", settings) if isinstance(old, dict) else settings
        if old_trials != trials or old_settings != settings:
            what = "another grid" if old_trials != trials else f"other settings ({old_settings})"
            raise SystemExit(
                f"{study} holds a study of {what}; rerun it with the same arguments, or give "
                "this one its own --name"
            )
    else:
        study.mkdir(parents=True, exist_ok=True)
        grid.write_text(json.dumps({"trials": trials, "settings": settings}, indent=2))


def check_storage(storage: str, timeout: float = 20.0) -> None:
    """A storage URI must be usable before Ray starts: a probe folder is created and removed
    there by a child process within ``timeout`` s (an unreachable bucket, missing
    credentials or no network otherwise hang Tune with no output)."""
    import subprocess

    if not storage.startswith(URI_SCHEMES) or storage.startswith("file://"):
        return
    probe = (
        "import sys, pyarrow.fs as f\n"
        "fs, path = f.FileSystem.from_uri(sys.argv[1])\n"
        "p = path.rstrip('/') + '/.kmpgym-probe'\n"
        "fs.create_dir(p, recursive=True); fs.delete_dir(p)\n"
    )
    try:
        out = subprocess.run(
            [sys.executable, "-c", probe, storage],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired:
        raise SystemExit(
            f"--storage {storage}: no answer within {timeout:g} s (no network, or the bucket "
            "is unreachable from here); use storage every node and this machine reach, e.g. "
            "file:///mnt/nfs/kmpgym, or check the credentials"
        ) from None
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise SystemExit(f"--storage {storage}: not usable from here ({last})")


def run_study(
    trials: list[dict[str, Any]],
    out: Path,
    eval_episodes: int,
    cpus_per_trial: float,
    n_envs: int,
    address: str | None = None,
    progress: bool = True,
    storage: str | None = None,
    retry_failed: bool = False,
) -> list[dict[str, Any]]:
    """Runs the trials on Ray Tune and returns one result per trial (in ``trials``' order),
    assembled from Tune's ``ResultGrid``: every trial reports its evaluation through
    ``tune.report`` and its checkpoints through Tune's storage, so trials on other nodes
    count like local ones. A study whose driver was stopped continues with the same call
    (``Tuner.restore``): finished trials are kept, unfinished ones resume from their last
    checkpoint, errored ones are rerun from scratch with ``retry_failed``. A failed trial's
    result has ``failed`` and its error with the last lines of its log."""
    import ray
    from ray import tune
    from ray.tune.logger import JsonLoggerCallback

    storage = resolve_storage(storage, out, address)
    check_same_grid(out, trials, eval_episodes, n_envs)
    identity = study_identity(trials, eval_episodes, n_envs)
    os.environ.setdefault("TUNE_GLOBAL_CHECKPOINT_S", "2")  # restartable soon after a kill
    # Keeping one checkpoint per trial forces a state snapshot per checkpoint: expected here.
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    # Tune's CSV/TensorBoard loggers choke on the per-context lists: keep its JSON log only
    # (each trial's results, one line per report, in the storage).
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    start_ray(address)
    try:
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(trials), desc="trials")

        class Progress(tune.Callback):  # type: ignore[misc]
            def on_trial_complete(self, *args: Any, **kwargs: Any) -> None:
                if bar is not None:
                    bar.update(1)

            on_trial_error = on_trial_complete

        path = experiment_path(storage, identity)
        trainable = _trainable(cpus_per_trial)
        if tune.Tuner.can_restore(path):
            tuner = tune.Tuner.restore(
                path, trainable, resume_unfinished=True, restart_errored=retry_failed
            )
        else:
            space = {
                "trial": tune.grid_search(trials),
                "eval_episodes": eval_episodes,
                "n_envs": n_envs,
            }
            tuner = tune.Tuner(
                trainable,
                param_space=space,
                run_config=tune.RunConfig(
                    storage_path=storage,
                    name=experiment_name(identity),
                    verbose=0,
                    callbacks=[Progress(), JsonLoggerCallback()],
                    failure_config=tune.FailureConfig(max_failures=0),
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
                ),
            )
        grid = tuner.fit()
        if bar is not None:
            bar.close()
        return results_of(grid, trials)
    finally:
        ray.shutdown()


def results_of(grid: Any, trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One result per trial from a ``ResultGrid``: the final report of a finished trial, the
    error (with its log's tail) of a failed or unfinished one."""
    by_key: dict[tuple[str, int], dict[str, Any]] = {}
    for result in grid:
        trial = (result.config or {}).get("trial")
        if trial is None:
            continue
        metrics = result.metrics or {}
        key = (trial["config"], trial["seed"])
        if result.error is None and metrics.get("final"):
            by_key[key] = {**trial, **metrics["trial_result"], "failed": False}
        else:
            error = str(result.error) if result.error is not None else "did not finish"
            by_key[key] = {
                **trial,
                "failed": True,
                "success_rate": None,
                "error": error[-4000:],
                "log": str(result.path),
            }
    out = []
    for t in trials:
        missing = {**t, "failed": True, "success_rate": None, "error": "not run", "log": None}
        out.append(by_key.get((t["config"], t["seed"]), missing))
    return out
