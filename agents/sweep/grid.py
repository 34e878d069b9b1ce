"""The study's grid: configurations (algorithm × env id × env kwargs × budget) × seeds."""

from __future__ import annotations

import itertools
from typing import Any

from agents.common import require_unique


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
    if not isinstance(env_kwargs, dict):
        raise SystemExit(f"--env-kwargs must be a JSON object of lists, got {env_kwargs!r}")
    for key, values in env_kwargs.items():
        if not isinstance(values, list):
            raise SystemExit(f"--env-kwargs {key!r} must map to a list of values, got {values!r}")
        require_unique(f"--env-kwargs {key!r}", values)
    require_unique("--algos", algos)
    require_unique("--env-ids", env_ids)
    require_unique("--n-timesteps", budgets)
    require_unique("seeds", seeds)
    for budget in budgets:
        if budget is not None and budget < 1:
            raise SystemExit(f"--n-timesteps must be >= 1, got {budget}")
    # A pair without hyperparameters would kill its Ray worker: refuse the grid up front.
    import yaml

    from agents.common import HYPERPARAMS

    for algo in algos:
        table = yaml.safe_load((HYPERPARAMS / f"{algo}.yml").read_text()) or {}
        missing = [e for e in env_ids if e not in table]
        if missing:
            raise SystemExit(
                f"agents/hyperparams/{algo}.yml has no entry for {', '.join(missing)}: "
                f"that trial could never run; drop {algo!r} or the id (it has: {', '.join(table)})"
            )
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
