"""The study's grid: configurations (algorithm × env id × env kwargs × hyperparameter
overrides × budget) × seeds."""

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
    hyperparams: dict[str, list[Any]] | None = None,
) -> list[dict[str, Any]]:
    """Every configuration × seed as one trial dict; checked before anything runs.

    ``env_kwargs`` and ``hyperparams`` (overrides of the YAML entries) map a name to the
    values to try; the grid is their product."""
    from agents.train import ALGOS, algo_class, check_hyperparams, with_overrides
    from kmpgym.envs import ENV_IDS

    for algo in algos:
        if algo not in ALGOS:
            raise SystemExit(f"unknown algorithm {algo!r}; use one of {', '.join(ALGOS)}")
    for env_id in env_ids:
        if env_id not in ENV_IDS:
            raise SystemExit(f"unknown env id {env_id!r}; use one of {', '.join(ENV_IDS)}")
    hyperparams = {} if hyperparams is None else hyperparams
    for flag, axes in (("--env-kwargs", env_kwargs), ("--hyperparams", hyperparams)):
        if not isinstance(axes, dict):
            raise SystemExit(f"{flag} must be a JSON object of lists, got {axes!r}")
        for key, values in axes.items():
            if not isinstance(values, list):
                raise SystemExit(f"{flag} {key!r} must map to a list of values, got {values!r}")
            require_unique(f"{flag} {key!r}", values)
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

    kwarg_sets, hp_sets = product_of(env_kwargs), product_of(hyperparams)
    for algo in algos:
        table = yaml.safe_load((HYPERPARAMS / f"{algo}.yml").read_text()) or {}
        missing = [e for e in env_ids if e not in table]
        if missing:
            raise SystemExit(
                f"agents/hyperparams/{algo}.yml has no entry for {', '.join(missing)}: "
                f"that trial could never run; drop {algo!r} or the id (it has: {', '.join(table)})"
            )
        # An override that is no argument of the learner, or out of range: refused here too.
        for env_id, hp in itertools.product(env_ids, [hp for hp in hp_sets if hp]):
            entry = with_overrides(table[env_id], hp)
            for key in ("n_timesteps", "n_envs", "policy"):
                entry.pop(key, None)
            check_hyperparams(algo_class(algo), algo, f"{env_id} with --hyperparams {hp}", entry)
    trials = []
    for algo, env_id, kw, hp, budget, seed in itertools.product(
        algos, env_ids, kwarg_sets, hp_sets, budgets, seeds
    ):
        config = {"algo": algo, "env_id": env_id, "env_kwargs": kw, "n_timesteps": budget}
        if hp:  # only when set: the names (and Tune's trials) of older studies stay
            config["hyperparams"] = hp
        trials.append({**config, "seed": seed, "config": config_name(config)})
    if not trials:
        raise SystemExit("the grid expands to no trial: give at least one value per axis")
    return trials


def product_of(axes: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """Every combination of one value per name (``[{}]`` for no names)."""
    keys = sorted(axes)
    return [
        dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(axes[k] for k in keys))
    ]


def config_name(config: dict[str, Any]) -> str:
    """A readable, stable name of a configuration (the same for all its seeds)."""
    kw = ",".join(f"{k}={v}" for k, v in sorted(config["env_kwargs"].items()))
    budget = "default" if config["n_timesteps"] is None else str(config["n_timesteps"])
    env = config["env_id"].split("/")[-1]
    name = f"{config['algo']}|{env}|{kw or '-'}|{budget}"
    hp = config.get("hyperparams")
    if hp:
        name += "|" + ",".join(f"{k}={v}" for k, v in sorted(hp.items()))
    return name
