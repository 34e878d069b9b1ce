"""A mesh-free Franka Emika Panda (7 DoF, no hand) with a 10 cm peg, written as MJCF.

Kinematics, inertias, joint limits, armature/damping and the ``home`` keyframe are the
published values of MuJoCo Menagerie's ``franka_emika_panda/panda_nohand.xml``
(Copyright Google DeepMind, Apache-2.0); the geometry here is our own capsules. Joints are
driven by torque motors with the Panda's limits: ±87 N·m (joints 1–4), ±12 N·m (5–7), as in
the Menagerie model's ``forcerange``.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))
HOME_QPOS = np.array([0.0, 0.0, 0.0, -1.57079, 0.0, 1.57079, -0.7853])
TORQUE_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
JOINT_RANGES = np.array(
    [
        [-2.8973, 2.8973],
        [-1.7628, 1.7628],
        [-2.8973, 2.8973],
        [-3.0718, -0.0698],
        [-2.8973, 2.8973],
        [-0.0175, 3.7525],
        [-2.8973, 2.8973],
    ]
)
PEG_LENGTH = 0.10
PEG_RADIUS = 0.01
PEG_MASS = 0.1


def _joint(i: int) -> str:
    lo, hi = JOINT_RANGES[i - 1]
    return f'<joint name="joint{i}" range="{lo} {hi}"/>'


def panda_mjcf_body() -> str:
    """The ``link0`` body tree (to be placed in a worldbody) with peg and ``tcp`` site."""
    return f"""
    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
        fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom class="link" type="cylinder" size="0.09 0.07" pos="-0.04 0 0.07"
        material="off_white"/>
      <body name="link1" pos="0 0 0.333">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
          fullinertia="0.70337 0.70661 0.0091170 -0.00013900 0.0067720 0.019169"/>
        {_joint(1)}
        <geom class="link" fromto="0 0 -0.19 0 0 0.0" size="0.06" material="white"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
            fullinertia="0.0079620 2.8110e-2 2.5995e-2 -3.925e-3 1.0254e-2 7.04e-4"/>
          {_joint(2)}
          <geom class="link" fromto="0 0 -0.06 0 0 0.06" size="0.06" material="white"/>
          <geom class="link" fromto="0 0 0 0 -0.2 0" size="0.06" material="white"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            {_joint(3)}
            <inertial mass="3.228604" pos="2.7518e-2 3.9252e-2 -6.6502e-2"
              fullinertia="3.7242e-2 3.6155e-2 1.083e-2 -4.761e-3 -1.1396e-2 -1.2805e-2"/>
            <geom class="link" fromto="0 0 -0.12 0 0 0" size="0.055" material="white"/>
            <geom class="link" fromto="0 0 0 0.0825 0 0" size="0.055" material="white"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial mass="3.587895" pos="-5.317e-2 1.04419e-1 2.7454e-2"
                fullinertia="2.5853e-2 1.9552e-2 2.8323e-2 7.796e-3 -1.332e-3 8.641e-3"/>
              {_joint(4)}
              <geom class="link" fromto="0 0 -0.06 0 0 0.06" size="0.055" material="dark_grey"/>
              <geom class="link" fromto="0 0 0 -0.0825 0.12 0" size="0.055" material="white"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial mass="1.225946" pos="-1.1953e-2 4.1065e-2 -3.8437e-2"
                  fullinertia="3.5549e-2 2.9474e-2 8.627e-3 -2.117e-3 -4.037e-3 2.29e-4"/>
                {_joint(5)}
                <geom class="link" fromto="0 0 -0.26 0 0 0" size="0.05" material="white"/>
                <geom class="link" fromto="0 0.08 -0.13 0 0.08 -0.05" size="0.035"
                  material="white"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial mass="1.666555" pos="6.0149e-2 -1.4117e-2 -1.0517e-2"
                    fullinertia="1.964e-3 4.354e-3 5.433e-3 1.09e-4 -1.158e-3 3.41e-4"/>
                  {_joint(6)}
                  <geom class="link" fromto="0 0 -0.05 0 0 0.02" size="0.05" material="off_white"/>
                  <geom class="link" fromto="0 0 0 0.088 0 0" size="0.045" material="light_blue"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial mass="7.35522e-01" pos="1.0517e-2 -4.252e-3 6.1597e-2"
                      fullinertia="1.2516e-2 1.0027e-2 4.815e-3 -4.28e-4 -1.196e-3 -7.41e-4"/>
                    {_joint(7)}
                    <geom class="link" fromto="0 0 -0.02 0 0 0.09" size="0.045"
                      material="dark_grey"/>
                    <body name="attachment" pos="0 0 0.107" quat="0.3826834 0 0 0.9238795">
                      <site name="attachment_site"/>
                      <body name="peg">
                        <inertial mass="{PEG_MASS}" pos="0 0 {PEG_LENGTH / 2}"
                          diaginertia="8.6e-5 8.6e-5 5e-6"/>
                        <geom name="peg" type="capsule" fromto="0 0 0 0 0 {PEG_LENGTH - PEG_RADIUS}"
                          size="{PEG_RADIUS}" contype="2" conaffinity="2" material="steel"
                          condim="3" friction="0.5"/>
                        <site name="tcp" pos="0 0 {PEG_LENGTH}" size="0.004" rgba="1 0 0 1"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>"""


def panda_defaults() -> str:
    """Defaults and materials used by :func:`panda_mjcf_body`."""
    return """
    <default class="panda">
      <joint armature="0.1" damping="1" axis="0 0 1"/>
      <motor ctrllimited="true"/>
      <default class="link">
        <geom type="capsule" contype="0" conaffinity="0" group="1" density="0"/>
      </default>
    </default>"""


def panda_assets() -> str:
    return """
    <material name="white" rgba="1 1 1 1"/>
    <material name="off_white" rgba="0.90 0.92 0.93 1"/>
    <material name="dark_grey" rgba="0.25 0.25 0.25 1"/>
    <material name="light_blue" rgba="0.04 0.54 0.78 1"/>
    <material name="steel" rgba="0.6 0.6 0.65 1"/>"""


def panda_actuators() -> str:
    """Torque motors with the real limits."""
    rows = []
    for i, lim in enumerate(TORQUE_LIMITS, start=1):
        rows.append(
            f'<motor class="panda" name="actuator{i}" joint="joint{i}" ctrlrange="{-lim} {lim}"/>'
        )
    return "\n    ".join(rows)
