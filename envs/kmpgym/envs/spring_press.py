"""A sensed-spring press controller: the base of the closed loop's ``anchor="spring"``.

The tilted buttons differ in their spring (10–30 N at the threshold) and in their true axis,
neither of which the robot perceives well enough: the blind constant target presses 42 % of
them. What the press itself shows is enough for both:

* while the cap gives way, the sensed force along the axis grows with the tcp's progress at
  the spring's rate, F = s (preload + x) (:func:`spring_estimate`);
* the tcp, its tip seated in the cap's guide, moves along the cap's true axis (a force
  direction does not show it: at equilibrium the sensed force is the arm's own push).

:class:`SpringPress` turns that into a stiffness target per decision. It is used two ways:
as the base a residual action is decoded at (``StiffnessAction(anchor="spring")``, the
``kmpgym/PushButtonTiltedReplanSPD-v3`` id), and as a hand-written rule on its own
(``python -m agents.feedback_rule --rule spring``). The idea of regulating the press force
from the sensed contact is adaptive compliance / force-guided insertion; the spring estimate
is a plain least-squares fit on the samples a fixed point selects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from kmpgym.sim.scene import BUTTON_TRAVEL, TaskContext, rotation_from_z

F64 = NDArray[np.float64]

SPRING_RANGE = (300.0, 4000.0)
"""N/m: a slope outside this range is no spring estimate (the tilted springs: 833–2500)."""
AXIAL_RANGE = (300.0, 2500.0)
"""N/m: the axial stiffness :class:`SpringPress` asks for."""
MIN_PROGRESS = 2.5e-4
"""m: a sensed sample that progressed less since the one before is no sample of the travel."""
FIT_RESIDUAL = 1.5
"""N: the residual RMS below which a window's samples lie on one line (the sensor: 0.5 N)."""
CANDIDATES = np.geomspace(*SPRING_RANGE, 80)
"""N/m: the springs :func:`spring_estimate` tries."""
PRELOAD = TaskContext().preload
"""m: the button spring's preload compression (the scene's)."""
ANCHOR_STATE_WIDTH = 6
"""Entries :meth:`SpringPress.observed` adds to an observation
(``StiffnessAction(observe_anchor=True)``)."""
MAX_TURN_DEG = 20.0
"""Degrees: the direction of motion is taken for the axis only this close to the perceived."""


def spring_estimate(
    progress: F64,
    force: F64,
    min_force: float = 4.0,
    min_spread: float = 1e-3,
    candidates: F64 = CANDIDATES,
) -> float | None:
    """The button's spring (N/m) from sensed samples in time order (progress along the
    axis in m, axial force in N), or ``None`` where they do not show it.

    While the cap moves, F = s (preload + x): the slope of force over progress is s.
    Samples that did not progress since the one before (the cap not yet giving way, on its
    hard stop, held) are left out; samples while the tip slides down the guide (progress
    without force) or on the hard stop still bias a plain fit, and which samples are which
    depends on s itself. So the estimate is a fixed point: of the ``candidates`` s_c
    (:data:`CANDIDATES`: 80, geometric over :data:`SPRING_RANGE`), those whose window

    .. math:: s_c\\,\\text{preload} + 1\\,\\mathrm{N} < F < s_c\\,(\\text{preload} +
              \\text{travel} - 0.5\\,\\mathrm{mm})

    holds ≥ 3 samples above ``min_force`` spread over ``min_spread`` that lie on a line
    (residual RMS < :data:`FIT_RESIDUAL`) whose slope is within 10 % of s_c; of them the one
    with the most samples (ties: the closest agreement); its fitted slope."""
    progress = np.asarray(progress, float)
    force = np.asarray(force, float)
    moved = np.abs(np.diff(progress, prepend=-np.inf)) >= MIN_PROGRESS
    keep = (force > min_force) & moved
    candidates = np.asarray(candidates, float)
    column = candidates[:, None]
    windows = (  # one row per candidate; candidates share windows, so each is fitted once
        keep
        & (force > column * PRELOAD + 1.0)
        & (force < column * (PRELOAD + BUTTON_TRAVEL - 5e-4))
    )
    fits: dict[bytes, tuple[float, bool] | None] = {}
    best: tuple[int, float, float] | None = None  # (samples, -miss, slope)
    for candidate, window in zip(candidates, windows, strict=True):
        key = window.tobytes()
        if key not in fits:
            fits[key] = None
            if window.sum() >= 3 and np.ptp(progress[window]) >= min_spread:
                fit = np.polyfit(progress[window], force[window], 1)
                residual = force[window] - np.polyval(fit, progress[window])
                rms = float(np.sqrt(np.mean(residual**2)))
                fits[key] = (float(fit[0]), rms < FIT_RESIDUAL)
        line = fits[key]
        if line is None:
            continue
        slope, straight = line
        miss = abs(slope / float(candidate) - 1.0)
        if miss < 0.1 and straight and (best is None or (int(window.sum()), -miss) > best[:2]):
            best = (int(window.sum()), -miss, slope)
    return None if best is None else best[2]


