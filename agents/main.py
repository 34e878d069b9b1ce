"""The main job: train with the default hyperparameters, then compare against the baseline.

    python -m agents.main [--algo sac] [--seed 0] [--out runs/main] [--episodes 50]

Trains on ``kmpgym/PushButtonViaSPD-v0`` (budget from ``agents/hyperparams/<algo>.yml``),
then evaluates the agent, the hand-set baseline, the bare reproduction and a random policy on
the same fixed evaluation contexts and prints the table. ``--resume`` continues a run.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from agents.common import EVAL_SEED
from agents.evaluate import evaluate, markdown
from agents.train import ALGOS, train


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=ALGOS, default="sac")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/main"))
    parser.add_argument("--episodes", type=int, default=50, help="evaluation contexts")
    parser.add_argument("--n-timesteps", type=int, default=None)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    summary = train(
        args.algo,
        args.n_timesteps,
        args.seed,
        args.out / "train",
        resume=args.resume,
        progress_bar=True,
    )
    print(f"trained {summary['num_timesteps']} steps in {summary['train_seconds'] / 60:.1f} min")
    report = evaluate(
        Path(summary["model"]),
        {"agent", "baseline", "reproduction", "random"},
        args.episodes,
        EVAL_SEED,
        args.out / "evaluate",
        evaluations=args.out / "train" / "eval" / "evaluations.npz",
    )
    report["train"] = summary
    report["total_seconds"] = time.perf_counter() - t0
    (args.out / "main.json").write_text(json.dumps(report, indent=2))
    print(f"kmpgym/PushButtonViaSPD-v0, {args.episodes} fixed evaluation contexts:")
    print(markdown(report["methods"]))
    print(f"total {report['total_seconds'] / 60:.1f} min; reports in {args.out}")


if __name__ == "__main__":
    main()
