"""The machine's 2-worker parallel limit, printed next to the vector envs' speed-ups.

On a shared 2-core VM two busy processes rarely get 2× one: the ratio measured here (two
processes of a fixed compute-bound loop against one, in the same run) is what a 2-thread
vector env can at best reach."""

from __future__ import annotations

import multiprocessing as mp
import time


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
