"""Shared pieces of the agents: env id, fixed evaluation contexts, hyperparameters."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
# One thread per process: envs run in subprocesses, and spinning BLAS/rayon pools in each of
# them made an episode 8x slower on 2 cores.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "RAYON_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

import kmpgym  # noqa: E402, F401  (registers the environments)
from kmpgym import envs  # noqa: E402  (the registered ids, named once)
from kmpgym.envs.base import ContextDistribution  # noqa: E402
from kmpgym.sim.scene import TaskContext  # noqa: E402
from kmpgym.stats import wilson_interval  # noqa: E402, F401  (re-exported for the agents)

ENV_ID = envs.VIA_SPD_ID
MAKE_ID = f"kmpgym:{ENV_ID}"
"""``module:id`` form: gym.make imports kmpgym first, as subprocess workers need."""
FRAGILE_ID = envs.FRAGILE_VIA_SPD_ID
REPLAN_ID = envs.REPLAN_SPD_ID
EVAL_SEED = 20_241_213
"""Seed of the fixed evaluation contexts (shared by training, evaluation and CI)."""
HELD_OUT_SEED = 20_261_213
"""Seed of the held-out contexts of studies (``agents.sweep``): never seen in training or in
its periodic evaluations."""
HYPERPARAMS = Path(__file__).parent / "hyperparams"
DEFAULT_ALGOS = {
    envs.VIA_SPD_ID: "sbx_sac",
    envs.FRAGILE_VIA_SPD_ID: "sac",
    envs.REPLAN_SPD_ID: "crossq",
    envs.TILTED_VIA_SPD_V0_ID: "crossq",
    envs.TILTED_REPLAN_SPD_V0_ID: "crossq",
    envs.TILTED_VIA_SPD_ID: "crossq",
    envs.TILTED_REPLAN_SPD_ID: "crossq",
    envs.NOISY_AXIS_VIA_SPD_ID: "crossq",
    envs.NOISY_AXIS_REPLAN_SPD_ID: "crossq",
    envs.TILTED_REPLAN_SPD_V2_ID: "crossq",
    envs.TILTED_REPLAN_SPD_V3_ID: "crossq",
    envs.TILTED_REPLAN_SPD_V4_ID: "crossq",
    envs.TILTED_REPLAN_SPD_V5_ID: "dagger",
}
"""Each registered id's learner when ``--algo`` is not given: the one its README section
measured (CrossQ for the closed loop and the tilted family; DAgger from the told controller
for the tilted v5, whose observation is made for it; for the paper's one-shot task SBX's
SAC, the torch SAC's algorithm at a third of its update cost and 60 % of its budget; torch SAC
for the fragile one-shot family)."""


def default_algo(env_id: str) -> str:
    """:data:`DEFAULT_ALGOS` of ``env_id`` (CrossQ for an id it does not list)."""
    return DEFAULT_ALGOS.get(env_id, "crossq")


def episode_just_started(env: Any) -> bool:
    """Whether ``env`` is at its episode's first decision (a closed-loop env: no decision
    taken since ``reset``; a one-shot env: always), for policies with a memory."""
    e = env.unwrapped
    first = getattr(e, "first_decision", None)
    return first is None or bool(e.time <= first + 1e-9)


def evaluation_contexts(
    n: int, seed: int = EVAL_SEED, distribution: ContextDistribution | None = None
) -> list[TaskContext]:
    """``n`` seeded contexts drawn like the environment draws them: from ``distribution``
    (an env's ``contexts``; the default ranges when ``None``)."""
    rng = np.random.default_rng(seed)
    distribution = distribution or ContextDistribution()
    return [distribution.sample(rng) for _ in range(n)]


class FixedContexts(gym.Wrapper):  # type: ignore[type-arg]
    """Cycles through a fixed list of contexts on every reset (for evaluation).

    Context ``i`` is always reset with the seed ``seed + i``: the env's own draws for it (the
    perception error, the sensor noise of the closed-loop env) are the same at every
    evaluation, so two evaluations of one policy give the same result, and checkpoints are
    compared on one fixed set, not on fresh noise each time."""

    def __init__(
        self,
        env: gym.Env,  # type: ignore[type-arg]
        contexts: list[TaskContext],
        seed: int = EVAL_SEED,
    ) -> None:
        super().__init__(env)
        self.contexts = contexts
        self.seed = seed
        self.index = 0

    def reset(self, **kwargs: Any) -> Any:
        i = self.index % len(self.contexts)
        self.index += 1
        kwargs["options"] = {**(kwargs.get("options") or {}), "context": self.contexts[i]}
        kwargs["seed"] = self.seed + i
        return self.env.reset(**kwargs)


def load_hyperparams(algo: str, env_id: str = ENV_ID) -> dict[str, Any]:
    path = HYPERPARAMS / f"{algo}.yml"
    if not path.exists():
        raise SystemExit(f"no hyperparameters for {algo!r}: {path} does not exist")
    table = yaml.safe_load(path.read_text())
    if env_id not in table:
        known = ", ".join(table)
        raise SystemExit(f"{path} has no entry for {env_id} (it has: {known})")
    return dict(table[env_id])


# -- argument checks shared by the commands (a one-line message and exit 1, no traceback) ---


def require_positive(**values: float | None) -> None:
    """Each given value must be > 0 (``None``: not given, a default applies)."""
    for name, value in values.items():
        if value is not None and not value > 0:
            raise SystemExit(f"--{name.replace('_', '-')} must be > 0, got {value}")


def require_kmpgym_env(env_id: str) -> None:
    """``env_id`` must be one of kmpgym's registered ids (their hyperparameters, evaluation
    and contexts are kmpgym's)."""
    from kmpgym.envs import ENV_IDS

    if env_id not in ENV_IDS:
        raise SystemExit(f"unknown env id {env_id!r}; use one of {', '.join(ENV_IDS)}")


def require_env_kwargs(env_id: str, kwargs: dict[str, Any] | None) -> None:
    """The env must build with ``kwargs`` (``--env-kwargs``): a one-line refusal naming what
    was wrong otherwise, before any log is written."""
    if not kwargs:
        return
    try:
        gym.make(env_id, **kwargs).close()
    except (ValueError, TypeError) as e:
        message = str(e).split(" was raised from the environment creator")[0]
        raise SystemExit(f"--env-kwargs {kwargs}: {message}") from None


def require_unique(name: str, values: list[Any]) -> None:
    """Repeated values would make two trials share one folder and count one run twice."""
    seen: list[Any] = []
    for v in values:
        if v in seen:
            raise SystemExit(f"{name} lists {v!r} twice: give each value once")
        seen.append(v)


def env_kwargs_json(text: str) -> dict[str, Any]:
    """``--env-kwargs``: a JSON object (argparse ``type``)."""
    import argparse
    import json

    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not JSON ({e}): {text!r}") from e
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(
            f"must be a JSON object such as '{{\"n_via\": 2}}', got {text!r}"
        )
    return value
