"""Push-button execution speed on one core: both runners against physics alone.

    python benchmarks/bench_episode.py [--episodes 10]

An episode is the nominal 4 s execution at a 2 ms timestep (2000 control steps) of the
hand-set baseline: stiffness profile from the prior (KMP), the impedance controller and
MuJoCo, with the native (Rust) runner and with the NumPy reference runner. The physics-only
row runs mj_step for the same number of steps with zero torque.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco

from kmpgym.task import BASELINE_VIA_POINTS, PushButtonTask


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    task = PushButtonTask()
    reference = PushButtonTask(task.prior, runner="python")
    steps = task.prior.steps

    def episode() -> None:
        task.attempt(BASELINE_VIA_POINTS)

    def reference_episode() -> None:
        reference.attempt(BASELINE_VIA_POINTS)

    def physics() -> None:
        m, d = task.sim.model, task.sim.data
        mujoco.mj_resetData(m, d)
        for _ in range(steps):
            mujoco.mj_step(m, d)

    def profile() -> None:
        task.stiffness_profile(BASELINE_VIA_POINTS)

    rows = []
    for name, fn in [
        ("full episode, native runner", episode),
        ("full episode, Python reference runner", reference_episode),
        ("stiffness profile (KMP)", profile),
        ("physics only", physics),
    ]:
        fn()
        times = []
        for _ in range(args.episodes):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        rows.append((name, statistics.median(times)))
    full = rows[0][1]
    print(
        f"{steps} steps of {task.sim.dt * 1e3:.0f} ms, median of {args.episodes} runs, one process"
    )
    print("| part | time per episode | episodes/s | µs per step |")
    print("|---|---|---|---|")
    for name, t in rows:
        print(f"| {name} | {t * 1e3:.1f} ms | {1 / t:.1f} | {t / steps * 1e6:.1f} |")
    print(
        f"full episode / physics only: native {full / rows[3][1]:.2f}x, "
        f"Python reference {rows[1][1] / rows[3][1]:.1f}x"
    )


if __name__ == "__main__":
    main()
