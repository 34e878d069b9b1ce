"""Reproduction and the hand-set via-point baseline on the push-button task.

    python -m agents.baseline [--contexts N] [--seed S] [--out DIR] [--video]

Runs both methods on the nominal context and on N seeded random contexts (button within
±3 cm, required force 6–30 N), prints a success table, writes ``DIR/baseline.json`` and the
Figs. 9–10 style plot ``DIR/push_button_nominal.png``; ``--video`` adds headless MP4s.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from kmpgym.sim.scene import TaskContext
from kmpgym.task import (
    BASELINE_VIA_POINTS,
    SAFETY_FORCE_LIMIT,
    PushButtonTask,
    run_baseline,
    run_reproduction,
    sample_context,
)

METHODS = {"reproduction": run_reproduction, "baseline": run_baseline}
METHOD_VIA_POINTS = {"reproduction": (), "baseline": BASELINE_VIA_POINTS}


def evaluate(n_contexts: int, seed: int) -> dict[str, object]:
    """Outcomes of both methods on the nominal and ``n_contexts`` random contexts."""
    rng = np.random.default_rng(seed)
    contexts = [TaskContext()] + [sample_context(rng) for _ in range(n_contexts)]
    prior = PushButtonTask().prior
    # One task (simulation) per context: the executions of a method run in parallel threads.
    tasks = [PushButtonTask(prior, ctx) for ctx in contexts]
    results: dict[str, list[dict[str, object]]] = {name: [] for name in METHODS}
    for name, points in METHOD_VIA_POINTS.items():
        attempts = PushButtonTask.attempt_many(tasks, [points] * len(tasks))
        for ctx, a in zip(contexts, attempts, strict=True):
            results[name].append(
                {
                    "button_pos": list(ctx.button_pos),
                    "required_force": ctx.required_force,
                    "success": a.success,
                    **a.state.as_dict(),
                }
            )
    summary = {
        name: {
            "nominal_success": rows[0]["success"],
            "success_rate": float(np.mean([r["success"] for r in rows[1:]]))
            if n_contexts
            else None,
            "contexts": rows,
        }
        for name, rows in results.items()
    }
    return {
        "seed": seed,
        "n_contexts": n_contexts,
        "safety_force_limit": SAFETY_FORCE_LIMIT,
        **summary,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contexts", type=int, default=20, help="random contexts (default 20)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/baseline"))
    parser.add_argument("--video", action="store_true", help="write MP4s of the nominal runs")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    report = evaluate(args.contexts, args.seed)
    elapsed = time.perf_counter() - t0
    (args.out / "baseline.json").write_text(json.dumps(report, indent=2))

    print(f"push-button, nominal context + {args.contexts} random contexts (seed {args.seed})")
    print("| method | nominal | success rate | mean peak force (N) | mean max travel (mm) |")
    print("|---|---|---|---|---|")
    for name in METHODS:
        r = report[name]
        rows = r["contexts"]  # type: ignore[index]
        rate = r["success_rate"]  # type: ignore[index]
        rate_s = "-" if rate is None else f"{100 * rate:.0f}%"
        print(
            f"| {name} | {'pressed' if r['nominal_success'] else 'failed'} | {rate_s} | "  # type: ignore[index]
            f"{np.mean([x['peak_force'] for x in rows]):.1f} | "
            f"{1e3 * np.mean([x['max_travel'] for x in rows]):.1f} |"
        )
    print(f"({elapsed:.1f} s; results in {args.out / 'baseline.json'})")

    task = PushButtonTask()
    nominal = {name: m(task, record=True) for name, m in METHODS.items()}
    from kmpgym.plots import have_matplotlib, plot_push_button

    if have_matplotlib():
        fig = plot_push_button(
            nominal,
            args.out / "push_button_nominal.png",
            f"nominal context: {task.context.required_force:.0f} N to press",
            {"reproduction": [], "baseline": list(BASELINE_VIA_POINTS)},
            task.context.required_force,
            SAFETY_FORCE_LIMIT,
        )
        print(f"figure: {fig}")
    else:
        print("matplotlib not installed: no figure (pip install 'kmpgym[plot]')")
    if args.video:
        from kmpgym.render import render_frames, save_mp4

        for name, attempt in nominal.items():
            assert attempt.traces is not None
            path = save_mp4(render_frames(task.sim.model, attempt.traces), args.out / f"{name}.mp4")
            print(f"video: {path}")


if __name__ == "__main__":
    main()
