"""Cost of a closed-loop decision in ``kmpgym/PushButtonReplanSPD-v0``.

    python benchmarks/bench_replan.py [--episodes 20] [--env kmpgym/PushButtonReplanSPD-v0]
                                      [--training DECISIONS]

Rows (one thread; medians):

* inserting one decision's two points (pin + via) into the stiffness KMP after k decisions,
  by block extension of the stored factor (``SpdSkill.adapt``) of a fresh skill (forward
  substitution) and of a warm one (the stored L⁻¹, see ``rust/spdkmp/src/kmp/factor.rs``),
  the warm skill's prediction of the 125 steps after the via-point, against predicting with
  all 2(k+1) points re-extended from the prior's factor;
* one whole closed-loop episode (11 decisions: KMP, prediction of the next segment, segment
  execution, sensing) against one one-shot v0 episode;
* one decision against the physics it executed (its segments replayed alone from the same
  start, after each episode: the same inputs, contacts and steps; controller and MuJoCo
  only), and the decision's parts (decode, KMP adaptation, prediction of the next segment,
  native execution, sensing, observation, the rest: reward, ``info``, Python glue);
* decisions/s of the closed-loop vector entry point with 1 and 2 envs (one worker thread per
  env) and of SB3's ``DummyVecEnv`` with 2, next to the machine's 2-worker parallel limit
  measured in the same run (``benchmarks/parallel.py``), and the env's own loop without a
  vector env: two envs on free threads, on threads in lock-step (a barrier after every step)
  and in two processes; it separates what the GIL costs from what the lock-step costs;
* with ``--training N``, CrossQ's training loop over N decisions after ``learning_starts``
  (``bench_training``: the env alone, the learner alone, SBX's sequential loop and the
  overlapped one);
* last, one summary table of the run's figures against #25's targets, with the CPU.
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
from kmpgym.task.prior import PushButtonPrior
from kmpgym.sim.scene import TaskContext


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` says."""
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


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
    parser.add_argument("--env", default=REPLAN_ID, help="a closed-loop id (7-D actions)")
    parser.add_argument(
        "--training",
        type=int,
        default=0,
        metavar="DECISIONS",
        help="also time CrossQ's training loop over this many decisions (bench_training)",
    )
    args = parser.parse_args()
    print(f"CPU: {cpu_name()}; closed loop: {args.env}")
    print()
    prior = PushButtonPrior(stiffness_length_scale=0.005)
    p_d = prior.desired_path(TaskContext())
    base = prior.stiffness.predict(p_d[:1])[0]
    covs = np.stack([np.eye(6) * 1e-8, np.eye(6) * 1e-6])
    # A skill past the sparse-extension threshold (it has inserted a third of its prior's rows
    # in columns: a closed loop after ~3 episodes); its copies share the stored L⁻¹.
    warm = SpdSkill.from_json(prior.stiffness.to_json())
    for _ in range(40):
        warm.adapt(p_d[[700, 725]], np.stack([base, base * 1.05]), covs)
        warm.clear_adaptation()
    print(
        "| decision k | block extension, fresh skill | warm skill (L⁻¹) "
        "| prediction of the next 125 steps (warm) | all from the prior |"
    )
    print("|---|---|---|---|---|")
    for k in (1, 5, 10, 20):  # 11 decisions per episode; 20 = a finer decision period
        steps = [700 + 25 * i for i in range(2 * k + 2)]
        stiff = np.stack([base * (1 + 0.05 * i) for i in range(len(steps))])

        def incremental(
            source, steps: list[int] = steps, stiff: np.ndarray = stiff
        ) -> tuple[float, float]:
            """The last decision's extension, and the prediction of the segment after it."""
            skill = source.copy()
            for i in range(0, len(steps) - 2, 2):
                skill.adapt(p_d[steps[i : i + 2]], stiff[i : i + 2], covs)
            t0 = time.perf_counter()
            skill.adapt(p_d[steps[-2:]], stiff[-2:], covs)
            t1 = time.perf_counter()
            skill.predict(p_d[steps[-1] : steps[-1] + 125])
            return t1 - t0, time.perf_counter() - t1

        fresh_source = SpdSkill.from_json(prior.stiffness.to_json())
        fresh = statistics.median(incremental(fresh_source)[0] for _ in range(5))
        warm_runs = [incremental(warm) for _ in range(5)]
        warmed = statistics.median(t for t, _ in warm_runs)
        predicted = statistics.median(t for _, t in warm_runs)
        all_covs = np.concatenate([covs] * (k + 1))
        t_all = median_time(
            lambda steps=steps, stiff=stiff, all_covs=all_covs: prior.stiffness.predict_adapted(
                p_d[steps], stiff, p_d[:1], covariances=all_covs
            )
        )
        print(
            f"| {k} | {1e3 * fresh:.2f} ms | {1e3 * warmed:.2f} ms | {1e3 * predicted:.3f} ms "
            f"| {1e3 * t_all:.2f} ms |"
        )

    replan = gym.make(args.env).unwrapped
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
    decision = decision_vs_physics(replan, rng, args.episodes)
    vector = vector_rates(rng, args.episodes, args.env)
    training = training_rates(args.env, args.training) if args.training else None
    summary(args.env, decision, vector, training)


