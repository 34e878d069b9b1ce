"""The button world an env is posed on: where contexts come from, what the robot perceives
of them, the cap, the success rule and how the prior plans to a button. Named families are
registered here; how an action becomes a stiffness is :mod:`kmpgym.envs.actions`' concern.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from kmpgym.envs.checks import check_ranges
from kmpgym.sim.scene import ConeGuide, TaskContext
from kmpgym.task.attempts import (
    FORCE_RANGE,
    POSITION_RANGE,
    PRIOR_FRAMES,
    SAFETY_FORCE_LIMIT,
    check_tilt_range,
    sample_context,
)
from kmpgym.task.prior import STIFFNESS_INPUTS


@dataclass(frozen=True)
class ContextDistribution:
    """Where random contexts come from: the button within ±``position_range`` (m) of the
    nominal position along x, y and z, the required force uniform in ``force_range`` (N).
    The envs sample their episodes from it, and ``agents.common.evaluation_contexts`` draws
    the evaluation contexts of an env from the same one."""

    position_range: float = POSITION_RANGE
    force_range: tuple[float, float] = FORCE_RANGE
    tilt_range: tuple[float, float] = (0.0, 0.0)
    """deg: the axis is tilted by a uniform angle in it (vertical buttons by default)."""

    def __post_init__(self) -> None:
        position, force = check_ranges(self.position_range, self.force_range)
        object.__setattr__(self, "position_range", position)
        object.__setattr__(self, "force_range", force)
        object.__setattr__(self, "tilt_range", check_tilt_range(self.tilt_range))

    def sample(self, rng: np.random.Generator) -> TaskContext:
        return sample_context(
            rng,
            position_range=self.position_range,
            force_range=self.force_range,
            tilt_range=self.tilt_range,
        )


def as_guide(guide: ConeGuide | dict[str, Any] | None) -> ConeGuide | None:
    """A ``guide`` as a :class:`ConeGuide`: one, a dict of its fields (JSON; ``{}`` is the
    default guide) or ``None`` (a flat cap)."""
    if guide is None or isinstance(guide, ConeGuide):
        return guide
    if not isinstance(guide, dict):
        raise ValueError(f"guide must be a ConeGuide, a dict of its fields or None, got {guide!r}")
    try:
        return ConeGuide(**guide)
    except TypeError as e:
        raise ValueError(f"guide: {e} (the fields of kmpgym.sim.scene.ConeGuide)") from None


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ButtonFamily:
    """A family of push-button contexts and how they are judged (validated at construction;
    the defaults are the paper's vertical, flat-capped buttons of ``-v0``).

    | field | meaning |
    |---|---|
    | ``position_range`` | m; the button within ± it of (0.50, 0, 0.20) along x, y, z |
    | ``force_range`` | N; required press force, uniform in it |
    | ``tilt_range`` | deg; axis tilt, uniform in it, about a random horizontal direction |
    | ``position_noise`` | m; σ of the perceived seat, per axis |
    | ``axis_noise`` | deg; σ of the perceived axis, about two directions (0–30) |
    | ``guide`` | a :class:`~kmpgym.sim.scene.ConeGuide` (or a dict of its fields), ``None``: flat |
    | ``safety_force_limit`` | N; a press above it is no success |
    | ``force_margin`` | N; fragile buttons: the peak within required + margin |
    | ``lateral_force_limit`` | N; success needs the side load across the true axis within it |
    | ``plan_to_perceived`` | the path goes to the perceived seat and axis, not the true ones |
    | ``prior_frame`` | ``"world"``: the stiffness skill queried at world positions, its K in |
    |  | world axes; ``"task"``: queried in the planned button frame, K transported R K Rᵀ |
    | ``stiffness_input`` | ``"position"``: the paper's position-indexed stiffness skill; |
    |  | ``"time"``: the skill over time, so the stiffness can change where the path stands |
    |  | still (the press's end, the hold) |
    """

    position_range: float = POSITION_RANGE
    force_range: tuple[float, float] = FORCE_RANGE
    tilt_range: tuple[float, float] = (0.0, 0.0)
    position_noise: float = 0.0
    axis_noise: float = 0.0
    guide: ConeGuide | None = None
    safety_force_limit: float = SAFETY_FORCE_LIMIT
    force_margin: float | None = None
    lateral_force_limit: float | None = None
    plan_to_perceived: bool = False
    prior_frame: str = "world"
    stiffness_input: str = "position"

    def __post_init__(self) -> None:
        # One source of truth for the ranges: the context distribution checks them.
        contexts = ContextDistribution(
            _number("position_range", self.position_range), self.force_range, self.tilt_range
        )
        object.__setattr__(self, "position_range", contexts.position_range)
        object.__setattr__(self, "force_range", contexts.force_range)
        object.__setattr__(self, "tilt_range", contexts.tilt_range)
        noise = _number("position_noise", self.position_noise)
        if not (math.isfinite(noise) and 0.0 <= noise <= 0.05):
            raise ValueError(f"position_noise must be in [0, 0.05] m, got {self.position_noise!r}")
        object.__setattr__(self, "position_noise", noise)
        axis_noise = _number("axis_noise", self.axis_noise)
        if not (math.isfinite(axis_noise) and 0.0 <= axis_noise <= 30.0):
            raise ValueError(f"axis_noise must be in [0, 30] deg, got {self.axis_noise!r}")
        object.__setattr__(self, "axis_noise", axis_noise)
        if self.tilt_range[1] + 3.0 * axis_noise >= 90.0:
            raise ValueError(
                f"tilt_range up to {self.tilt_range[1]:g} deg with axis_noise {axis_noise:g} "
                "deg perceives axes at or below the horizon (tilt + 3σ >= 90 deg): lower either"
            )
        object.__setattr__(self, "guide", as_guide(self.guide))
        limit = _number("safety_force_limit", self.safety_force_limit)
        if not (math.isfinite(limit) and limit > 0):
            raise ValueError(f"safety_force_limit must be positive and finite, got {limit!r}")
        object.__setattr__(self, "safety_force_limit", limit)
        for name in ("force_margin", "lateral_force_limit"):
            value = getattr(self, name)
            if value is None:
                continue
            value = _number(name, value)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite (or None), got {value!r}")
            object.__setattr__(self, name, value)
        if not isinstance(self.plan_to_perceived, (bool, np.bool_)):
            raise ValueError(
                f"plan_to_perceived must be True or False, got {self.plan_to_perceived!r}"
            )
        object.__setattr__(self, "plan_to_perceived", bool(self.plan_to_perceived))
        if self.prior_frame not in PRIOR_FRAMES:
            raise ValueError(f"prior_frame must be one of {PRIOR_FRAMES}, got {self.prior_frame!r}")
        if self.stiffness_input not in STIFFNESS_INPUTS:
            raise ValueError(
                f"stiffness_input must be one of {STIFFNESS_INPUTS}, got {self.stiffness_input!r}"
            )

    @property
    def contexts(self) -> ContextDistribution:
        """The family's context distribution."""
        return ContextDistribution(self.position_range, self.force_range, self.tilt_range)

    @property
    def observes_axis(self) -> bool:
        """Whether the perceived axis is observed (tilted or axis-noisy families)."""
        return self.tilt_range[1] > 0.0 or self.axis_noise > 0.0

    def task_kwargs(self) -> dict[str, Any]:
        """The :class:`~kmpgym.task.attempts.PushButtonTask` arguments of the family."""
        return {
            "safety_force_limit": self.safety_force_limit,
            "force_margin": self.force_margin,
            "guide": self.guide,
            "lateral_force_limit": self.lateral_force_limit,
            "prior_frame": self.prior_frame,
            "stiffness_input": self.stiffness_input,
        }

    def replace(self, **changes: Any) -> ButtonFamily:
        return dataclasses.replace(self, **changes)


V0 = ButtonFamily()
"""The paper's task: vertical buttons within ±3 cm, 6–30 N, perceived exactly."""
FRAGILE = ButtonFamily(force_margin=8.0, position_noise=0.01)
"""Uncertain, fragile buttons: the peak force within required + 8 N, the seat perceived with
1 cm noise (the path still goes to the true button; the error is in what is observed)."""
TILTED = ButtonFamily(
    force_range=(10.0, 30.0),
    tilt_range=(10.0, 25.0),
    position_noise=0.005,
    axis_noise=3.0,
    guide=ConeGuide(),
    force_margin=8.0,
    lateral_force_limit=3.0,
    plan_to_perceived=True,
)
"""Tilted, perceived buttons: the axis tilted 10–25° about a random horizontal direction,
perceived with σ = 5 mm (seat, per axis) and 3° (axis); the path planned to the perceived
pose; the default :class:`~kmpgym.sim.scene.ConeGuide`; a success keeps the peak force
within required + 8 N and the side load within 3 N; required forces 10–30 N."""
TILTED_TASK_PRIOR = TILTED.replace(prior_frame="task")
""":data:`TILTED` with the stiffness prior in the planned button frame (the demonstration
moved and turned with the button)."""

TILTED_NOISY_AXIS = TILTED_TASK_PRIOR.replace(axis_noise=10.0)
""":data:`TILTED_TASK_PRIOR` with the axis perceived at σ = 10° instead of 3°: a frame built on
the perceived axis is off by ~12° on average, so the compliant directions must come from
elsewhere — a stiffness turned off the perceived axis, or the sensed side force."""

TILTED_OVER_TIME = TILTED_TASK_PRIOR.replace(stiffness_input="time")
""":data:`TILTED_TASK_PRIOR` with the stiffness skill over time: the closed loop's via-points
set the stiffness of the press's end and the hold too (the path stands still there)."""
TILTED_NOISY_AXIS_OVER_TIME = TILTED_NOISY_AXIS.replace(stiffness_input="time")
""":data:`TILTED_NOISY_AXIS` with the stiffness skill over time."""

FAMILIES: dict[str, ButtonFamily] = {
    "v0": V0,
    "fragile": FRAGILE,
    "tilted": TILTED,
    "tilted-task-prior": TILTED_TASK_PRIOR,
    "tilted-noisy-axis": TILTED_NOISY_AXIS,
    "tilted-over-time": TILTED_OVER_TIME,
    "tilted-noisy-axis-over-time": TILTED_NOISY_AXIS_OVER_TIME,
}
"""The registered families by name (an env's ``family`` argument accepts these names)."""


def register_family(name: str, family: ButtonFamily) -> None:
    """Adds ``family`` under ``name`` (refused if the name is taken)."""
    if name in FAMILIES:
        raise ValueError(f"a family named {name!r} is registered already")
    if not isinstance(family, ButtonFamily):
        raise ValueError(f"family must be a ButtonFamily, got {type(family).__name__}")
    FAMILIES[name] = family


def as_family(value: ButtonFamily | str | dict[str, Any] | None, default: str) -> ButtonFamily:
    """An env's ``family`` argument as a :class:`ButtonFamily`: ``None`` (the env's
    ``default`` family), the object, a registered name (:data:`FAMILIES`), or a dict of fields
    over a registered family named by its ``"base"`` key (the env's default without one),
    e.g. ``{"base": "tilted", "axis_noise": 10.0}`` (JSON ``--env-kwargs``, RL Zoo YAML)."""
    if value is None:
        value = default
    if isinstance(value, ButtonFamily):
        return value
    if isinstance(value, str):
        if value not in FAMILIES:
            raise ValueError(f"unknown family {value!r}; registered: {', '.join(FAMILIES)}")
        return FAMILIES[value]
    if isinstance(value, dict):
        changes = dict(value)
        base = as_family(changes.pop("base", default), default)
        fields = {f.name for f in dataclasses.fields(ButtonFamily)}
        unknown = sorted(set(changes) - fields)
        if unknown:
            raise ValueError(
                f"family: unknown field(s) {unknown}; ButtonFamily has {sorted(fields)} "
                "(and 'base', a registered family's name)"
            )
        for name in ("force_range", "tilt_range"):
            if isinstance(changes.get(name), list):
                changes[name] = tuple(changes[name])
        return base.replace(**changes)
    raise ValueError(
        f"family must be a ButtonFamily, a registered name ({', '.join(FAMILIES)}) or a dict, "
        f"got {type(value).__name__}"
    )
