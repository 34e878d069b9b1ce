"""Reproduction (the bare prior) and the hand-set via-point baseline of section 6.4."""

from __future__ import annotations

import numpy as np

from kmpgym.task.attempts import SAFETY_FORCE_LIMIT, Attempt, PushButtonTask, is_success
from kmpgym.task.prior import ViaPoint

__all__ = [
    "BASELINE_VIA_POINTS",
    "SAFETY_FORCE_LIMIT",
    "is_success",
    "run_baseline",
    "run_reproduction",
]


def _stiffness(kzz: float) -> np.ndarray:
    # The demonstrated x–z coupling and y stiffness, with a hand-set stiffness along z.
    return np.array([[200.0, 0.0, 50.0], [0.0, 200.0, 0.0], [50.0, 0.0, kzz]])


BASELINE_VIA_POINTS = (
    # Stiffer along z (the direction of task evolution) just before contact, at t = 2.0 s.
    ViaPoint(phase=0.5, stiffness=_stiffness(1500.0)),
    # More compliant again at the end of the task, yet stiff enough to hold the press.
    ViaPoint(phase=1.0, stiffness=_stiffness(900.0)),
)


def run_reproduction(task: PushButtonTask, record: bool = False) -> Attempt:
    """The prior as learned: no via-points (the scored attempt)."""
    return task.attempt((), record=record)


def run_baseline(task: PushButtonTask, record: bool = False) -> Attempt:
    """The prior adapted to the two hand-set via-SPD points (the scored attempt)."""
    return task.attempt(BASELINE_VIA_POINTS, record=record)
