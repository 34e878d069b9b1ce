"""A push-button task instance: prior + simulation + context, and context sampling."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kmpgym._spdkmp import ControllerGains
from kmpgym.pushbutton.prior import PushButtonPrior, ViaPoint
from kmpgym.sim.episode import Outcome, PushButtonSim, run_batch
from kmpgym.sim.scene import TaskContext

F64 = NDArray[np.float64]

SAFETY_FORCE_LIMIT = 40.0
"""Peak tip force (N) above which a press counts as unsafe: three times the nominal 12 N
press force, well inside what the Panda's tcp tolerates in contact."""
STIFFNESS_RANGE = (10.0, 3000.0)
"""Eigenvalue range (N/m) of every executed K(t): KMP can overshoot between two via-points
that disagree, so the executed profile is saturated to this range (the fraction of steps
that needed it is reported)."""

POSITION_RANGE = 0.03
"""Random contexts move the button by up to ±3 cm along x, y and z."""
FORCE_RANGE = (6.0, 30.0)
"""Random contexts need between 6 and 30 N to press (nominal: 12 N)."""


def sample_context(
    rng: np.random.Generator,
    nominal: TaskContext | None = None,
    position_range: float = POSITION_RANGE,
    force_range: tuple[float, float] = FORCE_RANGE,
) -> TaskContext:
    """A random context: button within ±``position_range`` of the nominal one, spring such
    that the required force is uniform in ``force_range``."""
    nominal = nominal or TaskContext()
    pos = np.asarray(nominal.button_pos) + rng.uniform(-position_range, position_range, 3)
    force = rng.uniform(*force_range)
    k = force / (nominal.preload + nominal.press_threshold)
    return nominal.replace(button_pos=tuple(pos), spring_stiffness=float(k))


def episode_context(
    rng: np.random.Generator,
    options: dict[str, Any] | None,
    position_range: float = POSITION_RANGE,
    force_range: tuple[float, float] = FORCE_RANGE,
    position_noise: float = 0.0,
) -> tuple[TaskContext, F64]:
    """An env's episode draw at reset: the context (``options["context"]``, or sampled) and
    then the perception error of the button position, N(0, ``position_noise``²) per axis."""
    from kmpgym.errors import InvalidContextError

    if options and "context" in options:
        context = options["context"]
        if not isinstance(context, TaskContext):
            raise InvalidContextError(
                f"options['context'] must be a kmpgym TaskContext, got {type(context).__name__}"
            )
    else:
        context = sample_context(rng, position_range=position_range, force_range=force_range)
    error = rng.normal(0.0, position_noise, 3) if position_noise else np.zeros(3)
    return context, error


def is_success(outcome: Outcome, force_limit: float = SAFETY_FORCE_LIMIT) -> bool:
    """Pressed (threshold held for the hold time) with the peak force within the limit."""
    return bool(outcome.pressed and outcome.peak_force <= force_limit)


@dataclass(frozen=True)
class Attempt:
    """One scored execution of the task.

    ``stiffness_saturated`` is the fraction of steps whose K(t) needed saturating to the
    task's ``stiffness_range``; ``mean_stiffness`` is mean_t tr K(t) / 3 (N/m) of the executed
    profile, ``None`` when no profile could be built (``outcome.failure`` says why).
    """

    outcome: Outcome
    success: bool
    stiffness_saturated: float
    mean_stiffness: float | None


