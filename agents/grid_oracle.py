"""Fine-grid oracles: the best constant stiffness of each action set, per held-out episode.

    python -m agents.grid_oracle [--env kmpgym/PushButtonTiltedViaSPD-v1] [--contexts 100]
                                 [--family '{"base": "tilted", "axis_noise": 10}']
                                 [--sets full diagonal-task diagonal-world full-true-axis]
                                 [--seed 20261213] [--threads 2] [--out runs/grid_oracle]

An oracle is a claim about a ceiling, so it must not miss for want of search. Each candidate
is a constant stiffness held by three tight via-points (phases 0.45, 0.7, 0.95) on the
one-shot env, run on the episode itself (the true context and this episode's perception,
context ``i`` reset with ``seed + i``); a context counts as solved at its first success. The
sets, each with a geometric axial grid of 13 values (250…2500 N/m) and 3 values across
(80, 250, 800 N/m):

| set | candidates | number |
|---|---|---|
| ``full`` | R_d diag(a, a, k) R_dᵀ, d the perceived axis or turned 5/10/15° (6 ways) | 741 |
| ``diagonal-task`` | R diag(a, b, k) Rᵀ, R onto the perceived axis (task-frame gains) | 117 |
| ``diagonal-world`` | diag(x, y, k) (world-axis gains) | 117 |
| ``full-true-axis`` | R diag(a, a, k) Rᵀ, R onto the **true** axis (no robot senses it) | 39 |

Each action set runs through an env whose action has that structure and frame, so the
executed profile is projected exactly as an agent's would be. Unsolved contexts are sorted
by what their best candidates did: ``side load`` (pressed within the force budget, side load
over its limit), ``over budget`` (pressed above the force budget), ``never pressed``.
Writes ``grid_oracle.json`` and prints one row per set.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import HELD_OUT_SEED, env_kwargs_json, evaluation_contexts, wilson_interval
from kmpgym.sim.scene import rotation_from_z
from kmpgym.task.prior import ViaPoint

AXIAL_GRID = tuple(float(v) for v in np.geomspace(250.0, 2500.0, 13).round(1))
"""N/m along the stiff direction, softest first (13 values, geometric)."""
ACROSS_GRID = (80.0, 250.0, 800.0)
"""N/m across it (each of the two other directions)."""
GRID_PHASES = (0.45, 0.7, 0.95)
DIRECTION_TILTS = (5.0, 10.0, 15.0)
"""deg: the full-SPD set also tries stiff directions turned this far from the perceived axis,
towards ``DIRECTION_AZIMUTHS`` directions across it."""
DIRECTION_AZIMUTHS = 6
SETS = {
    "full": "full-world",
    "diagonal-task": "diagonal-task",
    "diagonal-world": "diagonal-world",
    "full-true-axis": "full-world",
}
"""Candidate set → the env's action it runs through (structure-frame)."""
FAILURES = ("side load", "over budget", "never pressed")


def stiff_directions(axis: np.ndarray) -> list[np.ndarray]:
    """The perceived axis, then the axis turned by each of ``DIRECTION_TILTS`` towards
    ``DIRECTION_AZIMUTHS`` directions across it (19 directions)."""
    r = rotation_from_z(axis)
    out = [np.asarray(axis, float)]
    for tilt in np.radians(DIRECTION_TILTS):
        for azimuth in np.arange(DIRECTION_AZIMUTHS) * 2 * np.pi / DIRECTION_AZIMUTHS:
            local = np.array(
                [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)]
            )
            out.append(r @ local)
    return out


def candidates(name: str, perceived_axis: np.ndarray, true_axis: np.ndarray) -> list[np.ndarray]:
    """The constant stiffnesses (3×3, world axes) of one set (see the module doc)."""
    if name == "full":
        out = []
        for d in stiff_directions(perceived_axis):
            r = rotation_from_z(d)
            out += [r @ np.diag([a, a, k]) @ r.T for k in AXIAL_GRID for a in ACROSS_GRID]
        return out
    if name == "full-true-axis":
        r = rotation_from_z(true_axis)
        return [r @ np.diag([a, a, k]) @ r.T for k in AXIAL_GRID for a in ACROSS_GRID]
    if name == "diagonal-task":
        r = rotation_from_z(perceived_axis)
        grid = [(a, b, k) for k in AXIAL_GRID for a in ACROSS_GRID for b in ACROSS_GRID]
        return [r @ np.diag(g) @ r.T for g in grid]
    if name == "diagonal-world":
        grid = [(x, y, k) for k in AXIAL_GRID for x in ACROSS_GRID for y in ACROSS_GRID]
        return [np.diag(g) for g in grid]
    raise ValueError(f"unknown candidate set {name!r}; use one of {', '.join(SETS)}")


def failure_kind(attempts: list[Any], task: Any) -> str:
    """Why an unsolved context failed, from every candidate's attempt (see the module doc)."""
    kinds = set()
    for a in attempts:
        o = a.state
        if o.pressed and o.peak_force <= task.force_limit:
            kinds.add("side load")
        elif o.pressed:
            kinds.add("over budget")
    return next((k for k in FAILURES if k in kinds), "never pressed")


def solve_context(env: Any, name: str, i: int, context: Any, seed: int) -> dict[str, Any]:
    """Runs the set's candidates on episode ``i`` until the first success."""
    env.reset(seed=seed + i, options={"context": context})
    e = env.unwrapped
    tried = []
    for k in candidates(name, e.perception.axis, np.asarray(context.axis)):
        attempt = e.task.attempt([ViaPoint(phase, k) for phase in GRID_PHASES])
        tried.append(attempt)
        if attempt.success:
            return {"solved": True, "episodes": len(tried)}
    return {"solved": False, "episodes": len(tried), "failure": failure_kind(tried, e.task)}


