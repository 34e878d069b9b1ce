"""rliable's aggregates (Agarwal et al., NeurIPS 2021): mean, IQM and median with
stratified-bootstrap intervals, and the probability of improvement."""

from __future__ import annotations

import itertools
import warnings
from typing import Any

import numpy as np

BOOTSTRAP_REPS = 2000
"""Stratified-bootstrap resamples of the intervals (rliable's default is 50000; 2000 keep a
study report under a second and the interval to about ±0.5 %)."""


def interval_estimates(scores: dict[str, Any], func: Any, reps: int, seed: int) -> Any:
    """rliable's stratified bootstrap, seeded (reproducible reports)."""
    from rliable import library as rly

    with warnings.catch_warnings():
        # arch (rliable's bootstrap) deprecates the RandomState it is given; same draws.
        warnings.simplefilter("ignore", FutureWarning)
        return rly.get_interval_estimates(
            scores, func, reps=reps, random_state=np.random.RandomState(seed)
        )


def aggregate(
    scores: dict[str, np.ndarray], reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """Per configuration (``scores[name]``: success rates [seeds, tasks]): mean, IQM and
    median with 95 % stratified-bootstrap intervals (rliable). The median is over all runs
    (rliable's ``aggregate_median`` takes the median over tasks of per-task means, which with
    one task is the mean)."""
    from rliable import metrics

    def three(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x), float(np.median(x))])

    point, interval = interval_estimates(scores, three, reps, seed)
    out: dict[str, dict[str, Any]] = {}
    for name in scores:
        entry: dict[str, Any] = {
            key: {"point": float(point[name][i]), "ci95": [float(v) for v in interval[name][:, i]]}
            for i, key in enumerate(("mean", "iqm", "median"))
        }
        entry["n_seeds"] = int(scores[name].shape[0])
        out[name] = entry
    return out


def probability_of_improvement(
    scores: dict[str, np.ndarray], reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """P(X > Y) for every ordered pair of configurations, with 95 % intervals (rliable)."""
    from rliable import metrics

    pairs = {f"{a} > {b}": (scores[a], scores[b]) for a, b in itertools.permutations(scores, 2)}
    if not pairs:
        return {}
    point, interval = interval_estimates(pairs, metrics.probability_of_improvement, reps, seed)
    return {
        k: {"point": float(point[k]), "ci95": [float(v) for v in interval[k][:, 0]]} for k in pairs
    }
