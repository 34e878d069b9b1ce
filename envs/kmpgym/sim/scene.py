"""The push-button scene: our Panda, a spring-loaded button on a pedestal, a task context."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from kmpgym.errors import InvalidContextError
from kmpgym.sim.panda import panda_actuators, panda_assets, panda_defaults, panda_mjcf_body

BUTTON_TRAVEL = 0.012
"""Stroke of the cap in metres (joint range [-12 mm, 0])."""
CAP_RADIUS = 0.02
CAP_HALF_HEIGHT = 0.01
TIMESTEP = 0.002
PEDESTAL_GAP = 0.003
"""Gap (m) between the fully pressed cap and the pedestal: no cap–housing contact."""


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

    @property
    def required_force(self) -> float:
        """Force (N) that holds the cap at the press threshold."""
        return self.spring_stiffness * (self.preload + self.press_threshold)

    def replace(self, **changes: object) -> TaskContext:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


def scene_xml(context: TaskContext) -> str:
    """MJCF of the whole scene for ``context``."""
    x, y, z_top = context.button_pos
    cap_z = z_top - CAP_HALF_HEIGHT
    pedestal_top = cap_z - CAP_HALF_HEIGHT - BUTTON_TRAVEL - PEDESTAL_GAP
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
  </asset>
  <worldbody>
    <light name="top" pos="0.3 -0.5 1.8" dir="0 0.3 -1" directional="true"/>
    <geom name="floor" type="plane" size="1.5 1.5 0.05" material="floor"
      contype="0" conaffinity="0"/>
    <camera name="side" pos="0.45 -1.25 0.62" xyaxes="1 0 0 0 0.4 1"/>
    {panda_mjcf_body()}
    <geom name="pedestal" type="box" pos="{x} {y} {pedestal_top / 2}"
      size="0.04 0.04 {pedestal_top / 2}" material="pedestal" contype="0" conaffinity="0"/>
    <body name="button" pos="{x} {y} {cap_z}">
      <joint name="button" type="slide" axis="0 0 1" range="{-BUTTON_TRAVEL} 0"
        stiffness="{context.spring_stiffness}" springref="{context.preload}" damping="2"
        solreflimit="0.005 1" armature="0"/>
      <geom name="cap" type="cylinder" size="{CAP_RADIUS} {CAP_HALF_HEIGHT}" mass="0.05"
        material="button" contype="2" conaffinity="2" condim="3" friction="0.5"/>
    </body>
  </worldbody>
  <actuator>
    {panda_actuators()}
  </actuator>
</mujoco>
"""


def build_model(context: TaskContext | None = None) -> mujoco.MjModel:
    """Compiles the scene for ``context`` (the nominal one by default)."""
    return mujoco.MjModel.from_xml_string(scene_xml(context or TaskContext()))
