"""Training decisions/s of the closed-loop default with and without the overlapped updates.

    python benchmarks/bench_training.py [--decisions 6000] [--env kmpgym/PushButtonReplanSPD-v0]

CrossQ with the id's YAML hyperparameters on the native vector env (2 envs, 2 threads), timed
from 400 decisions after ``learning_starts`` (every decision then pays its update, and the
update's compilations, one per policy-delay phase, are behind): SBX's sequential loop
(``overlap_updates=False``) against :class:`agents.overlap.OverlappedCrossQ`, next to the env
alone (random actions through the same vector env) and the learner alone (the same number of
updates on a filled buffer), so that the overlap's ceiling, max(env, learner), is in the same
table. One table per run, with the CPU it ran on.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from agents.common import REPLAN_ID  # noqa: I001  (pins one thread first)

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor

from agents.overlap import OverlappedCrossQ
from agents.train import load_hyperparams
from agents.vec_env import NativeVecEnv
from bench_replan import cpu_name


WARM_UP = 400
"""Decisions after ``learning_starts`` before the clock starts."""


class StartClock(BaseCallback):
    """Records the wall and CPU time when the run passes ``learning_starts``."""

    def __init__(self, start: int) -> None:
        super().__init__()
        self.start = start
        self.t0: float | None = None
        self.c0: float | None = None

    def _on_step(self) -> bool:
        if self.t0 is None and self.num_timesteps >= self.start:
            self.t0, self.c0 = time.perf_counter(), time.process_time()
        return True


def algorithm_hyperparams(env_id: str) -> tuple[dict, int]:
    """The id's CrossQ YAML entry without the keys ``agents.train`` reads itself, and n_envs."""
    hp = load_hyperparams("crossq", env_id)
    n_envs = int(hp.pop("n_envs", 2))
    for key in ("n_timesteps", "policy"):
        hp.pop(key, None)
    return hp, n_envs


def run(env_id: str, decisions: int, overlap: bool, seed: int = 0) -> tuple[Rate, float]:
    """(decisions/s after learning_starts, final mean of the last 20 episode rewards)."""
    hp, n_envs = algorithm_hyperparams(env_id)
    starts = int(hp["learning_starts"]) + WARM_UP
    env = VecMonitor(NativeVecEnv(env_id, n_envs))
    model = OverlappedCrossQ("MlpPolicy", env, seed=seed, overlap_updates=overlap, **hp)
    clock = StartClock(starts)
    model.learn(starts + decisions, callback=clock)
    assert clock.t0 is not None and clock.c0 is not None
    rate = Rate(
        model.num_timesteps - starts,
        time.perf_counter() - clock.t0,
        time.process_time() - clock.c0,
    )
    env.close()
    return rate, float(np.mean([e["r"] for e in list(model.ep_info_buffer)[-20:]]))


class Rate(float):
    """A rate (per second of wall time) that also carries the CPU time it cost: ``cpu``,
    seconds of all the process's threads per unit (``time.process_time``), i.e. how many
    cores' worth of work one unit is."""

    cpu: float

    def __new__(cls, units: int, wall: float, cpu: float) -> Rate:
        rate = super().__new__(cls, units / wall)
        rate.cpu = cpu / units
        return rate


def env_alone(env_id: str, decisions: int) -> Rate:
    env = NativeVecEnv(env_id, 2)
    env.reset()
    rng = np.random.default_rng(0)
    calls = decisions // 2
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(calls):
        env.step(rng.uniform(-1, 1, (2, *env.action_space.shape)).astype(np.float32))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return Rate(2 * calls, wall, cpu)


def learner_alone(env_id: str, decisions: int) -> Rate:
    """Updates/s: ``gradient_steps`` per ``train`` call on a buffer filled at random (XLA's
    CPU runtime runs each update on the calling thread and its Eigen pool, so one update
    costs more than one core's time of wall: see ``Rate.cpu``)."""
    hp, n_envs = algorithm_hyperparams(env_id)
    env = NativeVecEnv(env_id, n_envs)
    model = OverlappedCrossQ("MlpPolicy", env, seed=0, overlap_updates=False, **hp)
    model.learn(int(hp["learning_starts"]) + 2)  # fills the buffer
    steps = int(hp["gradient_steps"])
    for _ in range(int(hp.get("policy_delay", 1))):  # one compilation per phase
        model.train(steps, int(hp["batch_size"]))
    calls = max(1, decisions // steps)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(calls):
        model.train(steps, int(hp["batch_size"]))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return Rate(calls * steps, wall, cpu)


def core_time_ceiling(env: Rate, learner: Rate, cores: float = 2.0) -> float:
    """Decisions/s if ``cores`` cores did nothing but the env's and the learner's work (one
    update per decision): what any overlap of the two can at best reach. ``max(env,
    learner)`` is that ceiling only where each half runs on one core; here both use both."""
    return cores / (env.cpu + learner.cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=REPLAN_ID)
    parser.add_argument("--decisions", type=int, default=6000)
    args = parser.parse_args()
    print(f"CPU: {cpu_name()}; {args.env}, {args.decisions} decisions after learning_starts")
    print()
    e = env_alone(args.env, args.decisions)
    u = learner_alone(args.env, args.decisions)
    seq, r_seq = run(args.env, args.decisions, overlap=False)
    ovl, r_ovl = run(args.env, args.decisions, overlap=True)
    ceiling = min(e, u)  # one update per decision: the slower of the two bounds the rate
    cores = core_time_ceiling(e, u)
    serial = 1.0 / (1.0 / e + 1.0 / u)
    print(
        "| training loop | decisions/s | cores busy | vs sequential | share of max(env, "
        "learner) | share of the core-time ceiling |"
    )
    print("|---|---|---|---|---|---|")
    print(
        f"| env alone (2 envs, 2 threads, random actions) | {e:.0f} | {e * e.cpu:.2f} | - | - | - |"
    )
    print(f"| learner alone (updates/s) | {u:.0f} | {u * u.cpu:.2f} | - | - | - |")
    print(f"| sum of both (what a serial loop can reach) | {serial:.0f} | - | - | - | - |")
    print(f"| core-time ceiling (2 cores doing only both) | {cores:.0f} | 2.00 | - | - | - |")
    for name, rate in (("SBX CrossQ, sequential", seq), ("OverlappedCrossQ", ovl)):
        print(
            f"| {name} | {rate:.0f} | {rate * rate.cpu:.2f} | {rate / seq:.2f}× | "
            f"{100 * rate / ceiling:.0f} % | {100 * rate / cores:.0f} % |"
        )
    print()
    print(f"(mean reward of the last 20 episodes: sequential {r_seq:.3f}, overlapped {r_ovl:.3f})")


if __name__ == "__main__":
    main()
