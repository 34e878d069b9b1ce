"""The machine's 2-worker parallel limit, printed next to the vector envs' speed-ups.

On a shared 2-core VM two busy processes rarely get 2× one: the ratio measured here (two
processes of a fixed compute-bound loop against one, in the same run) is what a 2-thread
vector env can at best reach. :func:`env_loop_scaling` runs an env's own loop two at a time
(free threads, threads in lock-step, processes) to tell the GIL's cost from the lock-step's,
and :func:`wake_latency` times one thread waking another (the VM's share of each hand-off)."""

from __future__ import annotations

import multiprocessing as mp
import time
from typing import Any


def _spin(n: int) -> float:
    """A fixed compute-bound loop (pure Python arithmetic, no memory traffic)."""
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x = (x + i * i) % 1_000_003
    return time.perf_counter() - t0


def parallel_limit(n: int = 3_000_000, repeats: int = 3) -> float:
    """Throughput of two processes of ``_spin(n)`` at once over one alone (best of
    ``repeats``; 2.0 on two idle cores)."""
    ctx = mp.get_context("spawn")
    best = 0.0
    with ctx.Pool(2) as pool:
        pool.map(_spin, [n // 10, n // 10])  # start both workers
        for _ in range(repeats):
            one = pool.apply(_spin, (n,))
            t0 = time.perf_counter()
            pool.map(_spin, [n, n], chunksize=1)
            two = time.perf_counter() - t0
            best = max(best, 2 * one / two)
    return best


def wake_latency(round_trips: int = 2000) -> float:
    """Seconds for one thread to wake another (half a ``threading.Event`` ping-pong's round
    trip; a few µs on bare metal). Every step of a synchronous vector env pays it at least
    twice: the helper waits for its action, the caller for the helper's result."""
    import threading

    ping, pong = threading.Event(), threading.Event()

    def echo() -> None:
        for _ in range(round_trips):
            ping.wait()
            ping.clear()
            pong.set()

    thread = threading.Thread(target=echo)
    thread.start()
    t0 = time.perf_counter()
    for _ in range(round_trips):
        ping.set()
        pong.wait()
        pong.clear()
    elapsed = time.perf_counter() - t0
    thread.join()
    return elapsed / (2 * round_trips)


def _env_loop(
    env_id: str, decisions: int, seed: int, start: Any = None, lock_step: bool = False
) -> tuple[float, float]:
    """The ``perf_counter`` span (system-wide on Linux) of ``decisions`` steps of one env with
    seeded uniform actions (reset where an episode ends), after a warm-up episode;
    ``start.wait()`` before the first timed step where given, and after every step too with
    ``lock_step``."""
    import gymnasium as gym
    import numpy as np

    import kmpgym  # noqa: F401  (registers the ids in a spawned process)

    env = gym.make(env_id).unwrapped
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    actions = [rng.uniform(-1, 1, shape).astype(np.float32) for _ in range(decisions)]
    env.reset(seed=seed)
    done = False
    while not done:  # warm-up: one episode
        _, _, terminated, truncated, _ = env.step(actions[0])
        done = terminated or truncated
    env.reset(seed=seed)
    if start is not None:
        start.wait()
    t0 = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
        if lock_step:
            start.wait()
    return t0, time.perf_counter()


def _env_loop_in_process(args: tuple[str, int, int, Any, Any]) -> None:
    env_id, decisions, seed, start, results = args
    results.put(_env_loop(env_id, decisions, seed, start))


def env_loop_scaling(env_id: str, decisions: int = 330) -> dict[str, float]:
    """Decisions/s of the env's own loop (no vector env, no SB3) on this machine, all in one
    run: ``one`` env alone; two envs on ``free threads`` (a common start, then no
    synchronisation: what the GIL and the cores allow); on ``threads in lock-step`` (a barrier
    after every step: what a synchronous vector env's lock-step costs, without its
    bookkeeping); and in two ``processes`` (no GIL, a common start). Two envs' rate is their
    decisions over the span from the first start to the last finish."""
    import threading
    from concurrent.futures import ThreadPoolExecutor
    from functools import partial

    def rate(spans: list[tuple[float, float]]) -> float:
        return len(spans) * decisions / (max(e for _, e in spans) - min(b for b, _ in spans))

    rates = {"one": rate([_env_loop(env_id, decisions, 0)])}
    with ThreadPoolExecutor(2) as pool:
        for name, lock_step in (("free threads", False), ("threads in lock-step", True)):
            loop = partial(
                _env_loop, env_id, decisions, start=threading.Barrier(2), lock_step=lock_step
            )
            rates[name] = rate(list(pool.map(loop, range(2))))
    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    workers = [
        ctx.Process(target=_env_loop_in_process, args=((env_id, decisions, i, barrier, results),))
        for i in range(2)
    ]
    for worker in workers:
        worker.start()
    rates["processes"] = rate([results.get(), results.get()])
    for worker in workers:
        worker.join()
    return rates


LOOP_ROWS = ("free threads", "threads in lock-step", "processes")
"""The two-env rows of :func:`env_loop_scaling`, in the order the benchmarks print them."""
