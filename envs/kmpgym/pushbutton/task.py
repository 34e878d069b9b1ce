"""A push-button task instance: prior + simulation + context, and context sampling."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kmpgym.pushbutton.prior import PushButtonPrior, ViaPoint
from kmpgym.sim.episode import Outcome, PushButtonSim
from kmpgym.sim.scene import TaskContext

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


class PushButtonTask:
    """Executes the prior (with optional via-SPD points) in a given context.

    Parameters
    ----------
    prior
        The learned prior; learned from the shipped demonstrations by default.
    context
        Initial task context.
    controller_kwargs
        Passed on to the impedance controller (e.g. ``damping_ratio``).
    """

    def __init__(
        self,
        prior: PushButtonPrior | None = None,
        context: TaskContext | None = None,
        **controller_kwargs: Any,
    ) -> None:
        self.prior = prior or PushButtonPrior()
        self.context = context or TaskContext()
        self.sim = PushButtonSim(self.context, **controller_kwargs)
        self._path = self.prior.desired_path(self.context)

    def set_context(self, context: TaskContext) -> None:
        self.context = context
        self.sim.set_context(context)
        self._path = self.prior.desired_path(context)

    @property
    def desired_path(self) -> np.ndarray:
        return self._path

    def stiffness_profile(self, via_points: Sequence[ViaPoint] = ()) -> np.ndarray:
        return self.prior.stiffness_profile(self._path, tuple(via_points))

    def execute(self, via_points: Sequence[ViaPoint] = (), record: bool = False) -> Outcome:
        """Runs one execution; never raises on a bad profile (see :class:`Outcome`)."""
        try:
            stiffness = self.stiffness_profile(via_points)
        except ValueError as e:  # kmpgym errors are ValueErrors: report, don't crash
            return Outcome(False, 0.0, 0.0, 0.0, failure=f"stiffness profile: {e}")
        return self.sim.run(self._path, stiffness, record=record)
