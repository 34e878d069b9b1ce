"""Multi-seed studies on Ray Tune with honest statistics (rliable).

    python -m agents.sweep [--algos sac ppo] [--seeds 5] [--n-timesteps N]
                           [--env-kwargs '{"n_via": [1, 2]}'] [--eval-episodes 100]
                           [--cpus-per-trial 2] [--n-envs 2] [--address HOST:PORT]
                           [--out runs/sweep] [--name study]

A study is a grid of configurations (algorithm × env id × env kwargs × training budget) ×
seeds. Each trial is one ``agents.train`` run followed by ``agents.evaluate`` of its final
model on the same held-out contexts (``HELD_OUT_SEED``) for every trial. Ray Tune runs the
trials: in-process local Ray by default (nothing to set up), or an existing cluster with
``--address`` (``ray start --head`` on the head node, ``ray start --address=HEAD:6379`` on
each worker; every worker needs the project installed, e.g. ``bash scripts/setup.sh`` in a
checkout at the same path, and nothing else).

Results travel through Ray: each trial reports its evaluation (held-out success, each
context's outcome, its learning curve, the node it ran on, its wall time) with
``tune.report`` and its checkpoints through Tune's storage (``--storage``; default
``OUT/NAME/ray`` for local runs). The report is assembled from Tune's ``ResultGrid``, never
from trial folders, so trials of other nodes count like local ones. A multi-node run needs
storage that every node writes and the driver reads: a URI such as
``file:///mnt/nfs/kmpgym`` (a folder mounted on every node) or ``s3://bucket/prefix``.

Restartable: a study whose driver was stopped continues with the same command
(``Tuner.restore``): finished trials are kept, unfinished ones resume from their last
checkpoint (on any node), errored ones are rerun with ``--retry-failed``. A trial that
crashes is reported as failed with the last lines of its log; the others go on.

Aggregation (rliable, Agarwal et al. 2021): per configuration the mean, IQM and median
success rate with 95 % stratified-bootstrap intervals, the probability of improvement
between configurations, and learning curves (IQM success vs env steps with its interval as a
band). Writes ``sweep.json``, ``sweep.md`` and ``learning_curves.png``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agents.common import HELD_OUT_SEED, env_kwargs_json, require_unique

ROOT = Path(__file__).resolve().parents[1]
BOOTSTRAP_REPS = 2000
"""Stratified-bootstrap resamples of the intervals (rliable's default is 50000; 2000 keep a
study report under a second and the interval to about ±0.5 %)."""


# -- the grid ------------------------------------------------------------------------------


def expand_grid(
    algos: list[str],
    env_ids: list[str],
    env_kwargs: dict[str, list[Any]],
    budgets: list[int | None],
    seeds: list[int],
) -> list[dict[str, Any]]:
    """Every configuration × seed as one trial dict; checked before anything runs."""
    from agents.train import ALGOS
    from kmpgym.envs import ENV_IDS

    for algo in algos:
        if algo not in ALGOS:
            raise SystemExit(f"unknown algorithm {algo!r}; use one of {', '.join(ALGOS)}")
    for env_id in env_ids:
        if env_id not in ENV_IDS:
            raise SystemExit(f"unknown env id {env_id!r}; use one of {', '.join(ENV_IDS)}")
    if not isinstance(env_kwargs, dict):
        raise SystemExit(f"--env-kwargs must be a JSON object of lists, got {env_kwargs!r}")
    for key, values in env_kwargs.items():
        if not isinstance(values, list):
            raise SystemExit(f"--env-kwargs {key!r} must map to a list of values, got {values!r}")
        require_unique(f"--env-kwargs {key!r}", values)
    require_unique("--algos", algos)
    require_unique("--env-ids", env_ids)
    require_unique("--n-timesteps", budgets)
    require_unique("seeds", seeds)
    for budget in budgets:
        if budget is not None and budget < 1:
            raise SystemExit(f"--n-timesteps must be >= 1, got {budget}")
    # A pair without hyperparameters would kill its Ray worker: refuse the grid up front.
    import yaml

    from agents.common import HYPERPARAMS

    for algo in algos:
        table = yaml.safe_load((HYPERPARAMS / f"{algo}.yml").read_text()) or {}
        missing = [e for e in env_ids if e not in table]
        if missing:
            raise SystemExit(
                f"agents/hyperparams/{algo}.yml has no entry for {', '.join(missing)}: "
                f"that trial could never run; drop {algo!r} or the id (it has: {', '.join(table)})"
            )
    keys = sorted(env_kwargs)
    kwarg_sets = [
        dict(zip(keys, combo, strict=True))
        for combo in itertools.product(*(env_kwargs[k] for k in keys))
    ]
    trials = []
    for algo, env_id, kw, budget, seed in itertools.product(
        algos, env_ids, kwarg_sets, budgets, seeds
    ):
        config = {"algo": algo, "env_id": env_id, "env_kwargs": kw, "n_timesteps": budget}
        trials.append({**config, "seed": seed, "config": config_name(config)})
    if not trials:
        raise SystemExit("the grid expands to no trial: give at least one value per axis")
    return trials


def config_name(config: dict[str, Any]) -> str:
    """A readable, stable name of a configuration (the same for all its seeds)."""
    kw = ",".join(f"{k}={v}" for k, v in sorted(config["env_kwargs"].items()))
    budget = "default" if config["n_timesteps"] is None else str(config["n_timesteps"])
    env = config["env_id"].split("/")[-1]
    return f"{config['algo']}|{env}|{kw or '-'}|{budget}"


# -- one trial (runs in a Ray worker, on whichever node Tune picked) -------------------------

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
                n_envs=n_envs,
                progress_bar=False,
                verbose=1,
                env_kwargs=trial["env_kwargs"],
                env_id=trial["env_id"],
                on_checkpoint=on_checkpoint,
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
    if found:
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


# -- Ray ---------------------------------------------------------------------------------------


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


# -- statistics ------------------------------------------------------------------------------


def _interval_estimates(scores: dict[str, Any], func: Any, reps: int, seed: int) -> Any:
    """rliable's stratified bootstrap, seeded (reproducible reports)."""
    from rliable import library as rly

    with warnings.catch_warnings():
        # arch (rliable's bootstrap) deprecates the RandomState it is given; same draws.
        warnings.simplefilter("ignore", FutureWarning)
        return rly.get_interval_estimates(
            scores, func, reps=reps, random_state=np.random.RandomState(seed)
        )


