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

Resumable: every trial writes its folder ``OUT/NAME/trials/<trial>/``; a restarted study
skips finished trials (``result.json``) and resumes unfinished ones from their checkpoints.
A trial that crashes is reported as failed with its log path; the others go on.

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
import socket
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agents.common import HELD_OUT_SEED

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
    for key, values in env_kwargs.items():
        if not isinstance(values, list):
            raise SystemExit(f"--env-kwargs {key!r} must map to a list of values, got {values!r}")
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


def trial_folder(study: Path, trial: dict[str, Any]) -> Path:
    safe = trial["config"].replace("|", "_").replace("=", "-").replace(",", "_")
    return study / "trials" / f"{safe}_seed{trial['seed']}"


# -- one trial (runs in a Ray worker) ---------------------------------------------------------


def run_trial(trial: dict[str, Any], study: str, eval_episodes: int, n_envs: int) -> dict[str, Any]:
    """Trains and evaluates one trial in its folder; returns (and stores) its result. A
    finished trial returns its stored result; an unfinished one resumes."""
    folder = trial_folder(Path(study), trial)
    done = folder / "result.json"
    if done.exists():
        return {**json.loads(done.read_text()), "skipped": True}
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "trial.log"
    with open(log, "a") as out:
        stdout, stderr = sys.stdout, sys.stderr
        sys.stdout = sys.stderr = out
        try:
            from agents.evaluate import evaluate
            from agents.train import train

            summary = train(
                trial["algo"],
                trial["n_timesteps"],
                trial["seed"],
                folder / "train",
                resume=True,
                n_envs=n_envs,
                progress_bar=False,
                verbose=1,
                env_kwargs=trial["env_kwargs"],
                env_id=trial["env_id"],
            )
            report = evaluate(
                Path(summary["model"]),
                {"agent"},
                eval_episodes,
                HELD_OUT_SEED,
                folder / "evaluate",
                env_kwargs=trial["env_kwargs"],
                figures=False,
                env_id=trial["env_id"],
            )
        finally:
            sys.stdout, sys.stderr = stdout, stderr
    agent = report["methods"]["agent"]
    result = {
        **trial,
        "success_rate": agent["success_rate"],
        "mean_reward": agent["mean_reward"],
        "train_seconds": summary["train_seconds"],
        "num_timesteps": summary["num_timesteps"],
        "evaluations": str(folder / "train" / "eval" / "evaluations.npz"),
        "log": str(log),
    }
    done.write_text(json.dumps(result, indent=2))
    return result


def _ray_trainable(config: dict[str, Any]) -> None:
    # Trials pin BLAS/torch threads as agents.train does (agents.common sets them on import).
    sys.path.insert(0, str(ROOT))
    from ray import tune

    import agents.common  # noqa: F401

    trial = config["trial"]
    try:
        result = run_trial(trial, config["study"], config["eval_episodes"], config["n_envs"])
        tune.report({"success_rate": result["success_rate"], "failed": False})
    except Exception:
        folder = trial_folder(Path(config["study"]), trial)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "error.txt").write_text(traceback.format_exc())
        tune.report({"success_rate": float("nan"), "failed": True})


# -- Ray ---------------------------------------------------------------------------------------


def check_address(address: str, timeout: float = 5.0) -> None:
    """A clear error, before any trial, when no Ray cluster answers at ``host:port``."""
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


def start_ray(address: str | None) -> None:
    import ray

    env = {"working_dir": None, "env_vars": {"PYTHONPATH": str(ROOT)}}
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


def run_study(
    trials: list[dict[str, Any]],
    out: Path,
    eval_episodes: int,
    cpus_per_trial: float,
    n_envs: int,
    address: str | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Runs the trials on Ray Tune (finished ones are skipped); returns one result per
    trial, failed ones with ``failed`` and their log path."""
    import ray
    from ray import tune

    out.mkdir(parents=True, exist_ok=True)
    pending = [t for t in trials if not (trial_folder(out, t) / "result.json").exists()]
    if pending:
        start_ray(address)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(trials), initial=len(trials) - len(pending), desc="trials")

        class Progress(tune.Callback):  # type: ignore[misc]
            def on_trial_complete(self, *args: Any, **kwargs: Any) -> None:
                if bar is not None:
                    bar.update(1)

            on_trial_error = on_trial_complete

        space = {
            "trial": tune.grid_search(pending),
            "study": str(out.resolve()),
            "eval_episodes": eval_episodes,
            "n_envs": n_envs,
        }
        tuner = tune.Tuner(
            tune.with_resources(_ray_trainable, {"cpu": cpus_per_trial}),
            param_space=space,
            run_config=tune.RunConfig(
                storage_path=str((out / "ray").resolve()),
                name="tune",
                verbose=0,
                callbacks=[Progress()],
                failure_config=tune.FailureConfig(max_failures=0),
            ),
        )
        tuner.fit()
        if bar is not None:
            bar.close()
        ray.shutdown()
    results = []
    for t in trials:
        folder = trial_folder(out, t)
        done = folder / "result.json"
        if done.exists():
            results.append({**json.loads(done.read_text()), "failed": False})
        else:
            log = folder / ("error.txt" if (folder / "error.txt").exists() else "trial.log")
            results.append({**t, "failed": True, "success_rate": None, "log": str(log)})
    return results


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
    as a band, from the trials' evaluation logs."""
    from kmpgym.plots import have_matplotlib, pyplot

    if not have_matplotlib():
        return None
    from rliable import metrics

    curves: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]] = {}
    for r in results:
        log = Path(r.get("evaluations") or "")
        if r.get("failed") or not log.exists():
            continue
        with np.load(log) as f:
            if "successes" in f:
                wall = np.asarray(f["wall_seconds"]) if "wall_seconds" in f else None
                curves.setdefault(r["config"], []).append(
                    (
                        np.asarray(f["timesteps"]),
                        np.asarray(f["successes"], float).mean(axis=1),
                        wall,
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
    lines.append(
        f"{summary['trials']} trials, {summary['failed']} failed"
        + (": " + ", ".join(str(p) for p in summary["failed_logs"]) if summary["failed"] else "")
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "ppo"])
    parser.add_argument("--env-ids", nargs="+", default=["kmpgym/PushButtonViaSPD-v0"])
    parser.add_argument(
        "--env-kwargs",
        type=json.loads,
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
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.eval_episodes < 1 or args.n_envs < 1 or args.cpus_per_trial <= 0:
        raise SystemExit("--seeds, --eval-episodes, --n-envs and --cpus-per-trial must be > 0")
    trials = expand_grid(
        args.algos, args.env_ids, args.env_kwargs, args.n_timesteps, list(range(args.seeds))
    )
    if args.address:
        check_address(args.address)
    study = args.out / args.name
    t0 = time.perf_counter()
    results = run_study(
        trials,
        study,
        args.eval_episodes,
        args.cpus_per_trial,
        args.n_envs,
        args.address,
        progress=not args.no_progress,
    )
    summary = report(results, study)
    print(markdown(summary))
    print(
        f"({(time.perf_counter() - t0) / 60:.1f} min; {study / 'sweep.json'}, {study / 'sweep.md'})"
    )


if __name__ == "__main__":
    main()