class PushButtonTask:
    """Executes the prior (with optional via-SPD points) in a given context.

    One pipeline scores every method (agent, hand-set baseline, reproduction): the stiffness
    profile is predicted with the via-points, saturated to ``stiffness_range``, executed, and
    judged by :func:`is_success` with ``safety_force_limit`` (:meth:`attempt`).

    Parameters
    ----------
    prior
        The learned prior; learned from the shipped demonstrations by default.
    context
        Initial task context.
    runner
        ``"native"`` (default) or ``"python"`` (the NumPy reference), see
        :class:`~kmpgym.sim.episode.PushButtonSim`.
    stiffness_range
        Eigenvalue range (N/m) the executed profile is saturated to.
    safety_force_limit
        Peak force (N) above which a press is not a success.
    force_margin
        Fragile buttons: when given, the peak force must also stay within the context's
        required force plus this margin (N).
    gains
        :class:`kmpgym._spdkmp.ControllerGains` of the impedance controller (default gains
        when ``None``).
    """

    def __init__(
        self,
        prior: PushButtonPrior | None = None,
        context: TaskContext | None = None,
        runner: str = "native",
        stiffness_range: tuple[float, float] = STIFFNESS_RANGE,
        safety_force_limit: float = SAFETY_FORCE_LIMIT,
        force_margin: float | None = None,
        gains: ControllerGains | None = None,
    ) -> None:
        if force_margin is not None and not (np.isfinite(force_margin) and force_margin > 0):
            raise ValueError(f"force_margin must be positive and finite, got {force_margin}")
        self.force_margin = force_margin
        if not 0 < stiffness_range[0] < stiffness_range[1] < float("inf"):
            raise ValueError(f"stiffness_range must be 0 < low < high, got {stiffness_range}")
        if not safety_force_limit > 0:
            raise ValueError(f"safety_force_limit must be > 0, got {safety_force_limit}")
        self.stiffness_range = (float(stiffness_range[0]), float(stiffness_range[1]))
        self.safety_force_limit = float(safety_force_limit)
        self.prior = prior or PushButtonPrior()
        self.context = context or TaskContext()
        self.sim = PushButtonSim(self.context, runner=runner, gains=gains)
        self._path = self.prior.desired_path(self.context)

    def set_context(self, context: TaskContext) -> None:
        self.context = context
        self.sim.set_context(context)
        self._path = self.prior.desired_path(context)

    @property
    def desired_path(self) -> np.ndarray:
        return self._path

    def stiffness_profile(self, via_points: Sequence[ViaPoint] = ()) -> F64:
        """The adapted profile as KMP predicts it (each K(t) checked SPD), [S, 3, 3]."""
        return self.prior.stiffness_profile(self._path, tuple(via_points))

    def executed_profile(self, via_points: Sequence[ViaPoint] = ()) -> tuple[F64, float]:
        """The profile that is executed, saturated to ``stiffness_range``, and the fraction
        of steps that needed it."""
        return self.prior.saturated_stiffness_profile(
            self._path, tuple(via_points), *self.stiffness_range
        )

    @property
    def force_limit(self) -> float:
        """The peak force (N) a success may reach in the current context: the safety limit,
        or (fragile buttons) the required force plus the margin when that is lower."""
        if self.force_margin is None:
            return self.safety_force_limit
        return min(self.safety_force_limit, self.context.required_force + self.force_margin)

    def is_success(self, outcome: Outcome) -> bool:
        return is_success(outcome, self.force_limit)

    def press_scores(self, outcome: Outcome) -> tuple[float, float]:
        """``(progress, over)`` of an outcome in the current context, both in [0, 1]: progress
        = min(1, max travel / threshold) · min(1, hold / hold time), over = min(1, max(0, peak
        − force limit) / force limit). The envs' progress and force reward terms scale them."""
        ctx = self.context
        progress = min(1.0, outcome.max_travel / ctx.press_threshold) * min(
            1.0, outcome.hold_time / max(ctx.hold_time, 1e-9)
        )
        limit = self.force_limit
        over = min(1.0, max(0.0, outcome.peak_force - limit) / limit)
        return max(progress, 0.0), over

    def _score(self, outcome: Outcome, profile: F64 | None, saturated: float) -> Attempt:
        mean = None if profile is None else float(np.trace(profile, axis1=1, axis2=2).mean() / 3)
        return Attempt(outcome, self.is_success(outcome), saturated, mean)

    def profile_or_failure(self, via_points: Sequence[ViaPoint]) -> tuple[F64, float] | Attempt:
        """:meth:`executed_profile`, or the failed :class:`Attempt` when none can be built."""
        try:
            return self.executed_profile(via_points)
        except ValueError as e:  # kmpgym errors are ValueErrors: report, don't crash
            return self._score(Outcome.failed(f"stiffness profile: {e}"), None, 0.0)

    def attempt(self, via_points: Sequence[ViaPoint] = (), record: bool = False) -> Attempt:
        """The whole execution: profile, saturation, run, success rule. Never raises on a bad
        profile: that is a failed :class:`Attempt` with the reason in ``outcome.failure``."""
        got = self.profile_or_failure(via_points)
        if isinstance(got, Attempt):
            return got
        profile, saturated = got
        outcome = self.sim.run(self._path, profile, record=record, spd_checked=True)
        return self._score(outcome, profile, saturated)

    def execute(self, via_points: Sequence[ViaPoint] = (), record: bool = False) -> Outcome:
        """The :class:`Outcome` of :meth:`attempt`."""
        return self.attempt(via_points, record).outcome

    @staticmethod
    def attempt_many(
        tasks: Sequence[PushButtonTask],
        via_points: Sequence[Sequence[ViaPoint]],
        record: bool = False,
        threads: int | None = None,
    ) -> list[Attempt]:
        """:meth:`attempt` for each task (each with its own simulation); the native
        executions run in parallel threads with the GIL released."""
        results: list[Attempt | None] = [None] * len(tasks)
        pending: list[tuple[int, F64, float]] = []
        for i, (task, points) in enumerate(zip(tasks, via_points, strict=True)):
            got = task.profile_or_failure(points)
            if isinstance(got, Attempt):
                results[i] = got
            else:
                pending.append((i, *got))
        outcomes = run_batch(
            [tasks[i].sim for i, _, _ in pending],
            [tasks[i].desired_path for i, _, _ in pending],
            [k for _, k, _ in pending],
            record=record,
            threads=threads,
            spd_checked=True,
        )
        for (i, k, saturated), outcome in zip(pending, outcomes, strict=True):
            results[i] = tasks[i]._score(outcome, k, saturated)
        return [r for r in results if r is not None]