@dataclass
class SpringPress:
    """Senses the spring, regulates the press force, follows the cap's motion (N/m, m).

    Call :meth:`reset` per episode and :meth:`update` once per decision with what the last
    segment sensed; :meth:`target` is then the decision's stiffness.

    * Until the spring is sensed the target is ``approach`` along the perceived axis.
    * With ŝ from the last ``history`` segments' samples (:func:`spring_estimate`), the
      axial stiffness moves by ``gain`` of the way to the k that gives the force holding the
      cap at ``depth_target``, F* = ŝ (preload + depth_target), at the plan's end:
      quasi-statically the cap gives Δx = (F' − F) / ŝ, and with the commanded penetration
      e still ahead at the path's end, F' = k (e − Δx) = F* gives

      .. math:: k = \\frac{\\hat s F^*}{\\hat s e + F - F^*}

      (``gain`` < 1: the loop over decisions rings otherwise).
    * ``follow_motion``: once the tcp moves more than ``min_motion`` between two decisions
      with the spring sensed (the tip seated, the cap giving way), the stiff direction turns
      onto that motion, the button's true axis (if within :data:`MAX_TURN_DEG` of the
      perceived one), so the press pushes along the axis and not into the guide's wall.
      Across it: ``across``.
    * ``spring_range`` (N/m): the springs the estimate may find (80 geometric candidates).
    * Until the spring is sensed, with ``force_cap`` (N) the axial stiffness is at most
      ``force_cap`` over the commanded penetration still ahead, so the press cannot ask
      for more force than the softest button allows before it knows which button it has;
      and with ``stall_gain`` > 1 it is multiplied by it for the next segment where the
      last one sensed more than ``stall_force`` (N) and progressed less than
      ``stall_motion`` (m): a stiff spring that stops the press must be pushed harder to
      show itself. (Both off by default: ``kmpgym/PushButtonTiltedReplanSPD-v3``.)
    * ``told_spring`` / ``told_axis`` (set after :meth:`reset`, for analyses only; no robot
      senses either): every estimate the samples give is replaced by the true spring, from
      the decision the estimate first exists (the regulation with a perfect estimate, timed
      as the real one), and the stiff direction is the true axis from the first decision on.
      ``python -m agents.feedback_rule --rule told`` measures what the estimates cost.
    """

    approach: float = 650.0
    depth_target: float = 0.0095
    gain: float = 0.5
    across: float = 80.0
    history: int = 3
    follow_motion: bool = True
    min_motion: float = 0.0015
    spring_range: tuple[float, float] = SPRING_RANGE
    force_cap: float | None = None
    stall_gain: float = 1.0
    stall_force: float = 5.0
    stall_motion: float = 1e-3
    spring: float | None = field(default=None, init=False)
    """The spring estimate (N/m), ``None`` before the press shows it."""
    axial: float = field(default=0.0, init=False)
    """The axial stiffness (N/m) the target asks for."""
    direction: F64 | None = field(default=None, init=False)
    """The sensed direction of the cap's travel (world), ``None`` before it moved."""
    told_spring: float | None = field(default=None, init=False)
    """N/m: the true spring, replacing every estimate (analyses only; ``None``: sensed)."""
    told_axis: F64 | None = field(default=None, init=False)
    """The true axis (world, unit), replacing the sensed direction (analyses only)."""

    def __post_init__(self) -> None:
        positive = ["approach", "depth_target", "gain", "across", "min_motion"]
        positive += ["stall_gain", "stall_force", "stall_motion"]
        if self.force_cap is not None:
            positive.append("force_cap")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"SpringPress.{name} must be a positive number, got {value!r}")
        if not (isinstance(self.history, int) and self.history >= 1):
            raise ValueError(f"SpringPress.history must be an integer >= 1, got {self.history!r}")
        if self.stall_gain < 1.0:
            raise ValueError(f"SpringPress.stall_gain must be >= 1, got {self.stall_gain!r}")
        try:
            low, high = (float(v) for v in self.spring_range)
        except (TypeError, ValueError):
            low = high = math.nan
        if not (0 < low < high < math.inf):
            raise ValueError(
                "SpringPress.spring_range must be two increasing positive numbers (N/m), got "
                f"{self.spring_range!r}"
            )
        self.spring_range = (low, high)
        self._candidates = np.geomspace(low, high, len(CANDIDATES))
        self.reset()

    def reset(self) -> None:
        """Forgets the episode: no samples, no estimate, the approach stiffness (and nothing
        told)."""
        self.told_spring = None
        self.told_axis = None
        self._samples: list[tuple[float, float]] = []
        self._position: F64 | None = None
        self.spring = None
        self.axial = float(self.approach)
        self.direction = None

    def update(
        self,
        progress: F64,
        axial_force: F64,
        tcp_position: F64,
        perceived_axis: F64,
        plan_end: F64,
        samples_per_segment: int,
    ) -> None:
        """One decision: the last segment's sensed samples (progress along the perceived axis
        since the contact onset, m; force along it, N; in time order), the tcp's position
        now and the plan's last position (world, m). Samples that are not finite (a segment
        that did not run) are left out."""
        axis = np.asarray(perceived_axis, float)
        progress = np.asarray(progress, float)
        axial_force = np.abs(np.asarray(axial_force, float))
        sensed = np.isfinite(progress) & np.isfinite(axial_force)  # an empty segment: NaN
        progress, axial_force = progress[sensed], axial_force[sensed]
        self._samples += list(zip(progress, axial_force, strict=True))
        self._samples = self._samples[-samples_per_segment * self.history :]
        if self._samples:
            points = np.array(self._samples)
            estimate = spring_estimate(points[:, 0], points[:, 1], candidates=self._candidates)
            if estimate is not None:
                self.spring = estimate if self.told_spring is None else float(self.told_spring)
        p = np.asarray(tcp_position, float)
        if self.follow_motion and self._position is not None and self.spring is not None:
            step = self._position - p
            if np.linalg.norm(step) > self.min_motion:
                u = step / np.linalg.norm(step)
                u = u if u @ axis > 0 else -u
                if u @ axis > np.cos(np.radians(MAX_TURN_DEG)):
                    self.direction = u
        self._position = p
        if self.told_axis is not None:
            self.direction = np.asarray(self.told_axis, float)
        if self.spring is not None and len(axial_force):
            s = self.spring
            wanted = s * (PRELOAD + self.depth_target)
            force = abs(float(axial_force[-1]))
            ahead = float((p - np.asarray(plan_end, float)) @ axis)
            denominator = s * ahead + force - wanted
            k = s * wanted / denominator if denominator > 1e-6 else AXIAL_RANGE[1]
            self.axial = float(np.clip(self.axial + self.gain * (k - self.axial), *AXIAL_RANGE))
        if self.spring is None and self.force_cap is not None:
            ahead = float((p - np.asarray(plan_end, float)) @ axis)
            cap = self.force_cap / max(ahead, 1e-3)
            self.axial = float(np.clip(cap, AXIAL_RANGE[0], max(self.approach, AXIAL_RANGE[0])))
        if self.spring is None and self.stall_gain > 1.0 and len(axial_force):
            if axial_force[-1] > self.stall_force and np.ptp(progress) < self.stall_motion:
                self.axial = float(min(self.axial * self.stall_gain, AXIAL_RANGE[1]))

    def observed(self, perceived_axis: F64, rotation: F64) -> F64:
        """The controller's state as :data:`ANCHOR_STATE_WIDTH` observation entries: 1 once
        the spring is sensed (else −1), ln(ŝ / 1500 N/m) / ln 3 (0 before), ln(axial /
        900 N/m) / ln 3, and the stiff direction (the perceived axis before the motion shows
        one) in the frame of ``rotation`` (the action's)."""
        d = np.asarray(perceived_axis, float) if self.direction is None else self.direction
        spring = 0.0 if self.spring is None else math.log(self.spring / 1500.0) / math.log(3.0)
        return np.concatenate(
            [
                [1.0 if self.spring is not None else -1.0, spring],
                [math.log(self.axial / 900.0) / math.log(3.0)],
                np.asarray(rotation, float).T @ d,
            ]
        )

    def target(self, perceived_axis: F64) -> F64:
        """The decision's K (world axes): R_d diag(across, across, axial) R_dᵀ, R_d onto the
        sensed direction of travel (the perceived axis before there is one)."""
        d = np.asarray(perceived_axis, float) if self.direction is None else self.direction
        r = rotation_from_z(d)
        return np.asarray(r @ np.diag([self.across, self.across, self.axial]) @ r.T)
