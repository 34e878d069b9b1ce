"""What a closed-loop robot senses of the contact, read from an execution's recorded rows:
the filtered force sensor, the segment's peak, where the contact began and the side load
across the button's axis.

The native runner reads them in Rust (``NativeEpisode.read_contact``, no copy of the rows);
:func:`read_contact_rows` is the NumPy reference it is tested against, and what the NumPy
runner uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SideLoadRule:
    """How the side load is judged: the force across ``axis`` (unit, world) while the travel
    is past ``press_threshold`` (m), averaged over a centred window of ``window`` rows."""

    axis: tuple[float, float, float]
    press_threshold: float
    window: int

    def as_native(self) -> tuple[tuple[float, float, float], float, int]:
        return (self.axis, float(self.press_threshold), int(self.window))


@dataclass(frozen=True)
class ContactReading:
    """One reading after a segment: the mean force norm ``force`` (N) and vector
    ``force_vector`` over its last rows, its largest norm ``segment_peak`` (``None`` for an
    empty segment), the tcp position ``first_contact`` of its first row above the contact
    threshold, and with a rule the ``side_load`` of the whole execution so far."""

    force: float
    force_vector: F64
    segment_peak: float | None
    first_contact: F64 | None
    side_load: float | None


def side_load(contact_force: F64, travel: F64, rule: SideLoadRule) -> float:
    """The largest norm (N) of the force across the rule's axis, averaged over its window
    (``np.convolve(.., "same")``), over the rows past its threshold; 0 when none is."""
    n = np.asarray(rule.axis, float)
    f = np.asarray(contact_force, float)
    pressed = np.asarray(travel) > rule.press_threshold
    if not pressed.any():
        return 0.0
    lateral = f - np.outer(f @ n, n)
    kernel = np.ones(rule.window) / rule.window
    smooth = np.stack([np.convolve(lateral[:, k], kernel, "same") for k in range(3)], axis=1)
    return float(np.linalg.norm(smooth[pressed], axis=1).max())


def read_contact_rows(
    rows: dict[str, F64],
    since: int,
    filter_steps: int,
    threshold: float,
    side: SideLoadRule | None = None,
) -> ContactReading:
    """The reading of recorded ``rows`` (``p``, ``contact_force``, ``travel`` from step 0)
    after the segment that began at step ``since``."""
    vectors = rows["contact_force"][since:]
    force = np.linalg.norm(vectors, axis=1)
    empty = len(force) == 0
    hit = np.flatnonzero(force > threshold)
    return ContactReading(
        force=0.0 if empty else float(force[-filter_steps:].mean()),
        force_vector=np.zeros(3) if empty else vectors[-filter_steps:].mean(axis=0),
        segment_peak=None if empty else float(force.max()),
        first_contact=np.asarray(rows["p"][since + hit[0]], float) if len(hit) else None,
        side_load=None if side is None else side_load(rows["contact_force"], rows["travel"], side),
    )
