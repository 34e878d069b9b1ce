"""Structured CMA-ES oracles: a few task-frame via-points searched per held-out episode.

    python -m agents.structured_oracle [--env kmpgym/PushButtonTiltedViaSPD-v1] [--contexts 100]
                                       [--sets full diagonal-task diagonal-world]
                                       [--budget 240] [--seed 20261213] [--threads 2]
                                       [--out runs/structured_oracle]

The fine grid (:mod:`agents.grid_oracle`) holds one constant stiffness and turns the stiff
direction in steps of 5°; this oracle searches a continuous, low-dimensional profile instead
of the raw 14-D one-shot action (CMA-ES over that action is search-limited: on the tilted
v0 family it found far fewer presses than a grid, README). Each set is three via-points at
the grid's phases (0.45, 0.7, 0.95), every coordinate in [-1, 1] mapped log-linearly onto
the grid's ranges:

| set | via-point j | dimensions |
|---|---|---|
| ``full`` | R_d diag(a_j, a_j, k_j) R_dᵀ, one stiff direction d, ≤ 25° off the perceived axis | 8 |
| ``diagonal-task`` | R diag(a_j, b_j, k_j) Rᵀ, R onto the perceived axis (task-frame gains) | 9 |
| ``diagonal-world`` | diag(x_j, y_j, k_j) (world-axis gains) | 9 |

k ∈ [150, 3000] N/m along the stiff direction, the others in [50, 1000] N/m. Each episode is
the held-out episode itself (true context, this episode's perception, reset with
``seed + i``), run through an env whose action has the set's structure and frame (the
executed profile is projected as an agent's would be). CMA-ES starts at the centre (k ≈ 670,
across ≈ 220 N/m, d on the perceived axis) with σ = 0.3; while nothing has succeeded, the
budget is spent in up to three runs (IPOP: the population doubles, the start is random after
the first); a context stops at its first success. The objective is what the oracle may know:
progress − force over the budget − side load over its limit, plus 0.2 · min(peak, required)
/ required (the reward alone is flat until the cap moves), plus 2 for a success. Unsolved
contexts are sorted by what their candidates did, as the grid's are.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.common import HELD_OUT_SEED
from agents.grid_oracle import (
    GRID_PHASES,
    check_oracle_arguments,
    failure_kind,
    oracle_arguments,
    oracle_row,
    over_held_out,
    write_oracle_report,
)
from kmpgym.sim.scene import rotation_from_z
from kmpgym.task.prior import ViaPoint

ALONG_RANGE = (150.0, 3000.0)
"""N/m along the stiff direction."""
ACROSS_RANGE = (50.0, 1000.0)
"""N/m across it (or along the other axes of a frame)."""
MAX_TURN_DEG = 25.0
"""The full set's stiff direction within this angle of the perceived axis (per component)."""
SETS = {"full": "full-world", "diagonal-task": "diagonal-task", "diagonal-world": "diagonal-world"}
"""Set → the env's action it runs through (structure-frame)."""
DIMENSIONS = {"full": 2 + 2 * len(GRID_PHASES), "diagonal-task": 9, "diagonal-world": 9}
START = {
    "full": [0.0, 0.0] + [0.0, 0.0] * len(GRID_PHASES),
    "diagonal-task": [0.0] * 9,
    "diagonal-world": [0.0] * 9,
}
"""The first run's centre: the geometric middle of each range, d on the perceived axis."""
SIGMA = 0.3
POPULATION = 8
RESTARTS = 3


def log_scale(x: float, bounds: tuple[float, float]) -> float:
    """``x`` ∈ [-1, 1] onto ``bounds`` geometrically (the centre is their geometric mean)."""
    lo, hi = (math.log(v) for v in bounds)
    return math.exp(lo + 0.5 * (float(np.clip(x, -1.0, 1.0)) + 1.0) * (hi - lo))


