"""How an action becomes a stiffness: the structure, frame and bounds of the via-SPD
parameterisation, kept apart from the button family (the world), as robosuite keeps its
controller configs apart from its tasks.

A :class:`StiffnessAction` owns everything an env needs to turn tangent coordinates into a
stiffness and back: how many coordinates a via-point takes, the decode at a base stiffness
(SPD by construction), the projection of a planned profile onto the structure, and the
frame the observation reports K in. A new parameterisation is one subclass in this file.

Frames: ``world`` (the robot's base axes) or ``task`` (the perceived button frame: +z along
the perceived axis, R = the shortest rotation of +z onto it, as the path uses). Transporting
an SPD matrix into a rotated frame is the congruence K ↦ R K Rᵀ, an isometry of the
affine-invariant metric, so bounds on the eigenvalues of the tangent hold in either frame.

Structures and their peers:

| ``structure``, ``frame`` | K(t) executed | peer |
|---|---|---|
| ``full``, ``world`` | any SPD | the paper's via-SPD points |
| ``full``, ``task`` | any SPD, coordinates in the button frame | task-frame impedance |
| ``diagonal``, ``world`` | diag(k_x, k_y, k_z) in base axes | robosuite ``variable_kp`` |
| ``diagonal``, ``task`` | R diag(k_1, k_2, k_3) Rᵀ | Isaac Lab OSC, variable gains, task frame |
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kmpgym import spd
from kmpgym.envs.checks import check_stiffness_range
from kmpgym.task.attempts import STIFFNESS_RANGE, diagonal_part

F64 = NDArray[np.float64]

STRUCTURES = ("full", "diagonal")
"""``full``: every K(t) a full SPD matrix; ``diagonal``: per-axis gains in the action's frame."""
FRAMES = ("world", "task")
"""``world``: base axes; ``task``: the perceived button frame (+z on the perceived axis)."""
ANCHORS = ("prior", "executed", "nominal", "spring")
"""The base stiffness P a via-point's tangent is taken at: ``prior``, the prior's K at the
via-point's input (a zero action reproduces the prior; the one-shot env's only anchor);
``executed``, the stiffness executed now (closed loop: a zero action holds it); ``nominal``,
a constant stiff along the perceived axis and compliant across it, R diag(a, a, k) Rᵀ with
(a, k) = ``nominal_stiffness`` (closed loop: a zero action tracks it, a constant action is a
constant stiffness: the residual about a task-frame nominal); ``spring``, the target of the
sensed-spring press controller (:class:`~kmpgym.envs.spring_press.SpringPress`, started at
(a, k) = ``nominal_stiffness`` across and along; closed loop with the segment's samples: a
zero action is that feedback rule, the action a residual about it)."""


