"""Argument, action and call checks shared by the push-button environments.

One rule per kind of input, so that the one-shot and the closed-loop env refuse the same
things with the same words: a wrong-sized or complex action is a caller's bug (an error),
a NaN action is a learner's output (a failed attempt, reported in ``info``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from kmpgym.errors import InvalidParameterError, ShapeError
from kmpgym.sim.episode import OneThreadAtATime

MAX_STIFFNESS = 1e5
"""N/m: the largest stiffness eigenvalue an env accepts in ``stiffness_range`` (the Panda's
Cartesian impedance tops out near 3000 N/m; beyond 1e5 rewards lose their scale)."""

RESET_OPTIONS = ("context",)
"""The keys ``reset(options=...)`` accepts."""


def action_array(action: Any, space: spaces.Space[Any]) -> NDArray[np.float64]:
    """``action`` as float64 of the space's shape; a :class:`ShapeError` for another shape,
    an :class:`InvalidParameterError` for complex numbers. Values are not checked here: a
    NaN is the env's failed attempt, not an error."""
    if np.iscomplexobj(action):
        raise InvalidParameterError(
            "action must be real numbers, got a complex array (the imaginary part would be dropped)"
        )
    a = np.asarray(action, dtype=np.float64)
    if a.shape != space.shape:
        err = ShapeError(f"action must have shape {space.shape}, got {a.shape}")
        err.what, err.expected, err.got = "action", str(space.shape), str(a.shape)
        raise err
    return a


def check_reset_options(options: Any) -> dict[str, Any] | None:
    """``options`` of ``reset``: ``None`` or a dict with keys among :data:`RESET_OPTIONS`."""
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise TypeError(
            f"options must be a dict (keys: {', '.join(RESET_OPTIONS)}) or None, "
            f"got {type(options).__name__}"
        )
    unknown = sorted(str(k) for k in options if k not in RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; accepted: {', '.join(RESET_OPTIONS)}")
    return dict(options)


def check_positive(positive: dict[str, float], nonnegative: dict[str, float] | None = None) -> None:
    """Constructor checks: a ``ValueError`` naming the first value of ``positive`` that is not
    finite and > 0, or of ``nonnegative`` that is not finite and >= 0."""
    for name, value in positive.items():
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")
    for name, value in (nonnegative or {}).items():
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be >= 0 and finite, got {value!r}")


def check_ranges(
    position_range: float, force_range: tuple[float, float]
) -> tuple[float, tuple[float, float]]:
    """Validated context ranges: ``position_range`` (m) > 0, 0 < low <= high force (N)."""
    if isinstance(position_range, bool) or not isinstance(position_range, (int, float, np.number)):
        raise ValueError(f"position_range must be a number (m), got {position_range!r}")
    if not (np.isfinite(position_range) and 0 < position_range <= 0.05):
        raise ValueError(f"position_range must be in (0, 0.05] m, got {position_range!r}")
    try:
        lo, hi = (float(v) for v in force_range)
    except (TypeError, ValueError):
        raise ValueError(f"force_range must be two numbers (N), got {force_range!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(f"force_range must be 0 < low <= high N, got {force_range!r}")
    return float(position_range), (lo, hi)


def check_stiffness_range(stiffness_range: tuple[float, float]) -> tuple[float, float]:
    """``0 < low < high <= MAX_STIFFNESS`` (N/m)."""
    try:
        lo, hi = (float(v) for v in stiffness_range)
    except (TypeError, ValueError):
        raise ValueError(
            f"stiffness_range must be two numbers (N/m), got {stiffness_range!r}"
        ) from None
    if not (0 < lo < hi <= MAX_STIFFNESS):
        raise ValueError(
            f"stiffness_range must be 0 < low < high <= {MAX_STIFFNESS:g} N/m, "
            f"got {stiffness_range!r}"
        )
    return lo, hi


class SingleCaller(OneThreadAtATime):
    """Refuses a second concurrent call into an env: two threads stepping one MuJoCo data
    corrupt it (a crash, not an exception). Gymnasium envs are not thread-safe; a second
    caller gets a :class:`ConcurrentUseError` instead of a crash."""

    def __init__(
        self,
        refusal: str = (
            "() was called while another thread is inside this env; environments are not "
            "thread-safe: give each thread its own (or a vector env)"
        ),
    ) -> None:
        super().__init__(refusal)
