"""The study's report: learning curves, ``sweep.json`` and ``sweep.md``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.common import HELD_OUT_SEED
from agents.sweep.statistics import aggregate, interval_estimates, probability_of_improvement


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
        point, interval = interval_estimates(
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
