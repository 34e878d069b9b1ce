"""``python -m agents.sweep``: the command line of a study."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from agents.common import env_kwargs_json
from agents.sweep.cluster import check_resources, check_storage, resolve_storage, run_study
from agents.sweep.grid import expand_grid
from agents.sweep.report import markdown, report

DESCRIPTION = "Multi-seed studies on Ray Tune with honest statistics (rliable)."


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description="Multi-seed studies on Ray Tune with honest statistics (rliable)."
    )
    parser.add_argument("--algos", nargs="+", default=["sac", "ppo"])
    parser.add_argument("--env-ids", nargs="+", default=["kmpgym/PushButtonViaSPD-v0"])
    parser.add_argument(
        "--env-kwargs",
        type=env_kwargs_json,
        default={},
        help="JSON dict of lists, e.g. '{\"n_via\": [1, 2]}'",
    )
    parser.add_argument(
        "--hyperparams",
        type=env_kwargs_json,
        default={},
        help="JSON dict of lists overriding the YAML entries, e.g. '{\"gradient_steps\": [4, 8]}'",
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
        args.algos,
        args.env_ids,
        args.env_kwargs,
        args.n_timesteps,
        list(range(args.seeds)),
        hyperparams=args.hyperparams,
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
