"""Train an SB3 agent on ``kmpgym/PushButtonViaSPD-v0``.

    python -m agents.train [--algo sac|ppo] [--vec-env native|subproc|dummy]
                           [--n-timesteps N] [--seed S]
                           [--log-folder DIR] [--resume] [--eval-episodes 30]

Hyperparameters come from ``agents/hyperparams/<algo>.yml`` (keyed by env id). Training
envs run in kmpgym's native vector env (``--vec-env native``, one process, parallel native
threads; ``subproc`` and ``dummy`` select SB3's ``SubprocVecEnv``/``DummyVecEnv``) and are
monitored with ``info_keywords=("is_success",)``; an
``EvalCallback`` evaluates on fixed seeded contexts and logs ``eval/success_rate``;
TensorBoard logs go to ``DIR/tb``; checkpoints (with the replay buffer for SAC) go to
``DIR/checkpoints`` and ``--resume`` continues from the newest one without losing steps.
"""

from __future__ import annotations

import argparse
import json
import re
import time
import warnings
from pathlib import Path
from typing import Any

from agents.common import ENV_ID, MAKE_ID, FixedContexts, evaluation_contexts, load_hyperparams

ALGOS = ("ppo", "sac")
VEC_ENVS = ("native", "subproc", "dummy")


def algo_class(name: str) -> Any:
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[name]


def latest_checkpoint(folder: Path) -> tuple[Path, int] | None:
    """Newest ``model_<steps>_steps.zip`` in ``folder``."""
    best = None
    for p in folder.glob("model_*_steps.zip"):
        m = re.fullmatch(r"model_(\d+)_steps\.zip", p.name)
        if m and (best is None or int(m.group(1)) > best[1]):
            best = (p, int(m.group(1)))
    return best


def make_eval_env(n_episodes: int, seed: int) -> Any:
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    contexts = evaluation_contexts(n_episodes)

    def thunk() -> gym.Env:  # type: ignore[type-arg]
        return Monitor(FixedContexts(gym.make(MAKE_ID), contexts), info_keywords=("is_success",))

    env = DummyVecEnv([thunk])
    env.seed(seed)
    return env


def make_train_env(vec_env: str, n_envs: int, seed: int, monitor_dir: Path) -> Any:
    """The training ``VecEnv``: native (default), subprocess or in-process, monitored."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    monitor_dir.mkdir(parents=True, exist_ok=True)
    if vec_env == "native":
        from agents.vec_env import NativeVecEnv

        env = NativeVecEnv(ENV_ID, n_envs)
        env.seed(seed)
        return VecMonitor(env, str(monitor_dir / "monitor"), info_keywords=("is_success",))
    return make_vec_env(
        MAKE_ID,
        n_envs=n_envs,
        seed=seed,
        vec_env_cls=SubprocVecEnv if vec_env == "subproc" else DummyVecEnv,
        monitor_dir=str(monitor_dir),
        monitor_kwargs={"info_keywords": ("is_success",)},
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
    vec_env: str = "native",
) -> dict[str, Any]:
    """Trains (or resumes) and returns a summary; the final model is ``DIR/model.zip``."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback

    torch.set_num_threads(1)
    # The eval env is a DummyVecEnv (fixed contexts, in-process) on purpose.
    warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
    hp = load_hyperparams(algo)  # keyed by the registered id
    total = int(n_timesteps if n_timesteps is not None else hp.pop("n_timesteps"))
    hp.pop("n_timesteps", None)
    envs = int(n_envs if n_envs is not None else hp.pop("n_envs", 1))
    hp.pop("n_envs", None)
    policy = hp.pop("policy", "MlpPolicy")
    log_folder.mkdir(parents=True, exist_ok=True)
    ckpt_dir = log_folder / "checkpoints"

    env = make_train_env(vec_env, envs, seed, log_folder / "monitor")
    eval_env = make_eval_env(eval_episodes, seed)
    cls = algo_class(algo)
    done = 0
    found = latest_checkpoint(ckpt_dir) if resume else None
    if found is not None:
        path, done = found
        model = cls.load(path, env=env, tensorboard_log=str(log_folder / "tb"))
        buffer = ckpt_dir / f"model_replay_buffer_{done}_steps.pkl"
        if algo == "sac" and buffer.exists():
            model.load_replay_buffer(buffer)
        if verbose:
            print(f"resuming from {path} ({done} steps done)")
    else:
        model = cls(policy, env, seed=seed, verbose=0, tensorboard_log=str(log_folder / "tb"), **hp)
    save_every = max(envs, (eval_freq or max(total // 10, 100)) // envs)
    callbacks = CallbackList(
        [
            CheckpointCallback(
                save_freq=save_every,
                save_path=str(ckpt_dir),
                name_prefix="model",
                save_replay_buffer=algo == "sac",
            ),
            EvalCallback(
                eval_env,
                n_eval_episodes=eval_episodes,
                eval_freq=save_every,
                deterministic=True,
                best_model_save_path=str(log_folder / "best"),
                log_path=str(log_folder / "eval"),
                verbose=0,
            ),
        ]
    )
    t0 = time.perf_counter()
    remaining = max(0, total - done)
    if remaining:
        model.learn(
            total_timesteps=remaining,
            callback=callbacks,
            progress_bar=progress_bar,
            reset_num_timesteps=found is None,
            tb_log_name=f"{algo}_{seed}",
        )
    elapsed = time.perf_counter() - t0
    model.save(log_folder / "model.zip")
    env.close()
    eval_env.close()
    summary = {
        "algo": algo,
        "vec_env": vec_env,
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=ALGOS, default="sac")
    parser.add_argument("--vec-env", choices=VEC_ENVS, default="native")
    parser.add_argument("--n-timesteps", type=int, default=None, help="default: from the YAML")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--log-folder", type=Path, default=Path("runs/train"))
    parser.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    parser.add_argument("--eval-episodes", type=int, default=30)
    parser.add_argument("--eval-freq", type=int, default=None, help="timesteps between evals")
    parser.add_argument("--n-envs", type=int, default=None)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    summary = train(
        args.algo,
        args.n_timesteps,
        args.seed,
        args.log_folder,
        args.resume,
        args.eval_episodes,
        args.eval_freq,
        args.n_envs,
        progress_bar=not args.no_progress,
        vec_env=args.vec_env,
    )
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
