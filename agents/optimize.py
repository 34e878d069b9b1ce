"""CMA-ES baselines over the one-shot via-SPD action: how far open loop can go.

    python -m agents.optimize [--env ID] [--contexts 100] [--budget 400] [--blind-train 32]
                              [--blind-generations 60] [--seed 0] [--out runs/optimize]
                              [--env-kwargs '{"n_via": 2}']

* ``oracle``: CMA-ES per held-out context with the true context known (the env is reset to
  it for every evaluation): the ceiling of what one open-loop via-SPD profile can do. Its
  objective is the env's reward plus a shaping term on the peak force up to the context's
  required force (the oracle knows it; the reward alone is flat until the cap moves), IPOP
  restarts while nothing has succeeded, and a context stops at its first success;
* ``blind``: one action shared by all contexts, optimised for the success rate (a tenth of the
  mean reward breaks ties) on ``--blind-train`` training contexts resampled every generation
  from a seeded stream, then scored on the held-out ones: the best context-blind open-loop
  profile this search finds.

``--env`` is a one-shot env (``kmpgym/PushButtonViaSPD-v0`` or the uncertain, fragile
``kmpgym/PushButtonFragileViaSPD-v0``). Every evaluation is one episode of the native vector
env (a population runs in parallel). Writes ``optimize.json`` (success on the held-out
contexts with 95 % Wilson intervals, episodes spent, the oracle per context);
``agents.evaluate --optimize FILE`` adds its rows next to the other methods.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import (
    ENV_ID,
    HELD_OUT_SEED,
    env_kwargs_json,
    evaluation_contexts,
    require_env_kwargs,
    require_kmpgym_env,
    wilson_interval,
)


class Scorer:
    """Episodes of (action, context) pairs on a native vector env, ``n`` at a time."""

    def __init__(self, n: int, env_kwargs: dict[str, Any], env_id: str = ENV_ID) -> None:
        self.venv = gym.make_vec(
            env_id, num_envs=n, vectorization_mode="vector_entry_point", **env_kwargs
        )
        self.n = n
        self.episodes = 0
        self.dim = int(np.prod(self.venv.single_action_space.shape or (0,)))

    @property
    def distribution(self) -> Any:
        """The envs' :class:`~kmpgym.envs.base.ContextDistribution` (tilts included)."""
        return self.venv.unwrapped.envs[0].contexts  # type: ignore[attr-defined]

    def run(
        self, actions: list[np.ndarray], contexts: list[Any], seeds: list[int] | None = None
    ) -> list[dict[str, Any]]:
        """Reward and success of each action in its context; with ``seeds``, context ``i`` is
        reset with ``seeds[i]`` (a held-out episode: its perception draw fixed), else with the
        vector env's running streams."""
        out: list[dict[str, Any]] = []
        for lo in range(0, len(actions), self.n):
            acts = actions[lo : lo + self.n]
            ctxs = contexts[lo : lo + self.n]
            k = len(acts)
            # A partial batch is padded with copies of its first context (results dropped).
            self.venv.unwrapped.reset_contexts(  # type: ignore[attr-defined]
                ctxs, seeds=None if seeds is None else seeds[lo : lo + self.n]
            )
            batch = np.zeros((self.n, self.dim), np.float32)
            batch[:k] = np.clip(np.asarray(acts), -1, 1)
            _, rewards, _, _, info = self.venv.step(batch)
            final = info["final_info"]
            for i in range(k):
                out.append(
                    {
                        "reward": float(rewards[i]),
                        "success": bool(final["is_success"][i]),
                        "peak_force": float(final["peak_force"][i]),
                    }
                )
            self.episodes += k
        return out

    def close(self) -> None:
        self.venv.close()


def _cma(dim: int, budget: int, seed: int, popsize: int, x0: np.ndarray | None = None) -> Any:
    import cma

    return cma.CMAEvolutionStrategy(
        np.zeros(dim) if x0 is None else x0,
        0.5,
        {
            "seed": seed + 1,  # cma treats 0 as "random"
            "popsize": popsize,
            "bounds": [-1, 1],
            "maxfevals": budget,
            "verbose": -9,
        },
    )


