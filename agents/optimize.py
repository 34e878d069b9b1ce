"""CMA-ES baselines over the one-shot via-SPD action (toward the replanning issue).

    python -m agents.optimize [--contexts 100] [--budget 160] [--blind-train 16]
                              [--blind-generations 30] [--seed 0] [--out runs/optimize]
                              [--env-kwargs '{"n_via": 2}']

* ``oracle``: CMA-ES per held-out context with the true context known (the env is reset to
  it for every evaluation): the ceiling of what one open-loop via-SPD profile can do;
* ``blind``: one action shared by all contexts, optimised on ``--blind-train`` training
  contexts (resampled every generation from a seeded stream), then scored on the held-out ones:
  the best context-blind open-loop profile.

Candidates are scored by the env's reward; every evaluation is one episode of the native
vector env (a population runs in parallel). Writes ``optimize.json`` (success on the
held-out contexts with 95 % Wilson intervals, episodes spent); ``agents.evaluate
--optimize FILE`` adds its rows next to the other methods.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import ENV_ID, HELD_OUT_SEED, evaluation_contexts, wilson_interval


class Scorer:
    """Episodes of (action, context) pairs on a native vector env, ``n`` at a time."""

    def __init__(self, n: int, env_kwargs: dict[str, Any], env_id: str = ENV_ID) -> None:
        self.venv = gym.make_vec(
            env_id, num_envs=n, vectorization_mode="vector_entry_point", **env_kwargs
        )
        self.n = n
        self.episodes = 0
        self.dim = int(np.prod(self.venv.single_action_space.shape or (0,)))

    def run(self, actions: list[np.ndarray], contexts: list[Any]) -> list[dict[str, Any]]:
        """Reward and success of each action in its context."""
        out: list[dict[str, Any]] = []
        for lo in range(0, len(actions), self.n):
            acts = actions[lo : lo + self.n]
            ctxs = contexts[lo : lo + self.n]
            envs = self.venv.unwrapped.envs  # type: ignore[attr-defined]
            k = len(acts)
            for env, ctx in zip(envs[:k], ctxs, strict=True):
                env.reset(options={"context": ctx})
            batch = np.zeros((self.n, self.dim), np.float32)
            batch[:k] = np.clip(np.asarray(acts), -1, 1)
            # Pad a partial batch with copies (their results are dropped).
            for j in range(k, self.n):
                envs[j].reset(options={"context": ctxs[0]})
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


def _cma(dim: int, budget: int, seed: int, popsize: int) -> Any:
    import cma

    return cma.CMAEvolutionStrategy(
        np.zeros(dim),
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
    """CMA-ES per context, the true context known; the best action's success per context."""
    successes, per_context = [], []
    for c, ctx in enumerate(contexts):
        es = _cma(scorer.dim, budget, seed + c, popsize)
        best, best_reward, best_success, best_peak = None, -np.inf, False, 0.0
        while not es.stop():
            xs = es.ask()
            res = scorer.run(xs, [ctx] * len(xs))
            es.tell(xs, [-r["reward"] for r in res])
            for x, r in zip(xs, res, strict=True):
                if r["reward"] > best_reward:
                    best, best_reward, best_success = x, r["reward"], r["success"]
                    best_peak = r["peak_force"]
        successes.append(best_success)
        per_context.append(
            {
                "required_force": ctx.required_force,
                "success": best_success,
                "peak_force": best_peak,
                "reward": best_reward,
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
    """One action for every context: CMA-ES on the mean reward over resampled training
    contexts, then scored on the held-out contexts."""
    from kmpgym.pushbutton.task import sample_context

    rng = np.random.default_rng(seed)
    es = _cma(scorer.dim, generations * popsize, seed, popsize)
    for _ in range(generations):
        if es.stop():
            break
        contexts = [sample_context(rng) for _ in range(train_contexts)]
        xs = es.ask()
        pairs = [(x, c) for x in xs for c in contexts]
        res = scorer.run([p[0] for p in pairs], [p[1] for p in pairs])
        means = [
            -np.mean([r["reward"] for r in res[i * train_contexts : (i + 1) * train_contexts]])
            for i in range(len(xs))
        ]
        es.tell(xs, means)
    action = np.asarray(es.result.xfavorite)
    res = scorer.run([action] * len(held_out), held_out)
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
    held_out = evaluation_contexts(contexts, HELD_OUT_SEED)
    scorer = Scorer(n_envs, env_kwargs, env_id)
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
    parser.add_argument("--budget", type=int, default=160, help="oracle episodes per context")
    parser.add_argument("--blind-train", type=int, default=16, help="contexts per generation")
    parser.add_argument("--blind-generations", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/optimize"))
    parser.add_argument("--env-kwargs", type=json.loads, default={})
    args = parser.parse_args(argv)
    if min(args.contexts, args.budget, args.blind_train, args.blind_generations) < 1:
        raise SystemExit("--contexts, --budget, --blind-train and --blind-generations must be >= 1")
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