def stiffnesses(name: str, x: np.ndarray, perceived_axis: np.ndarray) -> list[np.ndarray]:
    """The via-point stiffnesses (3×3, world axes) of a search point (see the module doc)."""
    x = np.asarray(x, float)
    if x.shape != (DIMENSIONS[name],):
        raise ValueError(f"{name}: a search point has {DIMENSIONS[name]} numbers, got {x.shape}")
    if name == "full":
        # Tip the perceived axis by up to MAX_TURN_DEG towards each axis across it.
        r = rotation_from_z(perceived_axis)
        tx, ty = np.radians(MAX_TURN_DEG) * np.clip(x[:2], -1.0, 1.0)
        local = np.array([math.tan(tx), math.tan(ty), 1.0])
        rd = rotation_from_z(r @ (local / np.linalg.norm(local)))
        out = []
        for j in range(len(GRID_PHASES)):
            k = log_scale(x[2 + 2 * j], ALONG_RANGE)
            a = log_scale(x[3 + 2 * j], ACROSS_RANGE)
            out.append(rd @ np.diag([a, a, k]) @ rd.T)
        return out
    rotation = rotation_from_z(perceived_axis) if name == "diagonal-task" else np.eye(3)
    out = []
    for j in range(len(GRID_PHASES)):
        a, b, k = x[3 * j : 3 * j + 3]
        gains = [log_scale(a, ACROSS_RANGE), log_scale(b, ACROSS_RANGE), log_scale(k, ALONG_RANGE)]
        out.append(rotation @ np.diag(gains) @ rotation.T)
    return out


def objective(attempt: Any, task: Any) -> float:
    """Higher is better (see the module doc)."""
    o = attempt.state
    progress, over = task.press_scores(o)
    required = task.context.required_force
    shaping = 0.2 * min(o.peak_force, required) / required
    side = task.side_load_score(attempt.side_load)
    return progress - over - side + shaping + 2.0 * attempt.success


def solve_context(
    env: Any, name: str, i: int, context: Any, seed: int, budget: int
) -> dict[str, Any]:
    """CMA-ES on episode ``i`` until its first success or the budget."""
    import cma

    env.reset(seed=seed + i, options={"context": context})
    e = env.unwrapped
    axis = np.asarray(e.perception.axis, float)
    rng = np.random.default_rng([seed, i])
    tried: list[Any] = []
    dim = DIMENSIONS[name]
    for restart in range(RESTARTS):
        if len(tried) >= budget:
            break
        x0 = START[name] if restart == 0 else rng.uniform(-0.7, 0.7, dim)
        es = cma.CMAEvolutionStrategy(
            list(x0),
            SIGMA if restart == 0 else 0.5,
            {
                "seed": int(rng.integers(1, 2**31)),
                "popsize": POPULATION << restart,
                "bounds": [-1, 1],
                "maxfevals": budget - len(tried),
                "verbose": -9,
            },
        )
        while not es.stop() and len(tried) < budget:
            xs = es.ask()
            scores = []
            for x in xs:
                points = [
                    ViaPoint(phase, k)
                    for phase, k in zip(GRID_PHASES, stiffnesses(name, x, axis), strict=True)
                ]
                attempt = e.task.attempt(points)
                tried.append(attempt)
                if attempt.success:
                    return {"solved": True, "episodes": len(tried), "x": [float(v) for v in x]}
                scores.append(-objective(attempt, e.task))
            es.tell(xs, scores)
    return {"solved": False, "episodes": len(tried), "failure": failure_kind(tried, e.task)}


def structured_oracle(
    env_id: str,
    n: int,
    sets: list[str],
    budget: int,
    family: Any = None,
    seed: int = HELD_OUT_SEED,
    threads: int = 2,
) -> dict[str, dict[str, Any]]:
    """One row per set on ``n`` held-out episodes of ``env_id`` (a one-shot id)."""
    rows = {}
    for name in sets:
        per, t0 = over_held_out(
            env_id,
            SETS[name],
            family,
            n,
            seed,
            threads,
            lambda env, i, c, name=name: solve_context(env, name, i, c, seed, budget),
        )
        rows[name] = oracle_row(name, per, t0, dimensions=DIMENSIONS[name], budget=budget)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = oracle_arguments(__doc__.splitlines()[0], "runs/structured_oracle", list(SETS))
    parser.add_argument("--budget", type=int, default=240, help="episodes per context and set")
    args = parser.parse_args(argv)
    check_oracle_arguments(args)
    if args.budget < 1:
        raise SystemExit(f"--budget must be >= 1 episode per context, got {args.budget}")
    rows = structured_oracle(
        args.env, args.contexts, args.sets, args.budget, args.family, args.seed, args.threads
    )
    write_oracle_report(args, "structured_oracle.json", budget=args.budget, rows=rows)


if __name__ == "__main__":
    main()
