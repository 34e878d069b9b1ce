"""The tilted family's comparison: full SPD stiffness against per-axis gains.

    python -m agents.tilted [--runs runs/closed-full runs/closed-diagonal ...]
                            [--sweep runs/tilted/study/sweep.json]
                            [--optimize-full runs/optimize_full/optimize.json]
                            [--optimize-diagonal runs/optimize_diagonal/optimize.json]
                            [--figure-runs runs/closed-full runs/closed-diagonal]
                            [--family tilted|tilted-v0|noisy-axis] [--contexts 400]
                            [--grid-report GRID.json STRUCTURED.json ...]
                            [--rule-report RULE.json CONSTANT.json ...]
                            [--spring-controller [FAMILY]]
                            [--out runs/tilted/report]

Assembles one table on the same held-out contexts (``HELD_OUT_SEED``; context ``i`` reset
with the seed ``HELD_OUT_SEED + i``, so every row sees the same perception of it): the
final models of ``agents.train`` runs (``--runs``, each evaluated here with the env id and
env kwargs it was trained with), the rows of an ``agents.sweep`` study, the CMA-ES oracle
and blind rows of ``agents.optimize`` for both action sets, and three rows evaluated here on
the one-shot env: the prior, the paper's hand-set via-points, and the same via-points turned
to the perceived axis (stiff along it, compliant across it). Success rates with 95 % Wilson
intervals. ``--spring-controller`` adds the sensed-spring press controller's rows (the
zero action of ``kmpgym/PushButtonTiltedReplanSPD-v4`` in each action set: full SPD and
per-axis gains in the task frame, per-axis gains in world axes; on the id's own family or on
``FAMILY``, e.g. ``tilted-noisy-axis-over-time``). With two closed-loop runs
(``--figure-runs FULL DIAGONAL``), draws one held-out button executed by each
(``tilted_episode.png``): the path and the stiffness ellipses in the plane of the tilt, and
the force along and across the true axis against time with their
limits. Writes ``tilted.json``, ``tilted.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import HELD_OUT_SEED, evaluation_contexts, wilson_interval
from agents.evaluate import failure_counts, load_model, run_method
from kmpgym import envs
from kmpgym.sim.scene import rotation_from_z
from kmpgym.task.attempts import SIDE_LOAD_WINDOW
from kmpgym.task.hand_set import BASELINE_VIA_POINTS
from kmpgym.task.prior import ViaPoint

ONE_SHOT = envs.TILTED_VIA_SPD_ID
CLOSED_LOOP = envs.TILTED_REPLAN_SPD_ID
FAMILY_IDS = {
    "tilted": (envs.TILTED_VIA_SPD_ID, envs.TILTED_REPLAN_SPD_ID),
    "tilted-v0": (envs.TILTED_VIA_SPD_V0_ID, envs.TILTED_REPLAN_SPD_V0_ID),
    "noisy-axis": (envs.NOISY_AXIS_VIA_SPD_ID, envs.NOISY_AXIS_REPLAN_SPD_ID),
    "tilted-v2": (envs.TILTED_VIA_SPD_ID, envs.TILTED_REPLAN_SPD_V2_ID),
}
"""``--family`` → (one-shot id, closed-loop id) of the table."""
ALONG, ACROSS = (1500.0, 900.0), 200.0
"""N/m of the hand-set via-points turned to the perceived axis: the paper's stiffening along
the task direction (1500 before contact, 900 at the end) and its 200 N/m across it."""


def axis_via_points(axis: np.ndarray) -> list[ViaPoint]:
    """The paper's two hand-set via-points with their stiffening turned from z to ``axis``
    (the perceived axis): R diag(200, 200, k) Rᵀ at the same phases."""
    r = rotation_from_z(np.asarray(axis, float))
    return [
        ViaPoint(v.phase, r @ np.diag([ACROSS, ACROSS, k]) @ r.T)
        for v, k in zip(BASELINE_VIA_POINTS, ALONG, strict=True)
    ]


def row(successes: list[bool], **extra: Any) -> dict[str, Any]:
    k, n = int(sum(successes)), len(successes)
    lo, hi = wilson_interval(k, n)
    extra = {key: value for key, value in extra.items() if value is not None}  # not measured
    return {"success_rate": k / n, "success_ci95": [lo, hi], "n_contexts": n, **extra}


def hand_set_rows(n: int, one_shot: str = ONE_SHOT) -> dict[str, dict[str, Any]]:
    """The prior, the paper's via-points and the axis-turned via-points on ``n`` held-out
    contexts of the one-shot env (full SPD execution)."""
    env: Any = gym.make(one_shot)
    contexts = evaluation_contexts(n, HELD_OUT_SEED, env.unwrapped.contexts)
    methods = {
        "prior (no via-points)": lambda e, _o: e.unwrapped.step_via_points([]),
        "hand-set via-points (paper, along z)": lambda e, _o: e.unwrapped.step_via_points(
            list(BASELINE_VIA_POINTS)
        ),
        "hand-set via-points turned to the perceived axis": lambda e, _o: (
            e.unwrapped.step_via_points(axis_via_points(e.unwrapped.perception.axis))
        ),
    }
    out = {}
    for name, act in methods.items():
        result = run_method(env, contexts, act, HELD_OUT_SEED)
        out[name] = row([r["is_success"] for r in result["episodes"]], method="hand-set")
    env.close()
    return out


def grid_oracle_rows(n: int, one_shot: str) -> dict[str, dict[str, Any]]:
    """The fine-grid oracles of :mod:`agents.grid_oracle` (every action set and frame) on
    the first ``n`` held-out episodes."""
    from agents.grid_oracle import SETS, grid_oracle

    rows = grid_oracle(one_shot, n, list(SETS), seed=HELD_OUT_SEED)
    return {
        f"grid oracle (true episode), {name}": {
            **{k: v for k, v in r.items() if k != "solved"},
            "method": "oracle",
        }
        for name, r in rows.items()
    }


SPRING_ACTION_SETS = (("full", "task"), ("diagonal", "task"), ("diagonal", "world"))
"""The action sets the sensed-spring controller is executed in (per-axis gains execute its
target projected onto the diagonal of their frame)."""


def spring_rows(n: int, family: str | None = None) -> dict[str, dict[str, Any]]:
    """The zero action of :data:`~kmpgym.envs.TILTED_REPLAN_SPD_V4_ID` (its sensed-spring
    press controller) in each of :data:`SPRING_ACTION_SETS` on ``n`` held-out contexts, with
    the failure kinds of the unsolved ones."""
    env_id = envs.TILTED_REPLAN_SPD_V4_ID
    base = dict(envs.TILTED_REPLAN_V4_KWARGS["action"])
    out = {}
    for structure, frame in SPRING_ACTION_SETS:
        kwargs: dict[str, Any] = {"action": {**base, "structure": structure, "frame": frame}}
        if family is not None:
            kwargs["family"] = family
        env: Any = gym.make(env_id, **kwargs)
        contexts = evaluation_contexts(n, HELD_OUT_SEED, env.unwrapped.contexts)
        zero = np.zeros(env.action_space.shape, np.float32)

        def act(e: Any, _obs: np.ndarray, action: np.ndarray = zero) -> Any:
            return e.step(action)

        result = run_method(env, contexts, act, HELD_OUT_SEED)
        task = env.unwrapped.task
        env.close()
        episodes = result["episodes"]
        kinds = failure_counts(episodes, task)
        where = f", {family}" if family else ""
        name = f"sensed-spring controller (v4 zero action{where}), {structure}-{frame}"
        out[name] = row(
            [bool(r["is_success"]) for r in episodes], method="hand-written", failures=kinds
        )
    return out


DRAW_FIELDS = ("position_range", "force_range", "tilt_range", "position_noise", "axis_noise")
"""The family fields that decide the buttons and the perception context ``i`` of a seed
draws (with the guide): rows that agree on them are on the same episodes, whatever the
skill's input or the action (the tilted v1-v4 ids, one-shot or closed loop)."""


