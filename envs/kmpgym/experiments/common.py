"""Helpers shared by the experiments: ellipse drawing, profile metrics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from kmpgym import spd
from kmpgym.plots import draw_ellipse, pyplot

__all__ = ["F64", "METRICS", "draw_ellipse", "per_demo_distance", "pyplot", "roughness"]

F64 = NDArray[np.float64]
METRICS = ("log_euclidean", "affine_invariant", "jbld")


def per_demo_distance(demos: F64, profiles: Sequence[F64], metric: str) -> list[float]:
    """Mean distance of each demonstration to its own reproduction."""
    return [
        float(np.mean(np.asarray(spd.distance(d, p, metric))))
        for d, p in zip(demos, profiles, strict=True)
    ]


def roughness(profile: F64) -> float:
    """Smoothness measure: RMS second difference of the log-Euclidean coordinates
    (Mandel vectors of logm), per step. Lower is smoother."""
    v = np.asarray(spd.mandel(spd.logm(profile)))
    return float(np.sqrt(np.mean(np.sum(np.diff(v, n=2, axis=0) ** 2, axis=1))))