def aggregate(
    scores: dict[str, np.ndarray], reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """Per configuration (``scores[name]``: success rates [seeds, tasks]): mean, IQM and
    median with 95 % stratified-bootstrap intervals (rliable). The median is over all runs
    (rliable's ``aggregate_median`` takes the median over tasks of per-task means, which with
    one task is the mean)."""
    from rliable import metrics

    def three(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x), float(np.median(x))])

    point, interval = _interval_estimates(scores, three, reps, seed)
    out: dict[str, dict[str, Any]] = {}
    for name in scores:
        entry: dict[str, Any] = {
            key: {"point": float(point[name][i]), "ci95": [float(v) for v in interval[name][:, i]]}
            for i, key in enumerate(("mean", "iqm", "median"))
        }
        entry["n_seeds"] = int(scores[name].shape[0])
        out[name] = entry
    return out


def probability_of_improvement(
    scores: dict[str, np.ndarray], reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """P(X > Y) for every ordered pair of configurations, with 95 % intervals (rliable)."""
    from rliable import metrics

    pairs = {f"{a} > {b}": (scores[a], scores[b]) for a, b in itertools.permutations(scores, 2)}
    if not pairs:
        return {}
    point, interval = _interval_estimates(pairs, metrics.probability_of_improvement, reps, seed)
    return {
        k: {"point": float(point[k]), "ci95": [float(v) for v in interval[k][:, 0]]} for k in pairs
    }


def learning_curves(results: list[dict[str, Any]], path: Path, reps: int = 500) -> Path | None:
    """IQM success rate per configuration against env steps (left) and against training wall
    seconds (right; the median over seeds of each evaluation's time), with the IQM's interval
    as a band, from the curves the trials reported through Ray."""
    from kmpgym.plots import have_matplotlib, pyplot

    if not have_matplotlib():
        return None
    from rliable import metrics

    curves: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]] = {}
    for r in results:
        curve = r.get("curve") or {}
        if r.get("failed") or not curve.get("timesteps"):
            continue
        wall = curve.get("wall_seconds") or None
        curves.setdefault(r["config"], []).append(
            (
                np.asarray(curve["timesteps"]),
                np.asarray(curve["success"], float),
                None if wall is None else np.asarray(wall, float),
            )
        )
    if not curves:
        return None
    plt = pyplot()
    fig, (ax, ax_wall) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for name, runs in curves.items():
        n = min(len(t) for t, _, _ in runs)
        steps = runs[0][0][:n]
        per_step = np.stack([s[:n] for _, s, _ in runs])  # [seeds, evals]
        point, interval = _interval_estimates(
            {name: per_step},
            lambda x: np.array([metrics.aggregate_iqm(x[:, [j]]) for j in range(x.shape[1])]),
            reps,
            0,
        )
        label = f"{name} ({len(runs)} seeds)"
        ax.plot(steps, 100 * point[name], label=label)
        ax.fill_between(steps, 100 * interval[name][0], 100 * interval[name][1], alpha=0.25)
        walls = [w[:n] for _, _, w in runs if w is not None and len(w) >= n]
        if len(walls) == len(runs):
            seconds = np.median(np.stack(walls), axis=0)
            ax_wall.plot(seconds, 100 * point[name], label=label)
            ax_wall.fill_between(
                seconds, 100 * interval[name][0], 100 * interval[name][1], alpha=0.25
            )
    ax.set(
        xlabel="env steps (decisions)",
        ylabel="IQM success rate (%)",
        ylim=(-2, 102),
        title="IQM over seeds, 95 % stratified-bootstrap band",
    )
    ax_wall.set(xlabel="training wall seconds (median over seeds)", title="against wall time")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    return path


