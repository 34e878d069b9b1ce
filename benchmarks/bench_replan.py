"""Cost of a closed-loop decision in ``kmpgym/PushButtonReplanSPD-v0``.

    python benchmarks/bench_replan.py [--episodes 20]

Rows (one thread; medians):

* inserting one decision's two points (pin + via) into the stiffness KMP after k decisions,
  by block extension of the stored factor (``SpdSkill.adapt``), against predicting with all
  2(k+1) points re-extended from the prior's factor (what each decision cost before);
* one whole closed-loop episode (11 decisions: KMP, prediction of the rest of the profile,
  segment execution, sensing) against one one-shot v0 episode.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from agents.common import ENV_ID, REPLAN_ID  # noqa: I001  (pins one thread first)

import gymnasium as gym
import numpy as np

from kmpgym import SpdSkill
from kmpgym.pushbutton.prior import PushButtonPrior
from kmpgym.sim.scene import TaskContext


def median_time(fn, repeats: int = 7) -> float:
    fn()
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    prior = PushButtonPrior(stiffness_length_scale=0.005)
    p_d = prior.desired_path(TaskContext())
    base = prior.stiffness.predict(p_d[:1])[0]
    covs = np.stack([np.eye(6) * 1e-8, np.eye(6) * 1e-6])
    print("| decision k | block extension (adapt) | all points from the prior |")
    print("|---|---|---|")
    for k in (1, 5, 10, 20):  # 11 decisions per episode; 20 = a finer decision period
        steps = [700 + 25 * i for i in range(2 * k + 2)]
        stiff = np.stack([base * (1 + 0.05 * i) for i in range(len(steps))])

        def incremental(steps: list[int] = steps, stiff: np.ndarray = stiff) -> None:
            skill = SpdSkill.from_json(prior.stiffness.to_json())
            for i in range(0, len(steps) - 2, 2):
                skill.adapt(p_d[steps[i : i + 2]], stiff[i : i + 2], covs)
            t0 = time.perf_counter()
            skill.adapt(p_d[steps[-2:]], stiff[-2:], covs)
            incremental.last = time.perf_counter() - t0  # type: ignore[attr-defined]

        times = []
        for _ in range(5):
            incremental()
            times.append(incremental.last)  # type: ignore[attr-defined]
        all_covs = np.concatenate([covs] * (k + 1))
        t_all = median_time(
            lambda steps=steps, stiff=stiff, all_covs=all_covs: prior.stiffness.predict_adapted(
                p_d[steps], stiff, p_d[:1], covariances=all_covs
            )
        )
        print(f"| {k} | {1e3 * statistics.median(times):.2f} ms | {1e3 * t_all:.2f} ms |")

    replan = gym.make(REPLAN_ID).unwrapped
    one_shot = gym.make(ENV_ID).unwrapped
    rng = np.random.default_rng(0)

    def closed_loop_episode() -> None:
        replan.reset(seed=int(rng.integers(1 << 30)))
        done = False
        while not done:
            _, _, done, _, _ = replan.step(rng.uniform(-1, 1, 7).astype(np.float32))

    def one_shot_episode() -> None:
        one_shot.reset(seed=int(rng.integers(1 << 30)))
        one_shot.step(rng.uniform(-1, 1, 14).astype(np.float32))

    t_cl = statistics.median(median_time(closed_loop_episode, 1) for _ in range(args.episodes))
    t_os = statistics.median(median_time(one_shot_episode, 1) for _ in range(args.episodes))
    print()
    print("| episode | time | per decision |")
    print("|---|---|---|")
    n = replan.n_decisions
    print(f"| closed loop, {n} decisions | {1e3 * t_cl:.1f} ms | {1e3 * t_cl / n:.2f} ms |")
    print(f"| one-shot v0, 1 decision | {1e3 * t_os:.1f} ms | {1e3 * t_os:.2f} ms |")


if __name__ == "__main__":
    main()
