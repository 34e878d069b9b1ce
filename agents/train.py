"""Train an SB3 agent on a kmpgym push-button env (``kmpgym/PushButtonViaSPD-v0`` by default).

    python -m agents.train [--env ID] [--algo sac|ppo|crossq|sbx_sac|dagger]  (default: per id)
                           [--vec-env native|subproc|dummy] [--n-timesteps N] [--seed S]
                           [--log-folder DIR] [--resume] [--eval-episodes 30]
                           [--env-kwargs '{"action": "diagonal-task"}']
                           [--demos runs/oracle_rollouts/rollouts.npz --demo-fraction 0.5]

Hyperparameters come from ``agents/hyperparams/<algo>.yml`` (keyed by env id). Training
envs run in kmpgym's native vector env (``--vec-env native``, one process, parallel
native threads, for the one-shot and the closed-loop envs alike; ``subproc`` and ``dummy``
select SB3's ``SubprocVecEnv``/``DummyVecEnv``) and are monitored with
``info_keywords=("is_success",)``; an
``EvalCallback`` evaluates on fixed seeded contexts and logs ``eval/success_rate``;
TensorBoard logs go to ``DIR/tb``; checkpoints (with the off-policy replay buffer) go to
``DIR/checkpoints`` and ``--resume`` continues from the newest one without losing steps.
``--demos`` (CrossQ) mixes oracle rollouts (``agents.oracle_rollouts``) into every batch,
``--demo-fraction`` of its rows (RLPD's symmetric sampling); the file is read again on resume.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.common import (
    ENV_ID,
    FixedContexts,
    default_algo,
    env_kwargs_json,
    evaluation_contexts,
    load_hyperparams,
    require_env_kwargs,
    require_kmpgym_env,
    require_positive,
)
from agents.persistence import (
    RUN_FILE,
    check_resumable_logs,
    check_resume_identity,
    load_latest_valid,
    restore_env_rng,
    trim_monitor_to_checkpoint,
)

ALGOS = ("ppo", "sac", "crossq", "sbx_sac", "dagger")
"""``ppo``/``sac``: Stable-Baselines3 (torch); ``crossq``/``sbx_sac``: SBX, SB3's JAX
implementations with the same API and hyperparameter names (CrossQ: Bhatt et al., ICLR 2024);
``dagger``: :class:`agents.distill.DAgger`, a student of the sensed-spring controller told the
truth (its budget is labelled decisions; envs whose action is anchored at that controller)."""
OVERLAPPED = ("crossq", "sbx_sac")
"""The SBX learners whose updates run beside the env steps (:mod:`agents.overlap`)."""
VEC_ENVS = ("native", "subproc", "dummy")
MONITOR_KEYWORDS = ("is_success", "required_force")
"""``info`` entries the monitor CSVs record per episode (the context's force too: a resumed
run can be checked not to repeat earlier contexts)."""


def algo_class(name: str) -> Any:
    if name == "dagger":
        from agents.distill import DAgger

        return DAgger
    if name in OVERLAPPED:
        _quiet_jax()
        from agents.overlap import OverlappedCrossQ, OverlappedSAC

        return {"crossq": OverlappedCrossQ, "sbx_sac": OverlappedSAC}[name]
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[name]


def _quiet_jax() -> None:
    """JAX on the CPU, without its accelerator probing messages, with XLA's compiled updates
    cached on disk (~10 s of compilation per run otherwise; outside the checkout)."""
    import os

    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "kmpgym" / "jax"
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(cache))


POSITIVE_HYPERPARAMS = ("learning_rate", "batch_size", "buffer_size", "n_steps", "n_epochs")


def check_hyperparams(cls: Any, algo: str, env_id: str, hp: dict[str, Any]) -> None:
    """The YAML entry must name arguments of the algorithm and hold values in range (a typo
    or a negative batch size is a one-line refusal, not a silent default or a crash later)."""
    import inspect

    where = f"agents/hyperparams/{algo}.yml, {env_id}"
    accepted: set[str] = set()
    for klass in cls.__mro__:  # a subclass taking **kwargs passes them on to its base
        if "__init__" not in vars(klass):
            continue
        params = inspect.signature(klass.__init__).parameters
        variadic = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
        accepted |= {k for k, v in params.items() if v.kind not in variadic}
        if not any(v.kind == v.VAR_KEYWORD for v in params.values()):
            break
    accepted -= {"self", "env", "policy"}
    unknown = sorted(set(hp) - accepted)
    if unknown:
        raise SystemExit(f"{where}: {unknown} are not arguments of {cls.__name__}")
    for key in POSITIVE_HYPERPARAMS:
        value = hp.get(key)
        if value is not None and not callable(value):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise SystemExit(f"{where}: {key} must be a number > 0, got {value!r}")
    gamma = hp.get("gamma")
    if gamma is not None and not (isinstance(gamma, (int, float)) and 0.0 <= gamma <= 1.0):
        raise SystemExit(f"{where}: gamma must be in [0, 1], got {gamma!r}")
    check_settings = getattr(cls, "check_settings", None)  # a learner's own ranges (DAgger)
    if check_settings is not None:
        try:
            check_settings(**hp)
        except ValueError as e:
            raise SystemExit(f"{where}: {e}") from None


def with_overrides(entry: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A YAML entry with ``--hyperparams`` applied (``n_timesteps`` and ``n_envs`` have flags
    of their own and are refused here)."""
    for key in ("n_timesteps", "n_envs"):
        if key in overrides:
            raise SystemExit(
                f"--hyperparams {key!r}: give --{key.replace('_', '-')} instead (it is no "
                "argument of the algorithm)"
            )
    return {**entry, **overrides}