def draws(env_id: str, env_kwargs: dict[str, Any]) -> tuple[Any, ...]:
    """What decides the held-out episodes of ``env_id`` with ``env_kwargs``
    (:data:`DRAW_FIELDS` and the guide of its family)."""
    env: Any = gym.make(env_id, **env_kwargs)
    family = env.unwrapped.family
    env.close()
    return (*(getattr(family, name) for name in DRAW_FIELDS), family.guide)


def report_rows(path: Path, env_id: str, kind: str) -> dict[str, dict[str, Any]]:
    """Rows of an ``agents.grid_oracle`` (``kind="grid"``) or ``agents.feedback_rule``
    (``kind="rule"``) report, refused (one line) when its episodes are not this table's:
    another family's buttons or perception (:func:`draws`; any id of the same family
    joins, e.g. a rule report made on ``kmpgym/PushButtonTiltedReplanSPD-v4`` in the v1
    family's table)."""
    try:
        report = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"{path}: not a readable report ({e})") from None
    if not isinstance(report, dict) or "env_id" not in report:
        raise SystemExit(f"{path}: not an agents.grid_oracle or agents.feedback_rule report")
    made_on = report["env_id"]
    if made_on not in gym.registry:
        raise SystemExit(f"{path} was made on {made_on}, which is not a registered id here")
    if draws(made_on, report.get("env_kwargs") or {}) != draws(env_id, {}):
        raise SystemExit(
            f"{path} was made on {made_on} (env kwargs {report.get('env_kwargs') or {}}), whose "
            f"buttons and perception differ from this table's {env_id}"
        )
    if kind == "grid":
        # agents.structured_oracle writes the same rows, with its search budget beside them.
        label = "structured CMA-ES oracle" if "budget" in report else "grid oracle"
        return {
            f"{label} (true episode), {name}": {
                **{k: v for k, v in r.items() if k != "solved"},
                "method": "oracle",
            }
            for name, r in report["rows"].items()
        }
    solved = report["solved"]
    failures = (report.get("held_out") or {}).get("failures")  # reports since 2026-12-18
    if report.get("kind") == "constant":  # agents.feedback_rule --rule constant
        return {f"constant target {report['rule']}": row(solved, method="blind", failures=failures)}
    if report.get("kind") == "zero":  # the env's own zero action (v3/v4: its controller)
        return {f"zero action of {made_on}": row(solved, method="hand-written", failures=failures)}
    if report.get("kind") in ("told", "told-axis"):  # the controller told the truth
        what = "spring and axis" if report["kind"] == "told-axis" else "spring"
        name = f"sensed-spring controller told the true {what} ({made_on}; no robot senses it)"
        return {name: row(solved, method="told", failures=failures)}
    return {
        f"feedback rule {report['rule']}": row(solved, method="hand-written", failures=failures)
    }


