"""Compare a trained agent, the hand-set baseline, the bare reproduction and a random policy.

    python -m agents.evaluate [--env ID] [--model PATH] [--replan-model PATH]
                              [--baseline] [--reproduction] [--random]
                              [--episodes N] [--seed S] [--out DIR] [--optimize FILE]

All methods run on the same fixed seeded contexts (no flag: every method available). For each:
success rate with a 95 % Wilson interval, mean reward, mean peak force and mean stiffness.
Writes ``DIR/evaluate.json``, ``DIR/evaluate.md``, ``DIR/success_vs_force.png`` (with the
training run's learning curve when the model's ``eval/evaluations.npz`` is found or given with
``--evaluations``) and ``DIR/push_button_episodes.png`` (Figs. 9–10 style, one context).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import (
    ENV_ID,
    EVAL_SEED,
    REPLAN_ID,
    episode_just_started,
    evaluation_contexts,
    require_kmpgym_env,
    require_positive,
    wilson_interval,
)
from kmpgym.envs.push_button_replan import PushButtonReplanSPDEnv
from kmpgym.task.hand_set import BASELINE_VIA_POINTS


def failure_counts(episodes: list[dict[str, Any]], task: Any) -> dict[str, int]:
    """How the unsolved episodes of :func:`run_method` failed: never pressed, pressed over
    the force budget (``task.force_limit_for`` the episode's required force), or pressed
    within it but side-loaded."""
    kinds = {"never pressed": 0, "over budget": 0, "side load": 0}
    for r in episodes:
        if r["is_success"]:
            continue
        if not r["pressed"]:
            kinds["never pressed"] += 1
        elif r["peak_force"] > task.force_limit_for(r["required_force"]):
            kinds["over budget"] += 1
        else:
            kinds["side load"] += 1
    return kinds


def run_method(
    env: Any, contexts: list[Any], act: Callable[[Any, np.ndarray], Any], seed: int = EVAL_SEED
) -> dict[str, Any]:
    """Runs one method on every context; ``act(env, obs)`` returns the step result, called
    until the episode ends (once for the one-shot envs). Context ``i`` is reset with the seed
    ``seed + i``, so that the env's own draws for it (perception error, sensor noise) are the
    same for every method (as in :class:`agents.common.FixedContexts`)."""
    rows = []
    for i, ctx in enumerate(contexts):
        obs, _ = env.reset(seed=seed + i, options={"context": ctx})
        reward, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, info = act(env, obs)
            reward += float(r)
            done = terminated or truncated
        rows.append(
            {
                "required_force": info["required_force"],
                "button_pos": list(ctx.button_pos),
                "reward": reward,
                "is_success": bool(info["is_success"]),
                "pressed": bool(info["pressed"]),
                "peak_force": info["peak_force"],
                "travel": info["travel"],
                "hold_time": info["hold_time"],
                "mean_stiffness": info["mean_stiffness"],
                "failure": info["failure"],
            }
        )
    k = sum(r["is_success"] for r in rows)
    lo, hi = wilson_interval(k, len(rows))
    return {
        "success_rate": k / len(rows),
        "success_ci95": [lo, hi],
        "mean_reward": float(np.mean([r["reward"] for r in rows])),
        "mean_peak_force": float(np.mean([r["peak_force"] for r in rows])),
        "mean_stiffness": float(np.nanmean([r["mean_stiffness"] for r in rows])),
        "episodes": rows,
    }


def policy_actor(policy: Any) -> Callable[[Any, np.ndarray], Any]:
    """``run_method``'s ``act`` for a policy with SB3's ``predict``: a recurrent one (the
    student) is told where each episode starts."""
    state: Any = None

    def act(env: Any, obs: np.ndarray) -> Any:
        nonlocal state
        start = np.array([episode_just_started(env)])
        action, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        return env.step(action)

    return act


ALGORITHM_KEYS = {"sac": ("target_entropy", "gradient_steps"), "ppo": ("n_epochs", "gae_lambda")}
"""Attributes that only that algorithm saves in its zip's ``data``: they identify it whatever
the policy class (PPO's ``ActorCriticPolicy`` lives in ``stable_baselines3.common``)."""
SBX_MODULES = {"sbx.sac.policies": "sbx_sac", "sbx.crossq.policies": "crossq"}
"""SBX's policies, by module: SBX saves the same ``data`` keys as SB3's SAC."""
OWN_POLICIES = {"agents.overlap.CrossQPolicy": "crossq", "agents.overlap.SACPolicy": "sbx_sac"}
"""kmpgym's subclasses of SBX's policies (``agents.overlap``), by module and name."""


def pickled_class_name(serialized: str) -> str | None:
    """``module.name`` of the class a base64 pickle (SB3's ``:serialized:``) refers to,
    read from its opcodes without unpickling it; ``None`` where it is not such a pickle."""
    import base64
    import binascii
    import pickletools

    try:
        ops = list(pickletools.genops(base64.b64decode(serialized, validate=True)))
    except (binascii.Error, ValueError, EOFError):
        return None
    strings = [arg for op, arg, _ in ops if isinstance(arg, str)]
    names = [op.name for op, _, _ in ops]
    if "STACK_GLOBAL" not in names or len(strings) < 2:
        return None
    return ".".join(strings[:2])


def algorithm_of(path: Path) -> str:
    """The name in ``agents.train.ALGOS`` of the algorithm that saved the SB3 zip at
    ``path``."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise SystemExit(f"{path}: not a Stable-Baselines3 model ({e})") from e
    if not isinstance(data, dict):
        raise SystemExit(
            f"{path}: not a Stable-Baselines3 model (its 'data' is a {type(data).__name__}, "
            "not an object)"
        )
    policy = data.get("policy_class", {})
    module = policy.get("__module__", "?") if isinstance(policy, dict) else "?"
    if module in SBX_MODULES:
        return SBX_MODULES[module]
    serialized = policy.get(":serialized:") if isinstance(policy, dict) else None
    own = pickled_class_name(serialized) if isinstance(serialized, str) else None
    if own in OWN_POLICIES:
        return OWN_POLICIES[own]
    matches = [name for name, keys in ALGORITHM_KEYS.items() if all(k in data for k in keys)]
    if len(matches) != 1 or module.startswith("sbx."):
        raise SystemExit(
            f"{path}: unsupported algorithm ({module}); kmpgym trains PPO, SAC, SBX SAC or CrossQ"
        )
    return matches[0]


def load_model(path: Path) -> Any:
    """Loads an SB3 model with the algorithm that saved it (``PPO.load`` would accept a SAC
    file and silently build a fresh policy), or a DAgger student (``model.pt``, a
    :class:`agents.distill.StudentPolicy`)."""
    from agents.train import algo_class

    if path.suffix == ".pt":
        from agents.distill import StudentPolicy

        try:
            return StudentPolicy.load(path)
        except Exception as e:  # not a student, truncated, ...
            raise SystemExit(
                f"{path}: cannot load this DAgger student ({type(e).__name__}: {e})"
            ) from e

    algo = algorithm_of(path)
    try:
        return algo_class(algo).load(path, device="cpu")
    except Exception as e:  # a missing or truncated policy.pth, a foreign zip, ...
        raise SystemExit(f"{path}: cannot load this {algo} model ({type(e).__name__}: {e})") from e


def methods(model_path: Path | None, want: set[str], seed: int) -> dict[str, Callable[..., Any]]:
    out: dict[str, Callable[..., Any]] = {}
    if "agent" in want and model_path is not None:
        out["agent"] = policy_actor(load_model(model_path))
    if "baseline" in want:
        out["baseline"] = lambda env, obs: env.unwrapped.step_via_points(list(BASELINE_VIA_POINTS))
    if "reproduction" in want:
        out["reproduction"] = lambda env, obs: env.unwrapped.step_via_points([])
    if "hold" in want:  # closed loop: a zero tangent holds the executed (prior) stiffness
        out["hold"] = lambda env, obs: env.step(np.zeros(env.action_space.shape, np.float32))
    if "random" in want:
        rng = np.random.default_rng(seed)

        def random_policy(env: Any, obs: np.ndarray) -> Any:
            a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            return env.step(a)

        out["random"] = random_policy
    return out


def markdown(results: dict[str, Any]) -> str:
    lines = [
        "| method | success rate | 95% CI | mean reward | mean peak force (N) "
        "| mean stiffness (N/m) |",
        "|---|---|---|---|---|---|",
    ]

    def num(r: dict[str, Any], key: str, fmt: str) -> str:
        return format(r[key], fmt) if key in r else "-"

    for name, r in results.items():
        lo, hi = r["success_ci95"]
        lines.append(
            f"| {name} | {100 * r['success_rate']:.0f}% | [{100 * lo:.0f}, {100 * hi:.0f}]% | "
            f"{num(r, 'mean_reward', '.3f')} | {num(r, 'mean_peak_force', '.1f')} | "
            f"{num(r, 'mean_stiffness', '.0f')} |"
        )
    return "\n".join(lines)


def plot(results: dict[str, Any], path: Path, evaluations: Path | None = None) -> Path | None:
    """Success rate against the required press force per method; with a training run's
    ``eval/evaluations.npz``, its learning curve beside it. None without matplotlib."""
    from kmpgym.plots import have_matplotlib, plot_learning_curve, pyplot

    if not have_matplotlib():
        return None
    plt = pyplot()
    edges = np.linspace(6, 30, 7)
    centres = 0.5 * (edges[1:] + edges[:-1])
    curve = evaluations is not None and evaluations.exists()
    fig, axes = plt.subplots(1, 2 if curve else 1, figsize=(11 if curve else 6, 4), squeeze=False)
    if curve:
        assert evaluations is not None
        plot_learning_curve(axes[0, 0], evaluations)
    ax = axes[0, -1]
    for name, r in results.items():
        f = np.array([e["required_force"] for e in r["episodes"]])
        s = np.array([e["is_success"] for e in r["episodes"]], float)
        idx = np.clip(np.digitize(f, edges) - 1, 0, len(centres) - 1)
        rate = [s[idx == i].mean() if np.any(idx == i) else np.nan for i in range(len(centres))]
        ax.plot(centres, 100 * np.array(rate), marker="o", label=name)
    n = len(next(iter(results.values()))["episodes"]) if results else 0
    ax.set(
        xlabel="required press force (N)",
        ylabel="success rate (%)",
        ylim=(-5, 105),
        title=f"success against the button's force ({n} held-out contexts)",
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_episodes(model: Path | None, seed: int, path: Path, env_id: str = ENV_ID) -> Path | None:
    """Figs. 9–10 style figure of one held-out context (the first evaluation context):
    reproduction, hand-set baseline and, with a model, the agent's via-points, side by side."""
    from kmpgym.plots import have_matplotlib, plot_push_button

    if not have_matplotlib():
        return None
    context = evaluation_contexts(1, seed)[0]
    env: Any = gym.make(env_id).unwrapped
    obs, _ = env.reset(seed=seed, options={"context": context})
    chosen: dict[str, list[Any]] = {"reproduction": [], "baseline": list(BASELINE_VIA_POINTS)}
    if model is not None:
        action, _ = load_model(model).predict(obs, deterministic=True)
        chosen["agent"] = env.via_points(action)
    attempts = {name: env.task.attempt(pts, record=True) for name, pts in chosen.items()}
    title = (
        f"one held-out context: button at ({', '.join(f'{v:.3f}' for v in context.button_pos)}) m, "
        f"{context.required_force:.1f} N to press"
    )
    return plot_push_button(
        attempts, path, title, chosen, context.required_force, env.safety_force_limit
    )


def plot_replan_episode(model: Path, seed: int, path: Path) -> Path | None:
    """One held-out context of the uncertain, fragile family in the closed-loop env: the
    prior's stiffness held ("hold") against the closed-loop agent, its via-points (one per
    decision) marked, side by side (Figs. 9–10 style)."""
    from kmpgym.plots import have_matplotlib, plot_push_button
    from kmpgym.task.prior import ViaPoint

    if not have_matplotlib():
        return None
    context = evaluation_contexts(1, seed)[0]
    env: Any = gym.make(REPLAN_ID).unwrapped
    policy = load_model(model)
    attempts, chosen = {}, {}
    for name in ("hold", "closed-loop agent"):
        obs, _ = env.reset(seed=seed, options={"context": context})
        done, points = False, []
        while not done:
            if name == "hold":
                action = np.zeros(env.action_space.shape, np.float32)
            else:
                action, _ = policy.predict(obs, deterministic=True)
            obs, _, done, _, info = env.step(action)
            if "via_point" in info:
                v = info["via_point"]
                points.append(ViaPoint(v["phase"], np.asarray(v["stiffness"])))
        attempts[name] = env.attempt()
        chosen[name] = points
    title = (
        f"closed loop, one held-out fragile button: {context.required_force:.1f} N to press, "
        f"peak force budget {env.force_limit:.1f} N"
    )
    return plot_push_button(attempts, path, title, chosen, context.required_force, env.force_limit)


def recorded_env_kwargs(model: Path, env_id: str) -> dict[str, Any] | None:
    """The env kwargs a model was trained with, from its run's ``run.json`` (or
    ``train_summary.json``) beside it or one folder up (``best/best_model.zip``): a model of
    the perceived frame or of per-axis gains is evaluated on the env it acts in. A model
    recorded for another env id is refused in one line."""
    for folder in (model.parent, model.parent.parent):
        for name in ("run.json", "train_summary.json"):
            path = folder / name
            if not path.exists():
                continue
            try:
                record = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            recorded = record.get("env_id")
            if recorded and recorded != env_id:
                raise SystemExit(
                    f"{model} was trained on {recorded} ({path}); evaluate it with --env {recorded}"
                )
            return record.get("env_kwargs") or None
    return None


def evaluate(
    model: Path | None,
    want: set[str],
    episodes: int,
    seed: int,
    out: Path,
    evaluations: Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
    figures: bool = True,
    env_id: str = ENV_ID,
    replan_model: Path | None = None,
) -> dict[str, Any]:
    """Runs the methods on ``episodes`` fixed contexts; writes ``evaluate.json``,
    ``evaluate.md`` and (``figures``) ``success_vs_force.png`` (with the learning curve of
    ``evaluations``, a training run's ``eval/evaluations.npz``, beside it) and
    ``push_button_episodes.png``. ``env_kwargs`` configure the env (e.g. ``n_via``).

    ``env_id`` may be a one-shot env or the closed-loop ``kmpgym/PushButtonReplanSPD-v0``
    (methods: agent, hold, random). With ``replan_model``, a closed-loop agent's rows
    ("closed-loop agent", "closed-loop hold") join a one-shot evaluation on the same contexts.
    """
    env = gym.make(env_id, **(env_kwargs or {}))
    closed_loop = isinstance(env.unwrapped, PushButtonReplanSPDEnv)
    if closed_loop:
        want = want - {"baseline", "reproduction"}
    contexts = evaluation_contexts(episodes, seed, env.unwrapped.contexts)  # type: ignore[attr-defined]
    results: dict[str, Any] = {}
    for name, act in methods(model, want, seed).items():
        t0 = time.perf_counter()
        results[name] = run_method(env, contexts, act, seed)
        results[name]["seconds"] = time.perf_counter() - t0
    env.close()
    if replan_model is not None:
        replan = gym.make(REPLAN_ID)
        for name, act in methods(replan_model, {"agent", "hold"}, seed).items():
            t0 = time.perf_counter()
            results[f"closed-loop {name}"] = run_method(replan, contexts, act, seed)
            results[f"closed-loop {name}"]["seconds"] = time.perf_counter() - t0
        replan.close()
    out.mkdir(parents=True, exist_ok=True)
    report = {
        "env_id": env_id,
        "env_kwargs": env_kwargs or {},  # what the episodes ran with (reports join on it)
        "episodes": episodes,
        "seed": seed,
        "methods": results,
    }
    (out / "evaluate.json").write_text(json.dumps(report, indent=2))
    (out / "evaluate.md").write_text(markdown(results) + "\n")
    if figures:
        plot(results, out / "success_vs_force.png", evaluations)
        if not closed_loop:
            plot_episodes(
                model if "agent" in want else None, seed, out / "push_button_episodes.png", env_id
            )
    return report


def read_optimizer_rows(
    path: Path, episodes: int, seed: int, env_id: str | None = None
) -> dict[str, Any]:
    """The CMA-ES oracle and blind rows of an ``agents.optimize`` report, checked (before any
    evaluation runs): a readable report scored on the same contexts (seed and count) as this
    evaluation, with a success rate and interval per row."""
    try:
        opt = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"--optimize {path}: not a readable agents.optimize report ({e})") from e
    if not isinstance(opt, dict):
        raise SystemExit(f"--optimize {path}: not an agents.optimize report (not an object)")
    if env_id is not None and opt.get("env_id") not in (None, env_id):
        raise SystemExit(
            f"--optimize {path} was made on {opt.get('env_id')}, not on {env_id}: its rows "
            "would compare other buttons"
        )
    if (opt.get("contexts_seed"), opt.get("contexts")) != (seed, episodes):
        raise SystemExit(
            f"{path} was scored on {opt.get('contexts')} contexts of seed "
            f"{opt.get('contexts_seed')}; evaluate with --seed {opt.get('contexts_seed')} "
            f"--episodes {opt.get('contexts')} to compare on the same contexts"
        )
    rows = {}
    for name in ("oracle", "blind"):
        row = opt.get(name)
        ok = (
            isinstance(row, dict)
            and isinstance(row.get("success_rate"), (int, float))
            and isinstance(row.get("success_ci95"), list)
            and len(row["success_ci95"]) == 2
        )
        if not ok:
            raise SystemExit(
                f"--optimize {path}: its {name!r} row is not a result (success_rate, "
                "success_ci95); rerun agents.optimize"
            )
        rows[f"CMA-ES {name}"] = row
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=ENV_ID, help="registered id (default: %(default)s)")
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument(
        "--replan-model",
        type=Path,
        default=None,
        help="a closed-loop agent (PushButtonReplanSPD-v0): its rows join on the same contexts",
    )
    parser.add_argument("--baseline", action="store_true")
    parser.add_argument("--reproduction", action="store_true")
    parser.add_argument("--random", action="store_true")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=EVAL_SEED)
    parser.add_argument("--out", type=Path, default=Path("runs/evaluate"))
    parser.add_argument(
        "--optimize",
        type=Path,
        default=None,
        help="an agents.optimize report: its CMA-ES oracle/blind rows join the table",
    )
    parser.add_argument(
        "--evaluations",
        type=Path,
        default=None,
        help="a training run's eval/evaluations.npz: its learning curve goes in the figure",
    )
    args = parser.parse_args(argv)
    require_kmpgym_env(args.env)
    require_positive(episodes=args.episodes)
    env_kwargs = None
    if args.model is not None:
        env_kwargs = recorded_env_kwargs(args.model, args.env)
    optimizer_rows = (
        read_optimizer_rows(args.optimize, args.episodes, args.seed, args.env)
        if args.optimize
        else {}
    )
    for model in (args.model, args.replan_model):
        if model is not None:
            load_model(model)  # a bad zip is refused before any evaluation
    want = {n for n in ("baseline", "reproduction", "random") if getattr(args, n)}
    if args.model is not None:
        want.add("agent")
    if not want:
        want = {"baseline", "reproduction", "random"} | ({"agent"} if args.model else set())
        if args.env == REPLAN_ID:
            want |= {"hold"}
    evaluations = args.evaluations
    if evaluations is None and args.model is not None:
        guess = args.model.parent / "eval" / "evaluations.npz"
        evaluations = guess if guess.exists() else None
    report = evaluate(
        args.model,
        want,
        args.episodes,
        args.seed,
        args.out,
        evaluations,
        env_kwargs=env_kwargs,
        env_id=args.env,
        replan_model=args.replan_model,
    )
    if optimizer_rows:
        report["methods"].update(optimizer_rows)
        (args.out / "evaluate.json").write_text(json.dumps(report, indent=2))
        (args.out / "evaluate.md").write_text(markdown(report["methods"]) + "\n")
    print(f"{args.env}: {args.episodes} fixed contexts (seed {args.seed})")
    print(markdown(report["methods"]))
    print(f"written: {args.out / 'evaluate.json'}, {args.out / 'evaluate.md'}")


if __name__ == "__main__":
    main()