def over_contexts(envs: list[Any], contexts: list[Any], solve: Any) -> list[Any]:
    """``solve(env, i, context)`` for every context, context ``i`` on ``envs[i % len(envs)]``
    (one thread per env: the native executions release the GIL), in the contexts' order."""
    threads = len(envs)

    def work(w: int) -> list[tuple[int, Any]]:
        return [(i, solve(envs[w], i, c)) for i, c in enumerate(contexts) if i % threads == w]

    with ThreadPoolExecutor(threads) as pool:
        results = [r for part in pool.map(work, range(threads)) for r in part]
    return [r for _, r in sorted(results, key=lambda r: r[0])]


def over_held_out(
    env_id: str, action: str, family: Any, n: int, seed: int, threads: int, solve: Any
) -> tuple[list[Any], float]:
    """:func:`over_contexts` on the ``n`` held-out contexts (seed ``seed``) of ``env_id``
    with ``action`` (and ``family``), on ``threads`` envs made for it and closed after: the
    results and the time the solving started."""
    extra = {} if family is None else {"family": family}
    envs: list[Any] = [gym.make(env_id, action=action, **extra) for _ in range(threads)]
    try:
        contexts = evaluation_contexts(n, seed, envs[0].unwrapped.contexts)
        t0 = time.perf_counter()
        return over_contexts(envs, contexts, solve), t0
    finally:
        for env in envs:
            env.close()


def oracle_row(name: str, per: list[dict[str, Any]], t0: float, **extra: Any) -> dict[str, Any]:
    """One set's row from its contexts' results (``solved``, ``episodes``, ``failure``),
    printed as one line."""
    n = len(per)
    k = sum(r["solved"] for r in per)
    lo, hi = wilson_interval(k, n)
    failures = {f: sum(r.get("failure") == f for r in per) for f in FAILURES}
    row = {
        "success_rate": k / n,
        "success_ci95": [lo, hi],
        "n_contexts": n,
        "episodes": sum(r["episodes"] for r in per),
        **extra,
        "failures": failures,
        "wall_seconds": time.perf_counter() - t0,
        "solved": [bool(r["solved"]) for r in per],
    }
    f = ", ".join(f"{v} {key}" for key, v in failures.items() if v)
    print(
        f"{name:16s} {100 * k / n:5.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] of {n}  "
        f"({row['episodes']} episodes, {row['wall_seconds']:.0f} s)"
        + (f"  unsolved: {f}" if f else ""),
        flush=True,
    )
    return row


def grid_oracle(
    env_id: str,
    n: int,
    sets: list[str],
    family: Any = None,
    seed: int = HELD_OUT_SEED,
    threads: int = 2,
) -> dict[str, dict[str, Any]]:
    """One row per candidate set on ``n`` held-out episodes of ``env_id`` (a one-shot id)."""
    rows = {}
    for name in sets:
        if name not in SETS:
            raise SystemExit(f"unknown candidate set {name!r}; use one of {', '.join(SETS)}")
        per, t0 = over_held_out(
            env_id,
            SETS[name],
            family,
            n,
            seed,
            threads,
            lambda env, i, c, name=name: solve_context(env, name, i, c, seed),
        )
        count = len(candidates(name, np.eye(3)[2], np.eye(3)[2]))
        rows[name] = oracle_row(name, per, t0, candidates=count)
    return rows


def oracle_arguments(description: str, out: str, sets: list[str]) -> argparse.ArgumentParser:
    """The oracles' common command line: a one-shot id, its held-out contexts, a family and
    the action sets among ``sets`` (``--out`` defaults to ``out``)."""
    from kmpgym.envs import TILTED_VIA_SPD_ID

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--env", default=TILTED_VIA_SPD_ID)
    parser.add_argument("--contexts", type=int, default=100)
    parser.add_argument("--family", type=env_kwargs_json, default=None, help="JSON family")
    parser.add_argument("--sets", nargs="+", default=list(sets), choices=list(sets))
    parser.add_argument("--seed", type=int, default=HELD_OUT_SEED)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(out))
    return parser


def check_oracle_arguments(args: argparse.Namespace) -> None:
    """Refuses (``SystemExit``, saying what to pass) what no oracle can run."""
    from agents.common import require_env_kwargs, require_kmpgym_env

    require_kmpgym_env(args.env)
    if "Replan" in args.env:
        raise SystemExit(f"{args.env} is a closed-loop id: the oracles run one-shot ids")
    for flag, value in (("--contexts", args.contexts), ("--threads", args.threads)):
        if value < 1:
            raise SystemExit(f"{flag} must be >= 1, got {value}")
    if args.family is not None:
        require_env_kwargs(args.env, {"family": args.family})


def write_oracle_report(args: argparse.Namespace, name: str, **report: Any) -> Path:
    """``args.out / name``: the id, family, seed and ``report`` (its rows) as JSON."""
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / name
    header = {"env_id": args.env, "family": args.family, "seed": args.seed}
    path.write_text(json.dumps({**header, **report}, indent=2))
    return path


def main(argv: list[str] | None = None) -> None:
    parser = oracle_arguments(__doc__.splitlines()[0], "runs/grid_oracle", list(SETS))
    args = parser.parse_args(argv)
    check_oracle_arguments(args)
    rows = grid_oracle(args.env, args.contexts, args.sets, args.family, args.seed, args.threads)
    write_oracle_report(args, "grid_oracle.json", rows=rows)


if __name__ == "__main__":
    main()