def report(results: list[dict[str, Any]], out: Path) -> dict[str, Any]:
    """Aggregates the trial results into ``sweep.json``, ``sweep.md`` and the curves."""
    ok = [r for r in results if not r.get("failed")]
    failed = [r for r in results if r.get("failed")]
    runs: dict[str, list[list[float]]] = {}
    for r in ok:
        runs.setdefault(r["config"], []).append([r["success_rate"]])
    scores = {k: np.asarray(v, float) for k, v in runs.items()}  # [seeds, 1 task]
    summary = {
        "held_out_seed": HELD_OUT_SEED,
        "trials": len(results),
        "failed": len(failed),
        "failed_logs": [r.get("log") for r in failed],
        "errors": {f"{r['config']} seed {r['seed']}": r.get("error") for r in failed},
        "nodes": sorted({r["node_id"] for r in ok if r.get("node_id")}),
        "configs": aggregate(scores) if scores else {},
        "probability_of_improvement": probability_of_improvement(scores) if scores else {},
        "results": results,
    }
    curves = learning_curves(ok, out / "learning_curves.png")
    summary["learning_curves"] = None if curves is None else str(curves)
    (out / "sweep.json").write_text(json.dumps(summary, indent=2))
    (out / "sweep.md").write_text(markdown(summary) + "\n")
    return summary


