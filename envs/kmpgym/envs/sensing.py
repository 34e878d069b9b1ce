"""What the closed-loop robot senses of the contact, segment by segment: a filtered force
sensor, its peak, where the contact began and, where a task judges it, the side load."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from kmpgym.sim.episode import Execution
from kmpgym.sim.sensing import SideLoadRule

F64 = NDArray[np.float64]

CONTACT_FORCE_THRESHOLD = 1.0
"""Measured force (N) from which the robot counts the peg as in contact (onset of the press
depth)."""
FORCE_FILTER_STEPS = 10
"""The force sensor reading is the mean over the last 10 control steps (20 ms)."""


class ContactSensing:
    """The sensed contact of one episode, updated after every executed segment.

    ``force`` and ``force_vector`` are the mean contact force (norm and vector, N, world
    axes) over the last :data:`FORCE_FILTER_STEPS` control steps; ``peak`` the largest force
    so far; ``onset`` the tcp position where the force first exceeded
    :data:`CONTACT_FORCE_THRESHOLD` (``None`` before); ``side_load`` the side load of the
    whole execution so far by ``side_load_rule`` (the task's, for its context; ``None``
    without a rule).
    Sensor noise is the observation's concern, not added here.
    """

    def __init__(self, side_load_rule: SideLoadRule | None = None) -> None:
        self.rule = side_load_rule
        self.force = 0.0
        self.force_vector = np.zeros(3)
        self.peak = 0.0
        self.onset: F64 | None = None
        self.side_load: float | None = None

    def update(self, execution: Execution, since: int) -> None:
        """Reads the segment that began at control step ``since`` (and, with a side-load
        rule, the side load of the whole execution) without copying the recorded rows."""
        reading = execution.read_contact(
            since, FORCE_FILTER_STEPS, CONTACT_FORCE_THRESHOLD, self.rule
        )
        self.force = reading.force
        self.force_vector = reading.force_vector
        if reading.segment_peak is not None:
            self.peak = max(self.peak, reading.segment_peak)
        if self.onset is None and reading.first_contact is not None:
            self.onset = reading.first_contact
        if reading.side_load is not None:
            # The judge's side load (true axis) of the whole execution so far.
            self.side_load = reading.side_load
