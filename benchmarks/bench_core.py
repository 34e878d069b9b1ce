"""Rust core against plain NumPy/SciPy (OpenBLAS) and scikit-learn, side by side.

    python benchmarks/bench_core.py [--repeats 7] [--quick]

Prints one row per workload: median wall time of each implementation and the speed-up
(NumPy or scikit-learn time / kmpgym time). Needs the `test` extra (scipy, scikit-learn).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import kmpgym
from kmpgym import Gmm, Kmp, spd

from numpy_reference import NumpyKmp
from numpy_reference import gmr as numpy_gmr
from numpy_reference import karcher_mean as numpy_karcher


def median_time(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def reference(t: int, n: int, rng: np.random.Generator):
    s = np.linspace(0.0, 1.0, t)[:, None]
    means = np.hstack([np.sin(3 * s + k) for k in range(n)])
    a = rng.normal(size=(t, n, n)) * 0.05
    covs = a @ np.swapaxes(a, 1, 2) + 0.01 * np.eye(n)
    return s, means, covs


def vias(k: int, n: int, rng: np.random.Generator):
    if k == 0:
        return np.zeros((0, 1)), np.zeros((0, n)), np.zeros((0, n, n))
    return (
        np.linspace(0.05, 0.95, k)[:, None],
        rng.normal(size=(k, n)),
        np.stack([np.eye(n) * 1e-6] * k),
    )


R, LAM, SF2 = 30.0, 1.0, 1.0


def kmp_fit_predict(ref, via, q) -> tuple[Callable[[], object], Callable[[], object]]:
    """Fit on the reference, insert the via-points, predict at q: kmpgym vs NumPy."""
    s, means, covs = ref
    vx, vy, vc = via

    def ours():
        kmp = Kmp(s, means, covs, sigma_f2=SF2, r=R, lam=LAM)
        if len(vx):
            kmp.add_points(vx, vy, vc)
        return kmp.predict(q)

    def theirs():
        all_in, all_mu, all_cov = (
            np.vstack([s, vx]),
            np.vstack([means, vy]),
            np.concatenate([covs, vc]),
        )
        return NumpyKmp(all_in, all_mu, all_cov, SF2, R, LAM).predict(q)

    return ours, theirs


def via_insertion(ref, via, q) -> tuple[Callable[[], object], Callable[[], object]]:
    """Add via-points to an already fitted prior and predict: block extension vs full refit."""
    s, means, covs = ref
    vx, vy, vc = via
    kmp = Kmp(s, means, covs, sigma_f2=SF2, r=R, lam=LAM)

    def ours():
        kmp.clear_points()
        kmp.add_points(vx, vy, vc)
        return kmp.predict(q)

    def theirs():
        # One factorisation of the extended system: the cost of a full refit.
        all_in, all_mu = np.vstack([s, vx]), np.vstack([means, vy])
        return NumpyKmp(all_in, all_mu, np.concatenate([covs, vc]), SF2, R, LAM).predict(q)

    return ours, theirs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--quick", action="store_true", help="skip the T=1000/n=6 rows")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rows: list[tuple[str, float, float, str]] = []

    sizes = [(200, 3)] + ([] if args.quick else [(1000, 6)])
    for t, n in sizes:
        ref = reference(t, n, rng)
        q = np.linspace(0, 1, t)[:, None]
        reps = args.repeats if t <= 200 else max(3, args.repeats // 2)
        for k in (0, 2, 10):
            ours, theirs = kmp_fit_predict(ref, vias(k, n, rng), q)
            name = f"KMP fit+predict T={t} n={n}, {k} via"
            rows.append((name, median_time(ours, reps), median_time(theirs, reps), "NumPy"))
        ours, theirs = via_insertion(ref, vias(2, n, rng), q)
        name = f"add 2 via + predict T={t} n={n} (vs full refit)"
        rows.append((name, median_time(ours, reps), median_time(theirs, reps), "NumPy"))

    # EM: 1000 × 4, 4 components, 100 iterations from the same start.
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    centers = rng.normal(scale=3.0, size=(4, 4))
    x = centers[rng.integers(0, 4, 1000)] + rng.normal(size=(1000, 4))
    w0 = np.full(4, 0.25)
    mu0 = x[rng.choice(1000, 4, replace=False)]
    cov0 = np.stack([np.cov(x.T)] * 4)

    def em_ours():
        return Gmm(4, max_iter=100, tol=0.0).fit_from(x, w0, mu0, cov0)

    def em_sklearn():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            return GaussianMixture(
                4,
                max_iter=100,
                tol=0.0,
                reg_covar=1e-6,
                weights_init=w0,
                means_init=mu0,
                precisions_init=np.linalg.inv(cov0),
            ).fit(x)

    rows.append(
        (
            "GMM EM 1000x4, 4 comp, 100 iter",
            median_time(em_ours, args.repeats),
            median_time(em_sklearn, args.repeats),
            "scikit-learn",
        )
    )

    model = em_ours()
    gq = rng.normal(size=(200, 1))
    w, mu, cov = model.weights, model.means, model.covariances
    rows.append(
        (
            "GMR 200 queries (1 in, 3 out)",
            median_time(lambda: model.regress(gq, [0], [1, 2, 3]), args.repeats * 5),
            median_time(lambda: numpy_gmr(w, mu, cov, gq, [0], [1, 2, 3]), args.repeats * 5),
            "NumPy",
        )
    )

    g = rng.normal(size=(1000, 3, 3)) * 0.3
    xs = np.einsum("nij,nkj->nik", g, g) + np.eye(3)
    rows.append(
        (
            "Karcher mean 1000 3x3",
            median_time(lambda: spd.karcher_mean(xs), args.repeats),
            median_time(lambda: numpy_karcher(xs), args.repeats),
            "NumPy",
        )
    )

    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    info = kmpgym._spdkmp.numerics_info()
    print(
        f"kmpgym {kmpgym.__version__}, numpy {np.__version__}, {os.cpu_count()} cores, "
        f"OpenBLAS threads: {threads}; median of repeated runs"
    )
    print(
        f"kmpgym numerics: kernel loops {info['kernel_simd']}, faer threads {info['threads']}, "
        f"subnormals {'flushed to zero' if info['subnormals_flushed'] else 'kept'}"
    )
    print()
    print(f"| {'workload':<46} | {'kmpgym':>10} | {'reference':>10} | {'speed-up':>8} | vs |")
    print(f"|{'-' * 48}|{'-' * 12}|{'-' * 12}|{'-' * 10}|----|")
    for name, ours_t, theirs_t, ref in rows:
        print(
            f"| {name:<46} | {ours_t * 1e3:8.2f}ms | {theirs_t * 1e3:8.2f}ms | "
            f"{theirs_t / ours_t:7.1f}x | {ref} |"
        )


if __name__ == "__main__":
    main()