def markdown(summary: dict[str, Any]) -> str:
    lines = [
        "| configuration (algo\\|env\\|kwargs\\|budget) | seeds | mean success | IQM | median |",
        "|---|---|---|---|---|",
    ]

    def cell(m: dict[str, Any]) -> str:
        lo, hi = m["ci95"]
        return f"{100 * m['point']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"

    for name, c in summary["configs"].items():
        lines.append(
            f"| {name.replace('|', chr(92) + '|')} | {c['n_seeds']} | {cell(c['mean'])} | "
            f"{cell(c['iqm'])} | {cell(c['median'])} |"
        )
    if summary["probability_of_improvement"]:
        lines += ["", "| probability of improvement | P | 95% CI |", "|---|---|---|"]
        for pair, p in summary["probability_of_improvement"].items():
            lo, hi = p["ci95"]
            lines.append(
                f"| {pair.replace('|', chr(92) + '|')} | {p['point']:.2f} | [{lo:.2f}, {hi:.2f}] |"
            )
    lines.append("")
    nodes = len(summary.get("nodes") or [])
    lines.append(
        f"{summary['trials']} trials on {nodes} Ray node(s), {summary['failed']} failed"
        + "".join(
            f"\n- {name}: {(error or '').splitlines()[0] if error else 'no error recorded'}"
            for name, error in summary.get("errors", {}).items()
        )
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "ppo"])
    parser.add_argument("--env-ids", nargs="+", default=["kmpgym/PushButtonViaSPD-v0"])
    parser.add_argument(
        "--env-kwargs",
        type=env_kwargs_json,
        default={},
        help="JSON dict of lists, e.g. '{\"n_via\": [1, 2]}'",
    )
    parser.add_argument(
        "--n-timesteps",
        type=int,
        nargs="+",
        default=[None],
        help="training budgets (default: the YAML's)",
    )
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1 per configuration")
    parser.add_argument("--eval-episodes", type=int, default=100, help="held-out contexts")
    parser.add_argument("--cpus-per-trial", type=float, default=2.0)
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--address", default=None, help="join a Ray cluster at HOST:PORT")
    parser.add_argument("--out", type=Path, default=Path("runs/sweep"))
    parser.add_argument("--name", default="study")
    parser.add_argument(
        "--storage",
        default=None,
        help="Tune storage for results and checkpoints (default: OUT/NAME/ray); with --address "
        "a URI every node reaches: file:///mnt/nfs/DIR (NFS) or s3://bucket/prefix",
    )
    parser.add_argument(
        "--retry-failed",
        action="store_true",
        help="when continuing a study: rerun its errored trials from scratch",
    )
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    # `not x > 0` also refuses NaN (which passes `x <= 0` and then hangs Ray's scheduler).
    if args.seeds < 1 or args.eval_episodes < 1 or args.n_envs < 1 or not args.cpus_per_trial > 0:
        raise SystemExit("--seeds, --eval-episodes, --n-envs and --cpus-per-trial must be > 0")
    trials = expand_grid(
        args.algos, args.env_ids, args.env_kwargs, args.n_timesteps, list(range(args.seeds))
    )
    if not args.name or args.name in (".", "..") or "/" in args.name or "\\" in args.name:
        raise SystemExit(
            f"--name {args.name!r}: give a plain folder name (it goes under --out {args.out})"
        )
    study = args.out / args.name
    storage = resolve_storage(args.storage, study, args.address)  # refused before anything
    check_storage(storage)
    check_resources(args.cpus_per_trial, args.address)
    t0 = time.perf_counter()
    results = run_study(
        trials,
        study,
        args.eval_episodes,
        args.cpus_per_trial,
        args.n_envs,
        args.address,
        progress=not args.no_progress,
        storage=args.storage,
        retry_failed=args.retry_failed,
    )
    summary = report(results, study)
    print(markdown(summary))
    print(
        f"({(time.perf_counter() - t0) / 60:.1f} min; {study / 'sweep.json'}, {study / 'sweep.md'})"
    )


if __name__ == "__main__":
    main()