def learned_rows(sweep: Path) -> dict[str, dict[str, Any]]:
    """One row per trial of an ``agents.sweep`` study on the tilted ids."""
    report = read_json(sweep, "agents.sweep report")
    if not isinstance(report, dict) or not isinstance(report.get("results"), list):
        raise SystemExit(f"{sweep}: not an agents.sweep report (no results)")
    out = {}
    for trial in report["results"]:
        if trial.get("failed"):
            continue
        loop = "closed-loop" if "Replan" in trial["env_id"] else "one-shot"
        registered = gym.spec(trial["env_id"]).kwargs.get("action")
        structure = action_label(trial["env_kwargs"].get("action", registered))
        name = f"{loop} agent ({trial['algo']}), {structure}, seed {trial['seed']}"
        successes = [bool(c["is_success"]) for c in trial["per_context"]]
        out[name] = row(successes, method="learned", decisions=trial["n_timesteps"])
    return out


def action_label(action: Any) -> str:
    """The structure-frame name of an env's ``action`` argument (``full-world`` by default;
    a trial without one runs its id's registered action, which :func:`learned_rows` passes)."""
    from kmpgym.envs.actions import StiffnessAction, as_action

    return as_action(action, StiffnessAction()).name


def trained_rows(runs: list[Path], n: int) -> dict[str, dict[str, Any]]:
    """The final model of each ``agents.train`` run on ``n`` held-out contexts of the env it
    was trained on (its ``train_summary.json`` says which, with which env kwargs)."""
    out: dict[str, dict[str, Any]] = {}
    for run in runs:
        summary = read_json(run / "train_summary.json", "agents.train summary")
        kwargs = summary.get("env_kwargs") or {}
        env: Any = gym.make(summary["env_id"], **kwargs)
        contexts = evaluation_contexts(n, HELD_OUT_SEED, env.unwrapped.contexts)
        policy = load_model(run / "model.zip")

        def act(e: Any, obs: np.ndarray, policy: Any = policy) -> Any:
            action, _ = policy.predict(obs, deterministic=True)
            return e.step(action)

        result = run_method(env, contexts, act, HELD_OUT_SEED)
        env.close()
        loop = "closed-loop" if "Replan" in summary["env_id"] else "one-shot"
        settings = ", ".join(f"{k}={v}" for k, v in kwargs.items()) or "defaults"
        identity = run / "run.json"  # what agents.train recorded beyond the env (e.g. --demos)
        if identity.exists() and json.loads(identity.read_text()).get("demos"):
            settings += ", oracle rollouts in the batches"
        name = unique(out, f"{loop} agent ({summary['algo']}, {settings}), seed {summary['seed']}")
        out[name] = row(
            [r["is_success"] for r in result["episodes"]],
            method="learned",
            decisions=summary["n_timesteps"],
            train_seconds=summary["train_seconds"],
        )
    return out