def oracle(scorer: Scorer, contexts: list[Any], budget: int, seed: int, popsize: int) -> dict:
    """CMA-ES per context, the true context known; the best action's success per context.

    The oracle may use what it knows: its objective is the env's reward plus a shaping term
    that rewards peak force up to the context's required force (the reward alone is flat
    until the cap moves). The budget is spent in up to four runs, the population doubling and
    the start random after the first (IPOP restarts); a context stops at its first success
    (the ceiling is whether one open-loop action exists)."""
    successes, per_context = [], []
    for c, ctx in enumerate(contexts):
        rng = np.random.default_rng([seed, c])
        best, best_reward, best_success, best_peak = None, -np.inf, False, 0.0
        spent, restart = 0, 0
        target = ctx.required_force
        while spent < budget and not best_success:
            x0 = None if restart == 0 else rng.uniform(-0.7, 0.7, scorer.dim)
            pop = popsize << min(restart, 2)
            run_budget = max(pop, min(budget - spent, budget // 4))
            es = _cma(scorer.dim, run_budget, seed + c + 7919 * restart, pop, x0)
            while not es.stop() and not best_success and spent < budget:
                xs = es.ask()
                # The held-out episode itself (context and perception): what it would have
                # taken, the truth known.
                res = scorer.run(xs, [ctx] * len(xs), [HELD_OUT_SEED + c] * len(xs))
                spent += len(xs)
                shaped = [r["reward"] + 0.2 * min(r["peak_force"], target) / target for r in res]
                es.tell(xs, [-v for v in shaped])
                for x, r in zip(xs, res, strict=True):
                    if r["reward"] > best_reward or (r["success"] and not best_success):
                        best, best_reward, best_success = x, r["reward"], r["success"]
                        best_peak = r["peak_force"]
            restart += 1
        successes.append(best_success)
        per_context.append(
            {
                "required_force": ctx.required_force,
                "success": best_success,
                "peak_force": best_peak,
                "reward": best_reward,
                "episodes": spent,
                "restarts": restart - 1,
            }
        )
        assert best is not None
    return {**summarise(successes), "per_context": per_context}


def blind(
    scorer: Scorer,
    held_out: list[Any],
    train_contexts: int,
    generations: int,
    seed: int,
    popsize: int,
) -> dict:
    """One action for every context: CMA-ES on the success rate (plus a tenth of the mean
    reward, which ranks ties) over resampled training contexts, then scored on the held-out
    contexts. (On the mean reward alone, the force penalty drew the fragile family's optimum
    to compliance, below the hand-set baseline: README, optimiser baselines.)"""
    distribution = scorer.distribution
    rng = np.random.default_rng(seed)
    es = _cma(scorer.dim, generations * popsize, seed, popsize)
    for _ in range(generations):
        if es.stop():
            break
        contexts = [distribution.sample(rng) for _ in range(train_contexts)]
        xs = es.ask()
        pairs = [(x, c) for x in xs for c in contexts]
        res = scorer.run([p[0] for p in pairs], [p[1] for p in pairs])
        # The success rate is what the action is for; the reward (shaping, ~0.1 of it) ranks
        # candidates that succeed equally often.
        scores = []
        for i in range(len(xs)):
            chunk = res[i * train_contexts : (i + 1) * train_contexts]
            success = np.mean([r["success"] for r in chunk])
            scores.append(-(success + 0.1 * np.mean([r["reward"] for r in chunk])))
        es.tell(xs, scores)
    action = np.asarray(es.result.xfavorite)
    seeds = [HELD_OUT_SEED + i for i in range(len(held_out))]
    res = scorer.run([action] * len(held_out), held_out, seeds)
    return {**summarise([r["success"] for r in res]), "action": action.tolist()}


def summarise(successes: list[bool]) -> dict[str, Any]:
    k, n = int(sum(successes)), len(successes)
    lo, hi = wilson_interval(k, n)
    return {"success_rate": k / n, "success_ci95": [lo, hi], "n_contexts": n}


def optimize(
    contexts: int,
    budget: int,
    blind_train: int,
    blind_generations: int,
    seed: int,
    out: Path,
    env_kwargs: dict[str, Any] | None = None,
    popsize: int = 8,
    n_envs: int = 2,
    env_id: str = ENV_ID,
) -> dict[str, Any]:
    """Runs both baselines on ``contexts`` held-out contexts; writes ``optimize.json``."""
    env_kwargs = env_kwargs or {}
    scorer = Scorer(n_envs, env_kwargs, env_id)
    # The env's own context distribution (the tilted family's axes and force range included).
    distribution = scorer.distribution
    held_out = evaluation_contexts(contexts, HELD_OUT_SEED, distribution)
    report: dict[str, Any] = {
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "seed": seed,
        "contexts_seed": HELD_OUT_SEED,
        "contexts": contexts,
    }
    t0 = time.perf_counter()
    report["oracle"] = oracle(scorer, held_out, budget, seed, popsize)
    report["oracle"]["episodes"] = scorer.episodes
    report["oracle"]["seconds"] = time.perf_counter() - t0
    spent, t0 = scorer.episodes, time.perf_counter()
    report["blind"] = blind(scorer, held_out, blind_train, blind_generations, seed, popsize)
    report["blind"]["episodes"] = scorer.episodes - spent
    report["blind"]["seconds"] = time.perf_counter() - t0
    scorer.close()
    out.mkdir(parents=True, exist_ok=True)
    (out / "optimize.json").write_text(json.dumps(report, indent=2))
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--env",
        default=ENV_ID,
        help="a one-shot env id (default: %(default)s; kmpgym/PushButtonFragileViaSPD-v0)",
    )
    parser.add_argument("--contexts", type=int, default=100, help="held-out contexts")
    parser.add_argument("--budget", type=int, default=400, help="oracle episodes per context")
    parser.add_argument("--blind-train", type=int, default=32, help="contexts per generation")
    parser.add_argument("--blind-generations", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/optimize"))
    parser.add_argument("--env-kwargs", type=env_kwargs_json, default={})
    args = parser.parse_args(argv)
    require_kmpgym_env(args.env)
    if "Replan" in args.env:
        raise SystemExit(
            f"{args.env} is a closed-loop id: agents.optimize searches one-shot actions; use "
            "its one-shot sibling (e.g. kmpgym/PushButtonFragileViaSPD-v0)"
        )
    if min(args.contexts, args.budget, args.blind_train, args.blind_generations) < 1:
        raise SystemExit("--contexts, --budget, --blind-train and --blind-generations must be >= 1")
    require_env_kwargs(args.env, args.env_kwargs)
    r = optimize(
        args.contexts,
        args.budget,
        args.blind_train,
        args.blind_generations,
        args.seed,
        args.out,
        args.env_kwargs,
        env_id=args.env,
    )
    for name in ("oracle", "blind"):
        m = r[name]
        lo, hi = m["success_ci95"]
        print(
            f"{name}: {100 * m['success_rate']:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}] on "
            f"{m['n_contexts']} held-out contexts, {m['episodes']} episodes, {m['seconds']:.0f} s"
        )
    print(f"written: {args.out / 'optimize.json'}")


if __name__ == "__main__":
    main()
