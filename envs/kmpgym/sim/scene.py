"""The push-button scene: our Panda, a spring-loaded button on a pedestal, a task context.

The button's axis is vertical by default; a tilted context (``TaskContext.axis``) turns the
button and its slide joint, and a :class:`ConeGuide` gives the cap a chamfered recess (a ring
of capsules, our own primitives) that centres a tip arriving off-centre when the arm lets it
slide sideways."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from kmpgym.errors import InvalidContextError
from kmpgym.sim.panda import panda_actuators, panda_assets, panda_defaults, panda_mjcf_body

BUTTON_TRAVEL = 0.012
"""Stroke of the cap in metres (joint range [-12 mm, 0])."""
CAP_RADIUS = 0.02
CAP_HALF_HEIGHT = 0.01
TIMESTEP = 0.002
PEDESTAL_GAP = 0.003
"""Gap (m) between the fully pressed cap and the pedestal: no cap–housing contact."""
MAX_TILT_DEG = 60.0
"""Steepest button axis a context may have (deg from vertical): beyond it the peg's side, not
its tip, would meet the cap."""


@dataclass(frozen=True)
class ConeGuide:
    """A chamfered recess in the cap: ``segments`` capsules of radius ``rod_radius`` on a
    cone, from ``floor_radius`` at the cap's pressing surface (``TaskContext.button_pos``, the
    seat of the tip) to ``top_radius`` ``depth`` above it, on a cap of radius ``cap_radius``
    (all in m). Its wall's slope from the axis is atan((top − floor) / depth); ``friction`` is
    the guide's sliding friction (MuJoCo combines the peg's 0.5 and it by maximum).

    The defaults make a 45° chamfer whose seat is narrower than the peg's 10 mm tip: a tip
    that meets the wall off-centre slides to the axis if the arm is compliant across it, and
    is held against the wall (a side load on the cap) if it is stiff across it."""

    cap_radius: float = 0.03
    top_radius: float = 0.026
    floor_radius: float = 0.004
    depth: float = 0.022
    friction: float = 0.5
    segments: int = 24
    rod_radius: float = 0.002

    def __post_init__(self) -> None:
        for name in ("cap_radius", "top_radius", "floor_radius", "depth", "rod_radius"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r} m")
        if not self.cap_radius <= 0.08:
            raise ValueError(f"cap_radius must be at most 0.08 m, got {self.cap_radius!r} m")
        if not self.top_radius + self.rod_radius <= self.cap_radius:
            raise ValueError(
                f"top_radius + rod_radius = {self.top_radius + self.rod_radius:g} m: the guide "
                f"is wider than the cap (cap_radius = {self.cap_radius:g} m)"
            )
        if not self.floor_radius < self.top_radius:
            raise ValueError(
                f"floor_radius ({self.floor_radius:g} m) must be below top_radius "
                f"({self.top_radius:g} m): the guide narrows towards the seat"
            )
        if not 0.0 < self.depth <= 0.05:
            raise ValueError(f"depth must be in (0, 0.05] m, got {self.depth!r}")
        if not (np.isfinite(self.friction) and 0.0 <= self.friction <= 2.0):
            raise ValueError(f"friction must be in [0, 2], got {self.friction!r}")
        if not (isinstance(self.segments, (int, np.integer)) and 6 <= self.segments <= 64):
            raise ValueError(f"segments must be an integer in [6, 64], got {self.segments!r}")

    def geoms_xml(self) -> str:
        """The guide's capsules in the button body's frame (z along the axis, the seat at
        z = ``CAP_HALF_HEIGHT``)."""
        rc, z0 = self.rod_radius, CAP_HALF_HEIGHT + self.rod_radius
        rows = []
        for i in range(self.segments):
            phi = 2.0 * np.pi * i / self.segments
            c, s = np.cos(phi), np.sin(phi)
            a = (self.floor_radius + rc) * np.array([c, s])
            b = (self.top_radius + rc) * np.array([c, s])
            rows.append(
                f'<geom name="guide{i}" type="capsule" size="{rc}" fromto="{a[0]:.6f} '
                f'{a[1]:.6f} {z0:.6f} {b[0]:.6f} {b[1]:.6f} {z0 + self.depth:.6f}" '
                f'mass="0.001" material="guide" contype="2" conaffinity="2" condim="3" '
                f'friction="{self.friction}"/>'
            )
        return "\n      ".join(rows)


def rotation_from_z(axis: tuple[float, float, float] | NDArray[np.float64]) -> NDArray[np.float64]:
    """The shortest rotation taking +z onto the unit vector ``axis`` (Rodrigues), 3×3 (the
    path's turn onto a button axis; :func:`axis_quat` is the same rotation for the body)."""
    n = np.asarray(axis, float)
    c = float(n[2])
    if c > 1.0 - 1e-12:
        return np.eye(3)
    v = np.cross([0.0, 0.0, 1.0], n)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.asarray(np.eye(3) + vx + vx @ vx / (1.0 + c))


def axis_quat(axis: tuple[float, float, float] | NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`rotation_from_z` as a unit quaternion (w, x, y, z), for MJCF and ``body_quat``:
    the half-angle form (1 + n_z, −n_y, n_x, 0) normalised, exact (1, 0, 0, 0) for +z."""
    n = np.asarray(axis, float)
    n = n / np.linalg.norm(n)
    w = 1.0 + n[2]
    if w < 1e-12:  # upside down: half a turn about x
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([w, -n[1], n[0], 0.0])
    return np.asarray(q / np.linalg.norm(q))


MIN_PEDESTAL = 0.01
"""m: the shortest pedestal under a button (a cap that would sink into the floor is refused)."""


def button_placement(
    context: TaskContext, guide: ConeGuide | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Where the button body goes for ``context``: its position (half a cap below the seat
    along the axis), its orientation quaternion, and the height of the pedestal's top (clear
    of the fully pressed, possibly tilted cap)."""
    axis = np.asarray(context.axis)
    pos = np.asarray(context.button_pos) - CAP_HALF_HEIGHT * axis
    radius = CAP_RADIUS if guide is None else guide.cap_radius
    sin_tilt = float(np.sqrt(max(0.0, 1.0 - axis[2] ** 2)))
    bottom = pos[2] - (CAP_HALF_HEIGHT + BUTTON_TRAVEL + PEDESTAL_GAP) * axis[2]
    top = float(bottom - radius * sin_tilt)
    if top < MIN_PEDESTAL:
        raise InvalidContextError(
            f"the pressed cap reaches {top * 1000:.0f} mm above the floor (a cap of radius "
            f"{radius * 1000:.0f} mm tilted {np.degrees(np.arcsin(sin_tilt)):.0f} deg at "
            f"z = {context.button_pos[2]:g} m): it needs a pedestal of at least "
            f"{MIN_PEDESTAL * 1000:.0f} mm; raise the button, shrink the cap or tilt it less"
        )
    return pos, axis_quat(axis), top


@dataclass(frozen=True)
class TaskContext:
    """Where the button is and how hard it is to press.

    ``button_pos`` is the top centre of the cap in the robot base frame (m). The spring has
    ``spring_stiffness`` (N/m) and a ``preload`` compression (m) at rest, so pressing to the
    ``press_threshold`` (m) needs ``required_force`` = k (preload + threshold) N; the press
    counts when the travel stays past the threshold for ``hold_time`` seconds.
    """

    button_pos: tuple[float, float, float] = (0.50, 0.0, 0.20)
    spring_stiffness: float = 1000.0
    preload: float = 0.004
    press_threshold: float = 0.008
    hold_time: float = 0.2
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Unit vector out of the cap along the button's stroke (normalised on construction);
    at most ``MAX_TILT_DEG`` from vertical."""

    def __post_init__(self) -> None:
        pos = np.asarray(self.button_pos, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise InvalidContextError(
                f"button_pos must be 3 finite numbers, got {self.button_pos!r}"
            )
        bounds = {"x": (0.30, 0.70), "y": (-0.25, 0.25), "z": (0.05, 0.35)}
        for value, (name, (lo, hi)) in zip(pos, bounds.items(), strict=True):
            if not lo <= value <= hi:
                raise InvalidContextError(
                    f"button_pos {name} = {value:.3f} m is outside the reachable [{lo}, {hi}] m"
                )
        checks = [
            ("spring_stiffness", self.spring_stiffness, 1.0, 20000.0, "N/m"),
            ("preload", self.preload, 0.0, 0.02, "m"),
            ("press_threshold", self.press_threshold, 1e-4, BUTTON_TRAVEL - 1e-3, "m"),
            ("hold_time", self.hold_time, 0.0, 2.0, "s"),
        ]
        for name, value, lo, hi, unit in checks:
            if not (np.isfinite(value) and lo <= value <= hi):
                raise InvalidContextError(
                    f"{name} = {value!r} {unit} is outside [{lo}, {hi}] {unit}"
                )
        object.__setattr__(self, "button_pos", tuple(float(v) for v in pos))
        axis = np.asarray(self.axis, dtype=float)
        norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else float("nan")
        if not (np.isfinite(norm) and norm > 1e-9):
            raise InvalidContextError(
                f"axis must be 3 finite numbers, not all 0, got {self.axis!r}"
            )
        axis = axis / norm
        if not axis[2] >= np.cos(np.radians(MAX_TILT_DEG)) - 1e-12:
            tilt = np.degrees(np.arccos(np.clip(axis[2], -1.0, 1.0)))
            raise InvalidContextError(
                f"axis is tilted {tilt:.1f} deg from vertical; at most {MAX_TILT_DEG} deg"
            )
        object.__setattr__(self, "axis", tuple(float(v) for v in axis))

    @property
    def tilt_deg(self) -> float:
        """Angle (deg) between the button's axis and the vertical."""
        return float(np.degrees(np.arccos(np.clip(self.axis[2], -1.0, 1.0))))

    @property
    def required_force(self) -> float:
        """Force (N) that holds the cap at the press threshold."""
        return self.spring_stiffness * (self.preload + self.press_threshold)

    def replace(self, **changes: object) -> TaskContext:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


NOMINAL_BUTTON_POS = np.asarray(TaskContext().button_pos)
"""The nominal button position (m, base frame): perceived offsets are observed from it."""
NOMINAL_BUTTON_POS.flags.writeable = False


def scene_xml(context: TaskContext, guide: ConeGuide | None = None) -> str:
    """MJCF of the whole scene for ``context`` (the cap with ``guide``'s recess if given)."""
    pos, quat, pedestal_top = button_placement(context, guide)
    x, y, _ = pos
    cap_radius = CAP_RADIUS if guide is None else guide.cap_radius
    guide_geoms = "" if guide is None else guide.geoms_xml()
    return f"""
<mujoco model="kmpgym push-button">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
  </visual>
  <default>{panda_defaults()}
  </default>
  <asset>{panda_assets()}
    <material name="floor" rgba="0.85 0.85 0.82 1"/>
    <material name="button" rgba="0.85 0.1 0.1 1"/>
    <material name="pedestal" rgba="0.3 0.3 0.35 1"/>
    <material name="guide" rgba="0.75 0.75 0.78 1"/>
  </asset>
  <worldbody>
    <light name="top" pos="0.3 -0.5 1.8" dir="0 0.3 -1" directional="true"/>
    <geom name="floor" type="plane" size="1.5 1.5 0.05" material="floor"
      contype="0" conaffinity="0"/>
    <camera name="side" pos="0.45 -1.25 0.62" xyaxes="1 0 0 0 0.4 1"/>
    {panda_mjcf_body()}
    <geom name="pedestal" type="box" pos="{x} {y} {pedestal_top / 2}"
      size="0.04 0.04 {pedestal_top / 2}" material="pedestal" contype="0" conaffinity="0"/>
    <body name="button" pos="{pos[0]} {pos[1]} {pos[2]}"
      quat="{quat[0]} {quat[1]} {quat[2]} {quat[3]}">
      <joint name="button" type="slide" axis="0 0 1" range="{-BUTTON_TRAVEL} 0"
        stiffness="{context.spring_stiffness}" springref="{context.preload}" damping="2"
        solreflimit="0.005 1" armature="0"/>
      <geom name="cap" type="cylinder" size="{cap_radius} {CAP_HALF_HEIGHT}" mass="0.05"
        material="button" contype="2" conaffinity="2" condim="3" friction="0.5"/>
      {guide_geoms}
    </body>
  </worldbody>
  <actuator>
    {panda_actuators()}
  </actuator>
</mujoco>
"""


def build_model(
    context: TaskContext | None = None, guide: ConeGuide | None = None
) -> mujoco.MjModel:
    """Compiles the scene for ``context`` (the nominal one by default)."""
    return mujoco.MjModel.from_xml_string(scene_xml(context or TaskContext(), guide))