def read_json(path: Path, what: str) -> Any:
    """A report or summary file, or a one-line refusal naming it."""
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"{path}: not a readable {what} ({e})") from None


def unique(rows: dict[str, Any], name: str) -> str:
    """``name``, or ``name (2)``, ``(3)``… where a row of that name exists (two runs with the
    same settings are two rows)."""
    out, k = name, 2
    while out in rows:
        out, k = f"{name} ({k})", k + 1
    return out


def optimizer_rows(path: Path, structure: str, one_shot: str | None = None) -> dict[str, Any]:
    report = read_json(path, "agents.optimize report")
    if one_shot is not None and report.get("env_id") not in (None, one_shot):
        raise SystemExit(f"{path} was made on {report.get('env_id')}, not on {one_shot}")
    out = {}
    for key, label in (("oracle", "CMA-ES oracle (true context)"), ("blind", "CMA-ES blind")):
        r = report[key]
        n = r["n_contexts"]
        k = round(r["success_rate"] * n)
        out[f"{label}, {structure}"] = row([True] * k + [False] * (n - k), method="optimiser")
    return out


def markdown(rows: dict[str, dict[str, Any]]) -> str:
    lines = ["| method | success | 95 % CI | contexts |", "|---|---|---|---|"]
    for name, r in rows.items():
        lo, hi = r["success_ci95"]
        if r.get("failures"):
            name += " (" + ", ".join(f"{v} {k}" for k, v in r["failures"].items()) + ")"
        lines.append(
            f"| {name} | {100 * r['success_rate']:.1f} % | [{100 * lo:.1f}, {100 * hi:.1f}] "
            f"| {r['n_contexts']} |"
        )
    return "\n".join(lines)


def first_steep_context(n: int, min_tilt: float = 15.0, closed_loop: str = CLOSED_LOOP) -> int:
    """The index of the first held-out context tilted at least ``min_tilt`` deg (the figure's
    rule, fixed before looking at any outcome)."""
    env: Any = gym.make(closed_loop)
    contexts = evaluation_contexts(n, HELD_OUT_SEED, env.unwrapped.contexts)
    env.close()
    return next(i for i, c in enumerate(contexts) if c.tilt_deg >= min_tilt)