@dataclass(frozen=True)
class StiffnessAction:
    """The via-SPD action's parameterisation (validated at construction).

    A via-point's tangent coordinates ``a`` (``tangent_width`` of them, in [-1, 1]) decode at
    a base stiffness P to

    .. math:: K = P^{1/2} \\exp(\\mathrm{clip}_{\\pm\\rho}(S)) P^{1/2},
              \\quad S = R\\,\\mathrm{unmandel}(c\\,a)\\,R^\\top

    with c = ``tangent_scale``, ρ = ``max_log_ratio`` (eigenvalues of S clipped), R the
    frame's rotation; per-axis gains use only the 3 diagonal Mandel coordinates (off-diagonal
    0 in the frame) and execute the diagonal, in the frame, of every planned K(t). The
    executed eigenvalues are saturated to ``stiffness_range`` (N/m); ``via_covariance`` is
    the KMP covariance a via-point is inserted with; ``anchor`` (:data:`ANCHORS`) is where P
    comes from.
    """

    structure: str = "full"
    frame: str = "world"
    tangent_scale: float = 1.0
    max_log_ratio: float = 1.0
    stiffness_range: tuple[float, float] = STIFFNESS_RANGE
    via_covariance: float = 1e-6
    anchor: str = "prior"
    off_diagonal_scale: float = 1.0
    """Full SPD: the 3 off-diagonal coordinates (in the frame) are scaled by it as well, so
    that exploration mostly scales the frame's axes and turns them less (1: as the rest)."""
    nominal_stiffness: tuple[float, float] = (200.0, 1000.0)
    """N/m across and along the perceived axis: the base of ``anchor="nominal"`` (and the
    start of ``anchor="spring"``'s controller)."""
    press: dict[str, Any] | None = field(default=None, hash=False)
    """``anchor="spring"``: the controller's other parameters over its defaults, the fields
    of :class:`~kmpgym.envs.spring_press.SpringPress` but ``approach`` and ``across`` (those
    are ``nominal_stiffness``), e.g. ``{"force_cap": 18.0}``."""
    observe_anchor: bool = False
    """``anchor="spring"``: the observation also reports the controller's state after the
    decision's update (:data:`ANCHOR_STATE_WIDTH` entries: spring sensed or not, its estimate,
    the axial stiffness asked for, the stiff direction in the action's frame), so that a
    residual can depend on what the controller believes."""

    def __post_init__(self) -> None:
        if self.anchor not in ANCHORS:
            raise ValueError(f"anchor must be one of {ANCHORS}, got {self.anchor!r}")
        if self.structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {self.structure!r}")
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        for name in ("tangent_scale", "max_log_ratio", "via_covariance", "off_diagonal_scale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        object.__setattr__(self, "stiffness_range", check_stiffness_range(self.stiffness_range))
        try:
            across, along = (float(v) for v in self.nominal_stiffness)
        except (TypeError, ValueError):
            raise ValueError(
                f"nominal_stiffness must be two numbers (N/m across, along), got "
                f"{self.nominal_stiffness!r}"
            ) from None
        lo, hi = self.stiffness_range
        if not (lo <= across <= hi and lo <= along <= hi):
            raise ValueError(
                f"nominal_stiffness must be within stiffness_range [{lo:g}, {hi:g}] N/m, got "
                f"{self.nominal_stiffness!r}"
            )
        object.__setattr__(self, "nominal_stiffness", (across, along))
        object.__setattr__(self, "press", self._checked_press())
        if not isinstance(self.observe_anchor, (bool, np.bool_)):
            raise ValueError(f"observe_anchor must be true or false, got {self.observe_anchor!r}")
        if self.observe_anchor and self.anchor != "spring":
            raise ValueError(
                f'observe_anchor reports anchor "spring"\'s controller; anchor is {self.anchor!r}'
            )
        object.__setattr__(self, "observe_anchor", bool(self.observe_anchor))

    def _checked_press(self) -> dict[str, Any] | None:
        if self.press is None:
            return None
        if self.anchor != "spring":
            raise ValueError(
                f'press configures anchor "spring"\'s controller; anchor is {self.anchor!r}'
            )
        if not isinstance(self.press, dict):
            raise ValueError(f"press must be a dict of SpringPress fields, got {self.press!r}")
        from kmpgym.envs.spring_press import SpringPress

        names = {f.name for f in dataclasses.fields(SpringPress) if f.init}
        allowed = names - {"approach", "across"}
        unknown = sorted(set(self.press) - allowed)
        if unknown:
            raise ValueError(
                f"press: unknown field(s) {unknown}; it takes {sorted(allowed)} "
                "(approach and across are nominal_stiffness)"
            )
        press = dict(self.press)
        if isinstance(press.get("spring_range"), list):
            press["spring_range"] = tuple(press["spring_range"])  # JSON
        across, along = self.nominal_stiffness
        SpringPress(approach=along, across=across, **press)  # a ValueError naming the field
        return press

    def spring_press(self) -> Any:
        """A new controller of ``anchor="spring"``: a
        :class:`~kmpgym.envs.spring_press.SpringPress` started at ``nominal_stiffness``."""
        from kmpgym.envs.spring_press import SpringPress

        across, along = self.nominal_stiffness
        return SpringPress(approach=along, across=across, **(self.press or {}))

    @property
    def name(self) -> str:
        """``structure-frame``, e.g. ``full-task``."""
        return f"{self.structure}-{self.frame}"

    @property
    def diagonal(self) -> bool:
        return self.structure == "diagonal"

    @property
    def tangent_width(self) -> int:
        """Tangent coordinates per via-point: 6 (full SPD) or 3 (per-axis gains)."""
        return 3 if self.diagonal else 6

    def rotation(self, perceived_axis: F64) -> F64:
        """R of the action's frame: the identity (world) or the shortest rotation of +z onto
        the perceived axis (task)."""
        from kmpgym.sim.scene import rotation_from_z

        if self.frame == "world":
            return np.eye(3)
        return rotation_from_z(np.asarray(perceived_axis, float))

    def tangent(self, coordinates: F64, rotation: F64) -> F64:
        """The 6 Mandel coordinates (world frame, diagonal first) of a via-point's
        ``coordinates``: S_world = R S Rᵀ (a rotation keeps the eigenvalues of S)."""
        c = np.asarray(coordinates, float)
        if self.diagonal:
            c = np.concatenate([c, np.zeros(3)])
        elif self.off_diagonal_scale != 1.0:
            c = np.concatenate([c[:3], self.off_diagonal_scale * c[3:]])
        if self.frame == "world":
            return c
        return np.asarray(spd.mandel(rotation @ spd.unmandel(c) @ rotation.T))

    def decode(self, base: F64, coordinates: F64, rotation: F64) -> F64:
        """K at the base stiffness ``base`` (3×3 SPD, already :meth:`project`-ed) for one
        via-point's tangent ``coordinates``: SPD for any finite coordinates."""
        return spd.bounded_exp_map(
            base, self.tangent(coordinates, rotation), self.tangent_scale, self.max_log_ratio
        )

    def nominal(self, perceived_axis: F64) -> F64:
        """The ``nominal`` anchor's K (world axes): R_d diag(a, a, k) R_dᵀ, R_d onto the
        perceived axis, projected onto the structure in the action's frame."""
        from kmpgym.sim.scene import rotation_from_z

        across, along = self.nominal_stiffness
        r = rotation_from_z(np.asarray(perceived_axis, float))
        k = r @ np.diag([across, across, along]) @ r.T
        return self.project(k, self.rotation(perceived_axis))

    def project(self, profile: F64, rotation: F64) -> F64:
        """``profile`` ([S, 3, 3] or [3, 3]) on the structure: itself (full SPD), or the
        diagonal of each K in the action's frame, R diag(Rᵀ K R) Rᵀ (SPD: the diagonal of an
        SPD matrix is positive and within its eigenvalue range)."""
        if not self.diagonal:
            return profile
        k = np.asarray(profile, float)
        single = k.ndim == 2
        batch = k[None] if single else k
        if self.frame == "world":
            out = diagonal_part(batch)
        else:
            r = rotation
            inner = np.einsum("ji,sjk,kl->sil", r, batch, r)
            out = np.einsum("ij,sjk,lk->sil", r, diagonal_part(inner), r)
        return out[0] if single else out

    def observed(self, stiffness: F64, rotation: F64) -> F64:
        """K as the observation reports it: in the action's frame, Rᵀ K R."""
        return np.asarray(rotation.T @ stiffness @ rotation)

    def replace(self, **changes: Any) -> StiffnessAction:
        return dataclasses.replace(self, **changes)


ACTION_NAMES = ("full-world", "full-task", "diagonal-world", "diagonal-task")
"""Names an env's ``action`` argument accepts (``full`` and ``diagonal`` mean ``-world``):
the structure and frame, over the env's own bounds."""


def as_action(
    value: StiffnessAction | str | dict[str, Any] | None, default: StiffnessAction
) -> StiffnessAction:
    """An env's ``action`` argument as a :class:`StiffnessAction`: ``None`` (the env's
    ``default``), the object, a name of :data:`ACTION_NAMES` (its structure and frame over
    the default's bounds), or a dict of fields over the default (JSON ``--env-kwargs``, RL Zoo
    YAML), e.g. ``{"structure": "diagonal", "frame": "task", "tangent_scale": 0.5}``."""
    if value is None:
        return default
    if isinstance(value, StiffnessAction):
        return value
    if isinstance(value, str):
        name = {"full": "full-world", "diagonal": "diagonal-world"}.get(value, value)
        if name not in ACTION_NAMES:
            raise ValueError(
                f"action must be one of {ACTION_NAMES} (or 'full', 'diagonal'), a dict of "
                f"StiffnessAction fields or a StiffnessAction, got {value!r}"
            )
        structure, frame = name.split("-")
        return default.replace(structure=structure, frame=frame)
    if isinstance(value, dict):
        fields = {f.name for f in dataclasses.fields(StiffnessAction)}
        unknown = sorted(set(value) - fields)
        if unknown:
            raise ValueError(
                f"action: unknown field(s) {unknown}; StiffnessAction has {sorted(fields)}"
            )
        changes = dict(value)
        if "stiffness_range" in changes:
            changes["stiffness_range"] = tuple(changes["stiffness_range"])
        return default.replace(**changes)
    raise ValueError(
        f"action must be a StiffnessAction, a name of {ACTION_NAMES} or a dict, "
        f"got {type(value).__name__}"
    )
