"""Oracle rollouts of a closed-loop env: successful episodes on training contexts, for the
replay buffer (RLPD-style, ``agents.train --demos``).

    python -m agents.oracle_rollouts [--env kmpgym/PushButtonTiltedReplanSPD-v1] [--contexts 100]
                                     [--seed 31] [--max-tries 200] [--threads 2]
                                     [--env-kwargs JSON] [--out runs/oracle_rollouts/rollouts.npz]

For each training context (drawn from the env's own distribution with ``--seed``, a stream no
evaluation uses; episode ``i`` reset with ``seed + i``) the closed loop tracks one constant
target of the fine grid (:mod:`agents.grid_oracle`'s candidates for the env's action
structure and frame) at every decision, the via-point at the nearest offset
(:func:`agents.feedback_rule.action_towards`). The oracle knows the context: the first target
whose episode succeeds is kept, every transition as the agent would have seen it
(observation, action, reward, next observation, terminated). A closed loop that tracks the
right target presses every context we tried (20 of 20 tilted v1 contexts of seed 777, with
1222 episodes), so what an agent must learn is which target, from what it senses.

Writes one ``.npz``: ``observations``, ``actions``, ``rewards``, ``next_observations``,
``terminated``, ``episode`` (the context's index), and ``env_id``, ``env_kwargs`` (JSON),
``seed``, ``solved`` (per context).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import env_kwargs_json
from agents.feedback_rule import action_towards
from agents.grid_oracle import candidates, over_contexts

ROLLOUT_SEED = 31
"""The training contexts' seed (never an evaluation seed)."""
FIELDS = ("observations", "actions", "rewards", "next_observations", "terminated")


def candidate_set(env: Any) -> str:
    """The grid set whose candidates the env's action can execute as they are."""
    action = env.unwrapped.action
    if not action.diagonal:
        return "full"
    return "diagonal-task" if action.frame == "task" else "diagonal-world"


def rollout(env: Any, target: np.ndarray, seed: int, context: Any) -> tuple[dict, bool]:
    """One episode that tracks ``target``: its transitions and whether it succeeded."""
    obs, _ = env.reset(seed=seed, options={"context": context})
    rows: dict[str, list[Any]] = {k: [] for k in FIELDS}
    done, info = False, {}
    while not done:
        action = action_towards(env, target)
        next_obs, reward, terminated, truncated, info = env.step(action)
        for key, value in zip(FIELDS, (obs, action, reward, next_obs, terminated), strict=True):
            rows[key].append(value)
        obs, done = next_obs, terminated or truncated
    return rows, bool(info.get("is_success", False))


def solve_context(
    env: Any, i: int, context: Any, seed: int, max_tries: int
) -> tuple[dict | None, int]:
    """The first successful grid target's episode on context ``i`` (``None``: none within
    ``max_tries``) and the episodes spent."""
    env.reset(seed=seed + i, options={"context": context})
    e = env.unwrapped
    targets = candidates(candidate_set(env), e.perception.axis, np.asarray(context.axis))
    for tries, target in enumerate(targets[:max_tries], start=1):
        rows, success = rollout(env, target, seed + i, context)
        if success:
            return rows, tries
    return None, min(max_tries, len(targets))


def oracle_rollouts(
    env_id: str,
    n: int,
    seed: int = ROLLOUT_SEED,
    max_tries: int = 200,
    threads: int = 2,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The rollouts of ``n`` training contexts as arrays (see the module doc)."""
    env_kwargs = env_kwargs or {}
    envs: list[Any] = [gym.make(env_id, **env_kwargs) for _ in range(threads)]
    rng = np.random.default_rng(seed)
    contexts = [envs[0].unwrapped.contexts.sample(rng) for _ in range(n)]

    results = over_contexts(
        envs, contexts, lambda env, i, c: solve_context(env, i, c, seed, max_tries)
    )
    for env in envs:
        env.close()
    data: dict[str, Any] = {k: [] for k in (*FIELDS, "episode")}
    for i, (rows, _) in enumerate(results):
        if rows is None:
            continue
        for k in FIELDS:
            data[k] += rows[k]
        data["episode"] += [i] * len(rows["rewards"])
    out: dict[str, Any] = {
        "observations": np.asarray(data["observations"], np.float32),
        "actions": np.asarray(data["actions"], np.float32),
        "rewards": np.asarray(data["rewards"], np.float32),
        "next_observations": np.asarray(data["next_observations"], np.float32),
        "terminated": np.asarray(data["terminated"], bool),
        "episode": np.asarray(data["episode"], np.int64),
        "solved": np.asarray([rows is not None for rows, _ in results]),
        "episodes_spent": int(sum(spent for _, spent in results)),
    }
    if not out["solved"].any():
        raise SystemExit(f"no context of {env_id} was solved within {max_tries} targets")
    return out


def main(argv: list[str] | None = None) -> None:
    from agents.common import require_env_kwargs, require_kmpgym_env

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="kmpgym/PushButtonTiltedReplanSPD-v1")
    parser.add_argument("--contexts", type=int, default=100)
    parser.add_argument("--seed", type=int, default=ROLLOUT_SEED)
    parser.add_argument("--max-tries", type=int, default=200, help="targets per context")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--env-kwargs", type=env_kwargs_json, default={})
    parser.add_argument("--out", type=Path, default=Path("runs/oracle_rollouts/rollouts.npz"))
    args = parser.parse_args(argv)
    require_kmpgym_env(args.env)
    if "Replan" not in args.env:
        raise SystemExit(f"{args.env} is a one-shot id: oracle rollouts are closed-loop episodes")
    for flag, value in (
        ("--contexts", args.contexts),
        ("--max-tries", args.max_tries),
        ("--threads", args.threads),
    ):
        if value < 1:
            raise SystemExit(f"{flag} must be >= 1, got {value}")
    require_env_kwargs(args.env, args.env_kwargs)
    t0 = time.perf_counter()
    data = oracle_rollouts(
        args.env, args.contexts, args.seed, args.max_tries, args.threads, args.env_kwargs
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        args.out,
        **data,
        env_id=args.env,
        env_kwargs=json.dumps(args.env_kwargs),
        seed=args.seed,
    )
    solved = int(data["solved"].sum())
    print(
        f"{solved} of {args.contexts} training contexts solved, {len(data['rewards'])} "
        f"transitions, {data['episodes_spent']} episodes, {time.perf_counter() - t0:.0f} s: "
        f"{args.out}"
    )


if __name__ == "__main__":
    main()
