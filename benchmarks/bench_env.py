"""Environment and training throughput for ``kmpgym/PushButtonViaSPD-v0`` (issue targets).

    python benchmarks/bench_env.py [--episodes 40] [--train-steps 256] [--no-train]

Rows (one thread per process unless stated; medians of repeated runs):

* full episode: ``env.step`` (via-point decode + KMP adaptation and prediction of the
  2000-step stiffness profile + native execution + reward), against a physics-only replay of
  the same episode's recorded torques through MuJoCo's native open-loop ``rollout``;
* the stiffness profile alone (2 via-points, 2000 queries);
* the native vector env with 2 threads against one env, and SB3's ``SubprocVecEnv``; the
  env's own loop two at a time (free threads, threads in lock-step, processes: see
  ``benchmarks/parallel.py``), all next to the machine's 2-worker limit of the same run;
* SB3 SAC and PPO training with the default vector env (timesteps/s incl. gradient updates).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# First: agents.common pins one thread per process before numpy loads.
from agents.common import ENV_ID, MAKE_ID  # noqa: I001

import gymnasium as gym
import mujoco
import mujoco.rollout
import numpy as np

BEFORE = {
    "episode": "7.5×",
    "profile": "8 ms",
    "vector": "subprocesses 1.9×",
}


def median_time(fn, repeats: int = 7, number: int = 1) -> float:
    fn()
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter() - t0) / number)
    return statistics.median(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--train-steps", type=int, default=256)
    parser.add_argument("--no-train", action="store_true")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rows: list[tuple[str, str, str, str]] = []

    env = gym.make(MAKE_ID).unwrapped
    env.reset(seed=0)
    action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
    t_step = median_time(lambda: env.step(action), number=5)
    # The same episode recorded, then its torques replayed open loop by native MuJoCo.
    points = env.via_points(action)
    task = env.task
    profile, _ = task.executed_profile(points)
    _, traces = task.sim.run(task.desired_path, profile, record=True, spd_checked=True)
    assert traces is not None
    sim = task.sim
    sim.reset(task.desired_path[0])
    state = np.zeros(mujoco.mj_stateSize(sim.model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(sim.model, sim.data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    control = np.zeros((1, len(traces.torque), sim.model.nu))
    control[0, :, :7] = traces.torque
    data = mujoco.MjData(sim.model)
    t_physics = median_time(
        lambda: mujoco.rollout.rollout(sim.model, data, state[None], control), number=5
    )
    rows.append(
        (
            "full episode / physics-only replay of its torques",
            BEFORE["episode"],
            f"{t_step / t_physics:.2f}× ({1e3 * t_step:.1f} ms / {1e3 * t_physics:.1f} ms)",
            "≤ 1.5×",
        )
    )
    t_profile = median_time(lambda: task.executed_profile(points), number=20)
    rows.append(
        (
            "stiffness profile, 2 via + 2000 queries",
            BEFORE["profile"],
            f"{1e3 * t_profile:.2f} ms",
            "≤ 1.5 ms",
        )
    )

    def rate(venv, n_envs: int) -> float:
        venv.reset()
        acts = [rng.uniform(-1, 1, (n_envs, 14)).astype(np.float32) for _ in range(args.episodes)]
        venv.step(acts[0])
        t0 = time.perf_counter()
        for a in acts:
            venv.step(a)
        return n_envs * len(acts) / (time.perf_counter() - t0)

    single = gym.make_vec(ENV_ID, num_envs=1, vectorization_mode="vector_entry_point")
    r1 = rate(single, 1)
    single.close()
    native = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    r2 = rate(native, 2)
    native.close()
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    sub = make_vec_env(MAKE_ID, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    rs = rate(sub, 2)
    sub.close()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from parallel import LOOP_ROWS, env_loop_scaling, parallel_limit

    limit = parallel_limit()
    loops = env_loop_scaling(ENV_ID, decisions=max(10, args.episodes))
    rows.append(
        (
            "vector env, 2 threads, episodes/s vs one env",
            BEFORE["vector"],
            f"{r2 / r1:.2f}× ({r2:.0f}/s vs {r1:.0f}/s; SubprocVecEnv {rs:.0f}/s = "
            f"{rs / r1:.2f}×); {100 * r2 / r1 / limit:.0f} % of this run's 2-worker limit "
            f"{limit:.2f}×",
            "≥ 90 % of the limit, without subprocesses",
        )
    )
    one = loops["one"]
    for name in LOOP_ROWS:
        rows.append(
            (
                f"the env's own loop (no vector env), 2 envs: {name}",
                "-",
                f"{loops[name] / one:.2f}× ({loops[name]:.1f}/s vs {one:.1f}/s); "
                f"{100 * loops[name] / one / limit:.0f} % of the limit",
                "-",
            )
        )

    if not args.no_train:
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
            rows.append(
                (
                    f"SB3 {algo.upper()} training, native vector env (2 envs)",
                    "SAC 6.7, PPO 7.0 timesteps/s",
                    f"{s['timesteps_per_second']:.1f} timesteps/s",
                    "-",
                )
            )

    print(f"one step = one 4 s episode (2000 control steps of 2 ms); mujoco {mujoco.__version__}")
    print("| workload | before | now | target |")
    print("|---|---|---|---|")
    for name, before, now, target in rows:
        print(f"| {name} | {before} | {now} | {target} |")


if __name__ == "__main__":
    main()
