"""Environment and training throughput for ``kmpgym/PushButtonViaSPD-v0``.

    python benchmarks/bench_env.py [--episodes 16] [--train-steps 256]

Rows: one env in this process; two SubprocVecEnv workers; the physics-only limit (mj_step
for an episode's 2000 steps, one core); SB3 SAC and PPO training (timesteps/s, 2 workers,
default hyperparameters, including their gradient updates).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# First: agents.common pins one thread per process before numpy loads.
from agents.common import MAKE_ID  # noqa: I001

import gymnasium as gym
import mujoco
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--train-steps", type=int, default=256)
    args = parser.parse_args()
    rows = []

    env = gym.make(MAKE_ID)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(args.episodes):
        env.reset()
        env.step(rng.uniform(-1, 1, 14).astype(np.float32))
    rows.append(("1 env, this process", args.episodes / (time.perf_counter() - t0)))

    sim = env.unwrapped.task.sim
    m, d = sim.model, sim.data
    t0 = time.perf_counter()
    for _ in range(4):
        mujoco.mj_resetData(m, d)
        for _ in range(2000):
            mujoco.mj_step(m, d)
    physics = 4 / (time.perf_counter() - t0)
    env.close()

    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(MAKE_ID, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    venv.reset()
    venv.step(np.zeros((2, 14), np.float32))
    n = max(2, args.episodes // 2)
    t0 = time.perf_counter()
    for _ in range(n):
        venv.step(rng.uniform(-1, 1, (2, 14)).astype(np.float32))
    rows.append(("2 envs, SubprocVecEnv", 2 * n / (time.perf_counter() - t0)))
    venv.close()
    rows.append(("physics only (mj_step, 1 core)", physics))

    from agents.train import train

    for algo in ("sac", "ppo"):
        with tempfile.TemporaryDirectory() as tmp:
            s = train(
                algo,
                args.train_steps,
                0,
                Path(tmp),
                eval_episodes=2,
                eval_freq=10 * args.train_steps,
                progress_bar=False,
                verbose=0,
            )
        rows.append((f"SB3 {algo.upper()} training, 2 workers", s["timesteps_per_second"]))

    print("one step = one 4 s episode (2000 control steps of 2 ms)")
    print("| setting | episodes (env steps) per second |")
    print("|---|---|")
    for name, rate in rows:
        print(f"| {name} | {rate:.2f} |")


if __name__ == "__main__":
    main()
