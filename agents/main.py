"""The main job: train with the default hyperparameters, then compare against the baselines.

    python -m agents.main [--task replan|v0] [--algo crossq|sac|...] [--seed 0]
                          [--out runs/main] [--episodes 50] [--n-timesteps N] [--resume]

``--task replan`` (default): CrossQ (SBX) on the closed-loop
``kmpgym/PushButtonReplanSPD-v0`` (one via-SPD point every 0.25 s from what the robot
senses), on the uncertain, fragile family. The checkpoint that scored best on the training
run's 100 evaluation contexts is then evaluated on 200 held-out contexts (seed 20261213, never
seen in training or in the checkpoint selection), with the one-shot methods of that family
(hand-set baseline, bare reproduction, random) and the closed-loop "hold" policy (the prior's
stiffness, never replanned) on the same contexts.

``--task v0``: SAC (SBX, JAX; ``--algo sac`` for Stable-Baselines3's torch SAC) on the
paper's one-shot task ``kmpgym/PushButtonViaSPD-v0`` against the baseline, the reproduction
and a random policy.

``--resume`` continues an interrupted run from its last checkpoint.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from agents.common import ENV_ID, EVAL_SEED, FRAGILE_ID, HELD_OUT_SEED, REPLAN_ID, default_algo
from agents.evaluate import evaluate, markdown
from agents.train import ALGOS, train

TASKS = {"replan": REPLAN_ID, "v0": ENV_ID}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=tuple(TASKS), default="replan")
    parser.add_argument(
        "--algo",
        choices=ALGOS,
        default=None,
        help="default: the id's learner (agents.common.DEFAULT_ALGOS): crossq, sbx_sac (v0)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="default: runs/main[-v0]")
    parser.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="evaluation contexts (default: 200 held-out for replan, 50 for v0)",
    )
    parser.add_argument("--n-timesteps", type=int, default=None)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)
    env_id = TASKS[args.task]
    out = args.out or Path("runs/main" if args.task == "replan" else "runs/main-v0")
    t0 = time.perf_counter()
    summary = train(
        args.algo or default_algo(env_id),
        args.n_timesteps,
        args.seed,
        out / "train",
        resume=args.resume,
        # Closed loop: the best checkpoint is picked on these contexts, so more than one-shot's.
        eval_episodes=100 if args.task == "replan" else 30,
        progress_bar=True,
        env_id=env_id,
        # Closed loop: an evaluation of 100 episodes costs ~4 s; five of them suffice to pick.
        n_evals=5 if args.task == "replan" else 10,
    )
    print(f"trained {summary['num_timesteps']} steps in {summary['train_seconds'] / 60:.1f} min")
    curve = out / "train" / "eval" / "evaluations.npz"
    if args.task == "replan":
        # Held-out contexts: the best checkpoint was picked on the evaluation contexts.
        episodes, seed = args.episodes or 200, HELD_OUT_SEED
        best = out / "train" / "best" / "best_model.zip"
        model = best if best.exists() else Path(summary["model"])
        report = evaluate(
            None,
            {"baseline", "reproduction", "random"},
            episodes,
            seed,
            out / "evaluate",
            evaluations=curve,
            env_id=FRAGILE_ID,
            replan_model=model,
        )
        report["closed_loop_model"] = str(model)
        family = f"{FRAGILE_ID} held-out contexts (closed-loop rows on {REPLAN_ID})"
    else:
        episodes, seed = args.episodes or 50, EVAL_SEED
        report = evaluate(
            Path(summary["model"]),
            {"agent", "baseline", "reproduction", "random"},
            episodes,
            seed,
            out / "evaluate",
            evaluations=curve,
        )
        family = ENV_ID
    report["train"] = summary
    report["total_seconds"] = time.perf_counter() - t0
    (out / "main.json").write_text(json.dumps(report, indent=2))
    print(f"{family}, {episodes} fixed contexts (seed {seed}):")
    print(markdown(report["methods"]))
    print(f"total {report['total_seconds'] / 60:.1f} min; reports in {out}")


if __name__ == "__main__":
    main()