def default_vec_env(env_id: str) -> str:
    """``native`` for the envs with kmpgym's vector entry point, ``dummy`` otherwise."""
    import gymnasium as gym

    return "native" if gym.spec(env_id).vector_entry_point else "dummy"


def make_eval_env(
    n_episodes: int, seed: int, env_kwargs: dict[str, Any] | None = None, env_id: str = ENV_ID
) -> Any:
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    def thunk() -> gym.Env:  # type: ignore[type-arg]
        env = gym.make(f"kmpgym:{env_id}", **(env_kwargs or {}))
        # Drawn like the env draws its episodes (e.g. the tilted family's axes).
        contexts = evaluation_contexts(n_episodes, distribution=env.unwrapped.contexts)  # type: ignore[attr-defined]
        return Monitor(FixedContexts(env, contexts), info_keywords=("is_success",))

    env = DummyVecEnv([thunk])
    env.seed(seed)
    return env


def make_train_env(
    vec_env: str,
    n_envs: int,
    seed: int,
    monitor_dir: Path,
    append: bool = False,
    env_kwargs: dict[str, Any] | None = None,
    env_id: str = ENV_ID,
) -> Any:
    """The training ``VecEnv``: native (default), subprocess or in-process, monitored;
    ``append`` continues the monitor CSVs of an earlier run instead of truncating them."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.monitor import ResultsWriter
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    monitor_dir.mkdir(parents=True, exist_ok=True)
    keywords = MONITOR_KEYWORDS
    if vec_env == "native":
        from agents.vec_env import NativeVecEnv

        env = NativeVecEnv(env_id, n_envs, env_kwargs)
        if not append:  # a resumed run continues the saved streams instead
            env.seed(seed)
        monitored = VecMonitor(env, None, info_keywords=keywords)
        # VecMonitor always truncates its file: open the writer here, appending on resume.
        monitored.results_writer = ResultsWriter(
            str(monitor_dir / "monitor"),
            header={"t_start": monitored.t_start, "env_id": env_id},
            extra_keys=keywords,
            override_existing=not append,
        )
        return monitored
    return make_vec_env(
        f"kmpgym:{env_id}",
        n_envs=n_envs,
        seed=None if append else seed,
        env_kwargs=env_kwargs,
        vec_env_cls=SubprocVecEnv if vec_env == "subproc" else DummyVecEnv,
        monitor_dir=str(monitor_dir),
        monitor_kwargs={"info_keywords": keywords, "override_existing": not append},
    )


def train(
    algo: str = "sac",
    n_timesteps: int | None = None,
    seed: int = 0,
    log_folder: Path = Path("runs/train"),
    resume: bool = False,
    eval_episodes: int = 30,
    eval_freq: int | None = None,
    n_envs: int | None = None,
    progress_bar: bool = True,
    verbose: int = 1,
    vec_env: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    env_id: str = ENV_ID,
    n_evals: int = 10,
    restart: bool = False,
    on_checkpoint: Callable[[int], None] | None = None,
    sequential_updates: bool = False,
    demos: Path | None = None,
    demo_fraction: float = 0.5,
    hyperparams: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Trains (or resumes) and returns a summary; the final model is ``DIR/model.zip``.

    ``hyperparams`` override the YAML entry's values key by key (RL Zoo's
    ``--hyperparams``), checked like the entry; a run records them, and a resume must give
    the same.

    Evaluations (and checkpoints) come every ``eval_freq`` timesteps, by default ``n_evals``
    times over the budget.

    Resuming loads the newest readable checkpoint (skipping corrupt ones with a warning),
    continues the training envs' context streams saved with it, stops at ``n_timesteps`` in
    total, and appends to the monitor CSVs and the evaluation log instead of overwriting them.
    A checkpoint counts as usable when its model, its replay buffer (off-policy) and its env
    streams all load. Without a usable one, ``resume`` refuses (``SystemExit``, the logs
    untouched) unless ``restart`` is set, which starts afresh and overwrites them.
    ``on_checkpoint(steps)`` is called after each checkpoint and its evaluation are written
    (``agents.sweep`` hands them to Ray Tune from there).

    CrossQ and SBX's SAC run their updates beside the env steps (:mod:`agents.overlap`);
    ``sequential_updates`` gives SBX's loop unchanged (both are reproducible for a seed on one
    machine).
    """
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    from agents.callbacks import (
        CheckpointWithRng,
        ContinuingEvalCallback,
        NotifyCheckpoint,
        ProgressLines,
    )

    require_kmpgym_env(env_id)
    require_positive(
        n_timesteps=n_timesteps,
        eval_episodes=eval_episodes,
        eval_freq=eval_freq,
        n_envs=n_envs,
        n_evals=n_evals,
    )

    torch.set_num_threads(1)
    # The eval env is a DummyVecEnv (fixed contexts, in-process) on purpose.
    warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
    vec_env_given = vec_env is not None
    vec_env = vec_env or default_vec_env(env_id)
    hp = load_hyperparams(algo, env_id)  # keyed by the registered id
    overrides = dict(hyperparams or {})
    hp = with_overrides(hp, overrides)
    total = int(n_timesteps if n_timesteps is not None else hp.pop("n_timesteps"))
    hp.pop("n_timesteps", None)
    envs = int(n_envs if n_envs is not None else hp.pop("n_envs", 1))
    hp.pop("n_envs", None)
    policy = hp.pop("policy", "MlpPolicy")
    ckpt_dir = log_folder / "checkpoints"
    for folder in (log_folder, ckpt_dir, log_folder / "monitor", log_folder / "eval"):
        if folder.exists() and not folder.is_dir():
            raise SystemExit(f"{folder} is a file, not a folder: move it away or pick --log-folder")

    identity = {
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": env_kwargs or {},
        "seed": seed,
        "eval_episodes": eval_episodes,
    }
    if sequential_updates:
        if algo not in OVERLAPPED:
            raise SystemExit(
                f"--sequential-updates is for {' and '.join(OVERLAPPED)}; {algo} updates "
                "sequentially"
            )
        hp["overlap_updates"] = False
        identity["sequential_updates"] = True  # recorded only when set: older runs resume
    if demos is not None:
        if algo not in OVERLAPPED or sequential_updates:
            raise SystemExit(
                "--demos mixes into the overlapped updates: --algo crossq or sbx_sac, without "
                "--sequential-updates"
            )
        if not Path(demos).is_file():
            raise SystemExit(f"--demos {demos}: no such file (agents.oracle_rollouts writes one)")
        if not 0.0 < demo_fraction < 1.0:
            raise SystemExit(f"--demo-fraction must be in (0, 1), got {demo_fraction}")
        hp["demos"], hp["demo_fraction"] = str(demos), float(demo_fraction)
        # Recorded only when set: older runs resume.
        identity["demos"], identity["demo_fraction"] = str(demos), float(demo_fraction)
    if overrides:
        identity["hyperparams"] = overrides  # recorded only when set: older runs resume
    if algo == "dagger":
        return _train_dagger(
            hp,
            total,
            seed,
            log_folder,
            resume,
            restart,
            identity,
            eval_episodes,
            env_kwargs,
            env_id,
            on_checkpoint,
            verbose,
            vec_env_given,
            n_envs,
        )
    if resume:
        check_resume_identity(log_folder, identity)
    cls = algo_class(algo)
    check_hyperparams(cls, algo, env_id + (" with --hyperparams" if overrides else ""), hp)
    off_policy = algo != "ppo"
    done = 0
    # Load before touching any log: a failed resume must not truncate the monitor files.
    found = load_latest_valid(cls, ckpt_dir, verbose, off_policy, envs) if resume else None
    if resume and found is None and not restart:
        raise SystemExit(
            f"--resume: no usable {algo} checkpoint in {ckpt_dir} (see the warnings above); "
            "nothing was changed. Pass --restart to start afresh and overwrite this run's logs"
        )
    if found is not None:
        try:
            check_resumable_logs(log_folder)
        except SystemExit:
            if not restart:
                raise
            found = None  # --restart: start afresh on purpose
    log_folder.mkdir(parents=True, exist_ok=True)
    (log_folder / RUN_FILE).write_text(json.dumps(identity, indent=2))
    if found is not None:
        moved = trim_monitor_to_checkpoint(log_folder / "monitor", ckpt_dir, found[2])
        if moved and verbose:
            print(f"{moved} episode(s) logged after that checkpoint moved to monitor/*.after_*")
    env = make_train_env(
        vec_env,
        envs,
        seed,
        log_folder / "monitor",
        append=found is not None,
        env_kwargs=env_kwargs,
        env_id=env_id,
    )
    eval_env = make_eval_env(eval_episodes, seed, env_kwargs, env_id)
    if found is not None:
        model, path, _, streams = found
        done = int(model.num_timesteps)
        model.set_env(env)
        model.tensorboard_log = str(log_folder / "tb")
        restored = restore_env_rng(env, streams)
        if verbose:
            print(
                f"resuming from {path} ({done} steps done"
                + (", env streams continued)" if restored else ", no saved env streams)")
            )
    else:
        if resume and verbose:
            print(f"no usable checkpoint in {ckpt_dir}: --restart, starting afresh")
        model = cls(policy, env, seed=seed, verbose=0, tensorboard_log=str(log_folder / "tb"), **hp)
    save_every = max(envs, (eval_freq or max(total // n_evals, 100)) // envs)
    if "n_steps" in hp:
        # On-policy algorithms learn in whole rollouts (n_steps calls): checkpoints fall on
        # rollout boundaries, so a resumed run stops at the same total as an uninterrupted one
        # (a total that is no multiple of n_steps × n_envs is rounded up, as SB3 does).
        n_steps = int(hp["n_steps"])
        save_every = max(n_steps, save_every // n_steps * n_steps)
    evaluations = ContinuingEvalCallback(
        eval_env,
        n_eval_episodes=eval_episodes,
        eval_freq=save_every,
        deterministic=True,
        best_model_save_path=str(log_folder / "best"),
        log_path=str(log_folder / "eval"),
        verbose=0,
        resumed_from=done if resume else None,
    )
    checkpoints_cb = CheckpointWithRng(
        save_freq=save_every,
        save_path=str(ckpt_dir),
        name_prefix="model",
        save_replay_buffer=off_policy,
        monitor_dir=log_folder / "monitor",
    )
    callback_list = [checkpoints_cb, evaluations]
    if on_checkpoint is not None:
        callback_list.append(NotifyCheckpoint(save_every, on_checkpoint))
    # SB3's progress bar draws on a terminal only; elsewhere (a log file, CI) print lines.
    bar = progress_bar and sys.stdout.isatty()
    if progress_bar and not bar:
        callback_list.append(ProgressLines(total, evaluations))
    callbacks = CallbackList(callback_list)
    t0 = time.perf_counter()
    remaining = max(0, total - done)
    if remaining:
        # With reset_num_timesteps=False, SB3 counts total_timesteps on top of the steps done.
        model.learn(
            total_timesteps=remaining,
            callback=callbacks,
            progress_bar=bar,
            reset_num_timesteps=found is None,
            tb_log_name=f"{algo}_{seed}",
        )
    elapsed = time.perf_counter() - t0
    model.save(log_folder / "model.zip")
    env.close()
    eval_env.close()
    summary = {
        "algo": algo,
        "env_id": env_id,
        "vec_env": vec_env,
        "env_kwargs": env_kwargs or {},
        "seed": seed,
        "n_timesteps": total,
        "resumed_from": done,
        "num_timesteps": int(model.num_timesteps),
        "train_seconds": elapsed,
        "timesteps_per_second": remaining / elapsed if elapsed > 0 and remaining else None,
        "model": str(log_folder / "model.zip"),
    }
    (log_folder / "train_summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _train_dagger(
    hp: dict[str, Any],
    total: int,
    seed: int,
    log_folder: Path,
    resume: bool,
    restart: bool,
    identity: dict[str, Any],
    eval_episodes: int,
    env_kwargs: dict[str, Any] | None,
    env_id: str,
    on_checkpoint: Callable[[int], None] | None,
    verbose: int,
    vec_env_given: bool,
    n_envs: int | None,
) -> dict[str, Any]:
    """:func:`train` for ``dagger``: its rounds are its checkpoints (``DIR/checkpoints``),
    its student ``DIR/model.pt``. It collects in one env, in the calling thread."""
    from agents.distill import DAgger, completed_rounds, make_dagger, train_dagger

    if vec_env_given or (n_envs or 1) > 1:
        raise SystemExit(
            "dagger rolls its episodes out in one env (the teacher labels each decision): "
            "leave out --vec-env and --n-envs"
        )
    hp.pop("policy", None)
    check_hyperparams(DAgger, "dagger", env_id, hp)
    ckpt_dir = log_folder / "checkpoints"
    if resume:
        check_resume_identity(log_folder, identity)
        if not completed_rounds(ckpt_dir) and not restart:
            raise SystemExit(
                f"--resume: no complete dagger round in {ckpt_dir}; nothing was changed. Pass "
                "--restart to start afresh"
            )
    elif completed_rounds(ckpt_dir):  # a fresh run would silently continue them
        raise SystemExit(
            f"{ckpt_dir} holds the rounds of an earlier dagger run: pass --resume to continue "
            "it, or pick another --log-folder"
        )
    learner, rounds = make_dagger(env_id, env_kwargs or {}, hp, total, seed)
    log_folder.mkdir(parents=True, exist_ok=True)
    (log_folder / RUN_FILE).write_text(json.dumps(identity, indent=2))
    summary = train_dagger(
        learner, rounds, env_id, env_kwargs or {}, log_folder, eval_episodes, on_checkpoint, verbose
    )
    summary["n_timesteps"] = total
    (log_folder / "train_summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=ENV_ID, help="registered id (default: %(default)s)")
    parser.add_argument(
        "--algo", choices=ALGOS, default=None, help="default: the id's measured learner"
    )
    parser.add_argument(
        "--vec-env", choices=VEC_ENVS, default=None, help="default: native where available"
    )
    parser.add_argument("--n-timesteps", type=int, default=None, help="default: from the YAML")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--log-folder", type=Path, default=Path("runs/train"))
    parser.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    parser.add_argument(
        "--restart",
        action="store_true",
        help="with --resume: start afresh (overwriting the logs) when no checkpoint is usable",
    )
    parser.add_argument("--eval-episodes", type=int, default=30)
    parser.add_argument("--eval-freq", type=int, default=None, help="timesteps between evals")
    parser.add_argument("--n-envs", type=int, default=None)
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--sequential-updates",
        action="store_true",
        help="CrossQ, SBX SAC: SBX's loop, each update after the env steps (default: beside)",
    )
    parser.add_argument(
        "--demos",
        type=Path,
        default=None,
        help="CrossQ, SBX SAC: oracle rollouts (agents.oracle_rollouts) mixed into each batch",
    )
    parser.add_argument(
        "--demo-fraction", type=float, default=0.5, help="share of each batch from --demos"
    )
    parser.add_argument(
        "--env-kwargs",
        type=env_kwargs_json,
        default={},
        help='JSON env arguments, e.g. \'{"action": "diagonal-task"}\'',
    )
    parser.add_argument(
        "--hyperparams",
        type=env_kwargs_json,
        default={},
        help="JSON overrides of the YAML entry, e.g. '{\"gradient_steps\": 4}'",
    )
    args = parser.parse_args(argv)
    require_kmpgym_env(args.env)
    require_env_kwargs(args.env, args.env_kwargs)
    summary = train(
        args.algo or default_algo(args.env),
        args.n_timesteps,
        args.seed,
        args.log_folder,
        args.resume,
        args.eval_episodes,
        args.eval_freq,
        args.n_envs,
        progress_bar=not args.no_progress,
        vec_env=args.vec_env,
        env_id=args.env,
        restart=args.restart,
        env_kwargs=args.env_kwargs or None,
        sequential_updates=args.sequential_updates,
        demos=args.demos,
        demo_fraction=args.demo_fraction,
        hyperparams=args.hyperparams or None,
    )
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