def run_closed_loop(run: Path, index: int, n: int) -> dict[str, Any]:
    """One held-out episode of a closed-loop ``agents.train`` run's final model, recorded."""
    summary = json.loads((run / "train_summary.json").read_text())
    env: Any = gym.make(summary["env_id"], **(summary.get("env_kwargs") or {})).unwrapped
    context = evaluation_contexts(n, HELD_OUT_SEED, env.contexts)[index]
    policy = load_model(run / "model.zip")
    obs, _ = env.reset(seed=HELD_OUT_SEED + index, options={"context": context})
    done, info = False, {}
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, done, _, info = env.step(action)
    return {
        "env": env,
        "context": context,
        "perception": env.perception,
        "traces": env.attempt().traces,
        "info": info,
    }


def plot_tilted_episode(runs: dict[str, dict[str, Any]], path: Path) -> Path | None:
    """Per-axis gains against full SPD on one held-out tilted button (see the module doc)."""
    from kmpgym.plots import add_scale_bar, draw_ellipse, have_matplotlib, pyplot

    if not have_matplotlib():
        return None
    plt = pyplot()
    first = next(iter(runs.values()))
    context, perception = first["context"], first["perception"]
    n = np.asarray(context.axis)
    u = np.array([n[0], n[1], 0.0]) / max(np.hypot(n[0], n[1]), 1e-9)  # tilt direction
    z = np.array([0.0, 0.0, 1.0])
    seat = np.asarray(context.button_pos)
    env = first["env"]
    dt = env.dt
    budget, limit = env.force_limit, env.task.lateral_force_limit

    def plane(p: np.ndarray) -> np.ndarray:
        d = np.asarray(p) - seat
        return np.stack([d @ u, d @ z], axis=-1) * 1000.0  # mm

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), gridspec_kw={"width_ratios": [1.3, 1, 1]})
    colours = {"full": "tab:blue", "diagonal": "tab:orange"}
    scale = 0.02  # mm per N/m: 10 mm for 500 N/m
    for label, run in runs.items():
        tr, colour = run["traces"], colours[label]
        start = round(1.4 / dt)
        xy = plane(tr.p[start:])
        ok = "pressed" if run["info"]["is_success"] else "failed"
        side = run["info"].get("side_load") or 0.0
        axes[0].plot(*xy.T, color=colour, label=f"{label}: {ok} (side load pressed {side:.1f} N)")
        for t in np.arange(1.4, 4.0, 0.5):
            i = round(t / dt)
            k = tr.stiffness[i]
            basis = np.stack([u, z])
            draw_ellipse(
                axes[0], plane(tr.p[i]), basis @ k @ basis.T, scale, sqrt=False, color=colour, lw=1
            )
        f = tr.contact_force
        along = -(f @ n)
        lateral = f - np.outer(f @ n, n)
        width = round(SIDE_LOAD_WINDOW / dt)
        kernel = np.ones(width) / width
        smooth = np.stack([np.convolve(lateral[:, j], kernel, "same") for j in range(3)], 1)
        axes[1].plot(tr.t, along, color=colour, label=label)
        axes[2].plot(tr.t, np.linalg.norm(smooth, axis=1), color=colour, label=label)
    for axis_vec, style, name in ((n, "k-", "true axis"), (perception.axis, "k--", "perceived")):
        origin = plane(perception.position) if name == "perceived" else np.zeros(2)
        d = np.array([axis_vec @ u, axis_vec @ z])
        axes[0].plot(*np.stack([origin - 40 * d, origin + 60 * d]).T, style, lw=0.8, label=name)
    axes[0].set_aspect("equal")
    axes[0].set_xlim(-45.0, 45.0)
    axes[0].set_xlabel("along the tilt direction (mm)")
    axes[0].set_ylabel("z (mm)")
    axes[0].set_title("path and stiffness in the plane of the tilt")
    add_scale_bar(axes[0], 500 * scale, "500 N/m")
    axes[0].legend(fontsize=7, loc="upper left")
    axes[1].axhline(budget, color="r", ls="--", lw=0.8, label=f"budget {budget:.1f} N")
    axes[1].axhline(context.required_force, color="g", ls=":", lw=0.8, label="required")
    axes[1].set_title("force along the true axis")
    axes[2].axhline(limit, color="r", ls="--", lw=0.8, label=f"limit {limit:g} N")
    axes[2].set_title(f"force across the axis ({1000 * SIDE_LOAD_WINDOW:.0f} ms mean)")
    for ax in axes[1:]:
        ax.set_xlabel("t (s)")
        ax.set_ylabel("N")
        ax.set_xlim(1.4, 4.0)
        ax.legend(fontsize=7)
    fig.suptitle(
        f"one held-out tilted button: {context.tilt_deg:.0f}° tilt, "
        f"{context.required_force:.1f} N to press; closed-loop agents, per-axis vs full SPD"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, nargs="*", default=[], help="agents.train folders")
    parser.add_argument("--sweep", type=Path, default=Path("runs/tilted/study/sweep.json"))
    parser.add_argument(
        "--optimize-full", type=Path, default=Path("runs/optimize_full/optimize.json")
    )
    parser.add_argument(
        "--optimize-diagonal", type=Path, default=Path("runs/optimize_diagonal/optimize.json")
    )
    parser.add_argument(
        "--figure-runs",
        type=Path,
        nargs=2,
        default=None,
        metavar=("FULL", "DIAGONAL"),
        help="two closed-loop agents.train folders: full SPD, per-axis",
    )
    parser.add_argument("--family", choices=tuple(FAMILY_IDS), default="tilted")
    parser.add_argument(
        "--grid-report",
        type=Path,
        nargs="+",
        default=None,
        help="agents.grid_oracle / agents.structured_oracle JSON files",
    )
    parser.add_argument(
        "--rule-report",
        type=Path,
        nargs="+",
        default=None,
        help="agents.feedback_rule JSON files (either --rule)",
    )
    parser.add_argument(
        "--spring-controller",
        nargs="?",
        const="",
        default=None,
        metavar="FAMILY",
        help="add the sensed-spring controller's rows (v4's zero action, each action set), on "
        "v4's family or on FAMILY",
    )
    parser.add_argument("--contexts", type=int, default=400)
    parser.add_argument(
        "--grid-oracle", type=int, default=0, help="held-out contexts for the grid oracles"
    )
    parser.add_argument("--out", type=Path, default=Path("runs/tilted/report"))
    args = parser.parse_args(argv)
    if args.contexts < 1:
        raise SystemExit(f"--contexts must be >= 1, got {args.contexts}")
    one_shot, closed_loop = FAMILY_IDS[args.family]
    for run in args.runs:  # every input is checked before anything is evaluated
        if not (run / "train_summary.json").exists() or not (run / "model.zip").exists():
            raise SystemExit(f"--runs {run}: not a finished agents.train run (no summary or model)")
    rows: dict[str, dict[str, Any]] = trained_rows(args.runs, args.contexts)
    if args.sweep.exists():
        rows.update(learned_rows(args.sweep))
    for structure in ("full", "diagonal"):
        path = getattr(args, f"optimize_{structure}")
        if path.exists():
            rows.update(optimizer_rows(path, structure, one_shot))
    rows.update(hand_set_rows(args.contexts, one_shot))
    if args.grid_oracle:
        rows.update(grid_oracle_rows(args.grid_oracle, one_shot))
    for path in args.grid_report or []:
        rows.update(report_rows(path, one_shot, "grid"))
    for path in args.rule_report or []:
        rows.update(report_rows(path, one_shot, "rule"))
    if args.spring_controller is not None:
        rows.update(spring_rows(args.contexts, args.spring_controller or None))
    args.out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {"held_out_seed": HELD_OUT_SEED, "rows": rows}
    if args.figure_runs:
        index = first_steep_context(args.contexts, closed_loop=closed_loop)
        full, diagonal = args.figure_runs
        runs = {
            "full": run_closed_loop(full, index, args.contexts),
            "diagonal": run_closed_loop(diagonal, index, args.contexts),
        }
        figure = plot_tilted_episode(runs, args.out / "tilted_episode.png")
        report["figure"] = {"context_index": index, "path": str(figure)}
    (args.out / "tilted.json").write_text(json.dumps(report, indent=2))
    (args.out / "tilted.md").write_text(markdown(rows) + "\n")
    print(markdown(rows))


if __name__ == "__main__":
    main()