class RecordedExecution:
    """An execution that keeps each segment's inputs as it runs them, so that the same
    physics can be replayed alone. It keeps references, not copies (no work added to the
    timed decision): an input changed after its run would make the replay's final state
    differ, which the replay checks."""

    def __init__(self, inner, segments: list) -> None:
        self._inner, self._segments = inner, segments

    def run(self, p_d, v_d, stiffness, **kwargs):
        self._segments[-1].append((p_d, v_d, stiffness, kwargs))
        return self._inner.run(p_d, v_d, stiffness, **kwargs)

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


def decision_vs_physics(env, rng: np.random.Generator, episodes: int) -> dict[str, float]:
    """One decision's wall time against the physics it executed: after each episode, its
    executions are replayed alone from the same start (the same inputs, so the same contacts
    and steps), and each decision is paired with its own segments' replay. Measured episode
    by episode, so that a machine whose speed drifts slows both sides alike."""
    parts = ("via_point", "replan", "_extend_plan", "_run_until", "observe")
    spent = dict.fromkeys((*parts, "sensing"), 0.0)

    def timed(name: str, fn):
        def wrapper(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                spent[name] += time.perf_counter() - t0

        return wrapper

    for name in parts:  # instance attributes shadow the methods for this run only
        setattr(env, name, timed(name, getattr(env, name)))
    sensing_update = type(env._sensing).update
    type(env._sensing).update = timed("sensing", sensing_update)
    sim = env.task.sim
    begin = sim.begin
    starts: list = []
    segments: list[list] = []  # per reset, then per decision: the inputs each one ran

    def recorded_begin(start, record: bool = False):
        starts.append((np.array(start), record))
        segments.append([])
        return RecordedExecution(begin(start, record), segments)

    sim.begin = recorded_begin
    decisions: list[float] = []
    physics: list[float] = []
    for _ in range(episodes):
        starts.clear()
        segments.clear()
        env.reset(seed=int(rng.integers(1 << 30)))
        for name in spent:
            spent[name] = 0.0
        done = False
        last: list[float] = []
        while not done:
            a = rng.uniform(-1, 1, 7).astype(np.float32)
            segments.append([])
            t0 = time.perf_counter()
            _, _, done, _, _ = env.step(a)
            last.append(time.perf_counter() - t0)
        share = dict(spent)
        # Replay: the reset's segments, then each decision's, timed per decision.
        start, record = starts[0]
        replay = begin(start, record)
        for p_d, v_d, k, kwargs in segments[0]:
            replay.run(p_d, v_d, k, **kwargs)
        for t_decision, runs in zip(last, segments[1:], strict=True):
            t0 = time.perf_counter()
            for p_d, v_d, k, kwargs in runs:
                replay.run(p_d, v_d, k, **kwargs)
            if runs:  # a decision after the episode ended early runs nothing
                physics.append(time.perf_counter() - t0)
                decisions.append(t_decision)
        if replay.state() != env._execution.state():
            raise RuntimeError("the replayed physics differs from the episode's: not comparable")
    del sim.begin  # the class's method again
    for name in parts:
        delattr(env, name)
    type(env._sensing).update = sensing_update
    ratios = [d / p for d, p in zip(decisions, physics, strict=True)]
    t_dec, t_phys = statistics.median(decisions), statistics.median(physics)
    print()
    print(
        "| one decision (median) | the physics it executed, replayed alone (median) "
        "| ratio, decision by decision (median) | target |"
    )
    print("|---|---|---|---|")
    print(
        f"| {1e3 * t_dec:.2f} ms | {1e3 * t_phys:.2f} ms ({env.period_steps} steps a segment, "
        f"{len(decisions)} decisions) | {statistics.median(ratios):.2f}× | ≤ 1.3× |"
    )
    # The last episode's decisions by part (the first decision's reset-time segment excluded).
    n = len(last)
    execution = share["_run_until"] - share["_extend_plan"] - share["sensing"]
    rows = {
        "decode (via_point)": share["via_point"],
        "KMP adaptation (replan)": share["replan"],
        "prediction of the next segment": share["_extend_plan"],
        "native execution": execution,
        "sensing": share["sensing"],
        "observation": share["observe"],
    }
    total = sum(last)
    rows["the rest (reward, info, glue)"] = total - sum(rows.values())
    print()
    print(f"| part of a decision (mean of the last episode's {n}) | time | share |")
    print("|---|---|---|")
    for name, t in rows.items():
        print(f"| {name} | {1e3 * t / n:.3f} ms | {100 * t / total:.0f} % |")
    return {
        "physics": t_phys,
        "decision": t_dec,
        "ratio": statistics.median(ratios),
        "decisions": len(decisions),
        **{name: t / n for name, t in rows.items()},
    }


def vector_rates(rng: np.random.Generator, episodes: int, env_id: str) -> dict[str, float]:
    """Decisions/s: vector entry point with 1 and 2 envs, DummyVecEnv with 2."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from parallel import LOOP_ROWS, env_loop_scaling, parallel_limit, wake_latency

    def rate(venv, n_envs: int, calls: int) -> float:
        venv.reset()
        acts = [rng.uniform(-1, 1, (n_envs, 7)).astype(np.float32) for _ in range(calls)]
        venv.step(acts[0])
        t0 = time.perf_counter()
        for a in acts:
            venv.step(a)
        return n_envs * calls / (time.perf_counter() - t0)

    calls = 11 * episodes
    rates = {}
    for n in (1, 2):
        venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
        rates[n] = rate(venv, n, calls)
        venv.close()
    from agents.vec_env import NativeVecEnv  # what training steps: the SB3 adapter

    for n in (1, 2):
        sb3 = NativeVecEnv(env_id, n)
        rates[f"sb3 {n}"] = rate(sb3, n, calls)
        sb3.close()
    dummy = make_vec_env(f"kmpgym:{env_id}", n_envs=2, vec_env_cls=DummyVecEnv)
    rates["dummy"] = rate(dummy, 2, calls)
    dummy.close()
    limit = parallel_limit()
    loops = env_loop_scaling(env_id)
    wake = wake_latency()
    ratio = rates[2] / rates[1]
    print()
    print("| closed loop | decisions/s | vs one env | share of the 2-worker limit |")
    print("|---|---|---|---|")
    print(f"| vector entry point, 1 env | {rates[1]:.0f} | 1.00× | - |")
    print(
        f"| vector entry point, 2 envs (2 threads) | {rates[2]:.0f} | {ratio:.2f}× | "
        f"{100 * (ratio - 1) / (limit - 1):.0f} % of the gain, {100 * ratio / limit:.0f} % "
        "of the throughput (target ≥ 90 %) |"
    )
    sb3_ratio = rates["sb3 2"] / rates["sb3 1"]
    print(
        f"| SB3 adapter (`NativeVecEnv`), 2 envs vs its 1 | {rates['sb3 2']:.0f} | "
        f"{sb3_ratio:.2f}× | {100 * sb3_ratio / limit:.0f} % of the throughput |"
    )
    print(f"| DummyVecEnv, 2 envs | {rates['dummy']:.0f} | {rates['dummy'] / rates[1]:.2f}× | - |")
    one = loops["one"]
    for name in LOOP_ROWS:
        print(
            f"| the env's own loop (no vector env), 2 envs: {name} | {loops[name]:.0f} | "
            f"{loops[name] / one:.2f}× (vs its one env, {one:.0f}/s) | "
            f"{100 * loops[name] / one / limit:.0f} % |"
        )
    print(f"| machine limit (2 processes of a fixed loop vs 1) | - | {limit:.2f}× | 100 % |")
    print()
    print(
        f"Waking a waiting thread takes {1e6 * wake:.0f} µs here (an Event ping-pong); a "
        "lock-step vector env pays it twice a step, and the slower env's step as the other's "
        "idle time."
    )
    return {
        "one env": rates[1],
        "two envs": rates[2],
        "sb3 one env": rates["sb3 1"],
        "sb3 two envs": rates["sb3 2"],
        "limit": limit,
    }


def training_rates(env_id: str, decisions: int) -> dict[str, float]:
    """Training decisions/s of CrossQ with the id's YAML (``bench_training``): SBX's
    sequential loop and :class:`agents.overlap.OverlappedCrossQ`, with the env and the
    learner alone."""
    from agents.train import _quiet_jax

    _quiet_jax()  # before bench_training imports JAX
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_training import env_alone, learner_alone, run

    return {
        "env alone": env_alone(env_id, decisions),
        "learner alone": learner_alone(env_id, decisions),
        "sequential": run(env_id, decisions, overlap=False)[0],
        "overlapped": run(env_id, decisions, overlap=True)[0],
    }


def summary(env_id: str, decision: dict, vector: dict, training: dict | None) -> None:
    """One table of the run's figures against #25's targets, with the CPU."""
    print()
    print(f"Summary ({cpu_name()}, {env_id}, {decision['decisions']:.0f} decisions timed):")
    print()
    print("| figure | this run | target |")
    print("|---|---|---|")
    print(f"| physics of one segment, replayed alone | {1e3 * decision['physics']:.2f} ms | - |")
    print(
        f"| one decision (ratio to its physics) | {1e3 * decision['decision']:.2f} ms "
        f"({decision['ratio']:.2f}×) | ≤ 1.3× |"
    )
    for part in (
        "decode (via_point)",
        "KMP adaptation (replan)",
        "prediction of the next segment",
        "native execution",
        "sensing",
        "observation",
        "the rest (reward, info, glue)",
    ):
        print(f"| &nbsp;&nbsp;{part} | {1e3 * decision[part]:.3f} ms | - |")
    ratio = vector["two envs"] / vector["one env"]
    print(
        f"| vector env, 2 envs vs 1 (share of the limit {vector['limit']:.2f}×) | {ratio:.2f}× "
        f"({100 * ratio / vector['limit']:.0f} %) | ≥ 90 % |"
    )
    sb3 = vector["sb3 two envs"] / vector["sb3 one env"]
    print(
        f"| &nbsp;&nbsp;through the SB3 adapter training steps | {sb3:.2f}× "
        f"({100 * sb3 / vector['limit']:.0f} %) | ≥ 90 % |"
    )
    if training is not None:
        from bench_training import core_time_ceiling

        env, learner = training["env alone"], training["learner alone"]
        ceiling = min(env, learner)
        cores = core_time_ceiling(env, learner)
        print(
            f"| training, env alone | {env:.0f} decisions/s ({env * env.cpu:.2f} cores busy) | - |"
        )
        print(
            f"| training, learner alone | {learner:.0f} updates/s "
            f"({learner * learner.cpu:.2f} cores busy) | - |"
        )
        print(f"| training, core-time ceiling (2 cores) | {cores:.0f} decisions/s | - |")
        for name in ("sequential", "overlapped"):
            rate = training[name]
            print(
                f"| training, {name} | {rate:.0f} decisions/s ({100 * rate / ceiling:.0f} % "
                f"of max(env, learner), {100 * rate / cores:.0f} % of the core-time "
                "ceiling) | - |"
            )


if __name__ == "__main__":
    main()
