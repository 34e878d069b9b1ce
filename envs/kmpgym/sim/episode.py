"""Executes a push-button attempt: desired path p_d(t) and stiffness K(t) → outcome."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kmpgym.errors import NotSpdError, NotSymmetricError
from kmpgym.sim.controller import CartesianImpedanceController
from kmpgym.sim.panda import HOME_QPOS, JOINT_NAMES
from kmpgym.sim.scene import BUTTON_TRAVEL, CAP_HALF_HEIGHT, TaskContext, build_model

F64 = NDArray[np.float64]

MAX_JOINT_SPEED = 20.0
"""rad/s; faster means the simulation blew up."""


@dataclass
class Traces:
    """Time series of one execution, one row per control step."""

    t: F64
    p: F64
    p_d: F64
    stiffness: F64
    force: F64
    contact_force: F64
    travel: F64
    qpos: F64
    """Full ``qpos`` of the scene per step (for rendering)."""


@dataclass
class Outcome:
    """Result of one execution.

    ``hold_time`` is the longest continuous time the travel stayed past the threshold;
    ``pressed`` is ``hold_time >= context.hold_time``. ``failure`` says why an execution was
    cut short (NaN state, unstable simulation), and is ``None`` otherwise.
    """

    pressed: bool
    max_travel: float
    hold_time: float
    peak_force: float
    failure: str | None = None
    traces: Traces | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, object]:
        return {
            "pressed": self.pressed,
            "max_travel": self.max_travel,
            "hold_time": self.hold_time,
            "peak_force": self.peak_force,
            "failure": self.failure,
        }


def solve_ik(
    model: mujoco.MjModel, target: F64, quat: F64 | None = None, iterations: int = 200
) -> F64:
    """Joint angles (7,) that put the ``tcp`` at ``target`` with the home orientation
    (damped least squares from the home posture, within the joint limits)."""
    data = mujoco.MjData(model)
    qadr = [model.joint(n).qposadr[0] for n in JOINT_NAMES]
    dofs = [model.joint(n).dofadr[0] for n in JOINT_NAMES]
    lo, hi = model.jnt_range[[model.joint(n).id for n in JOINT_NAMES]].T
    data.qpos[qadr] = HOME_QPOS
    mujoco.mj_forward(model, data)
    site = model.site("tcp").id
    if quat is None:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, data.site_xmat[site])
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    cur, neg, err_q, err_r = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(3)
    for _ in range(iterations):
        mujoco.mj_forward(model, data)
        err_p = target - data.site_xpos[site]
        mujoco.mju_mat2Quat(cur, data.site_xmat[site])
        mujoco.mju_negQuat(neg, cur)
        mujoco.mju_mulQuat(err_q, quat, neg)
        mujoco.mju_quat2Vel(err_r, err_q, 1.0)
        err = np.concatenate([err_p, err_r])
        if np.linalg.norm(err) < 1e-9:
            break
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        j = np.vstack([jacp[:, dofs], jacr[:, dofs]])
        dq = j.T @ np.linalg.solve(j @ j.T + 1e-6 * np.eye(6), err)
        dq += 0.05 * (np.eye(7) - np.linalg.pinv(j) @ j) @ (HOME_QPOS - data.qpos[qadr])
        data.qpos[qadr] = np.clip(data.qpos[qadr] + dq, lo, hi)
    return data.qpos[qadr].copy()


@lru_cache(maxsize=256)
def _ik_cached(target: tuple[float, float, float]) -> tuple[float, ...]:
    # The robot is the same in every scene: the nominal model serves all contexts.
    return tuple(solve_ik(_nominal_model(), np.array(target)))


@lru_cache(maxsize=1)
def _nominal_model() -> mujoco.MjModel:
    return build_model(TaskContext())


def contact_force_on(model: mujoco.MjModel, data: mujoco.MjData, geom_a: int, geom_b: int) -> F64:
    """Total contact force (world frame, N) that ``geom_a`` exerts on ``geom_b``."""
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        if {c.geom1, c.geom2} != {geom_a, geom_b}:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        f = c.frame.reshape(3, 3).T @ f6[:3]  # force on geom2 from geom1, world frame
        total += f if c.geom2 == geom_b else -f
    return total


def check_stiffness_profile(stiffness: F64) -> None:
    """Raises :class:`NotSpdError` (naming the step) unless every K(t) is symmetric SPD."""
    asym = np.abs(stiffness - np.swapaxes(stiffness, 1, 2)).max(axis=(1, 2))
    scale = np.maximum(1.0, np.abs(stiffness).max(axis=(1, 2)))
    bad = np.flatnonzero(asym > 1e-8 * scale)
    if bad.size:
        raise NotSymmetricError(f"stiffness at step {bad[0]} is not symmetric")
    w = np.linalg.eigvalsh(stiffness)[:, 0]
    if w.min() <= 0:
        i = int(np.argmin(w))
        err = NotSpdError(
            f"stiffness at step {i} is not positive definite (smallest eigenvalue {w[i]:.3g} N/m)"
        )
        err.index, err.min_eigenvalue = i, float(w[i])
        raise err


class PushButtonSim:
    """One compiled scene plus controller; runs executions for a fixed ``context``.

    Parameters
    ----------
    context
        The task context (button, spring, thresholds).
    controller_kwargs
        Passed to :class:`CartesianImpedanceController`.
    """

    def __init__(self, context: TaskContext, **controller_kwargs: Any) -> None:
        self.context = context
        self.model = build_model(context)
        self.data = mujoco.MjData(self.model)
        self.controller = CartesianImpedanceController(self.model, **controller_kwargs)
        self.qadr = self.controller.qadr
        self.button_q = self.model.joint("button").qposadr[0]
        self.peg = self.model.geom("peg").id
        self.cap = self.model.geom("cap").id
        self.dt = self.model.opt.timestep
        # The cap body sits half a cap below the button's top surface.
        self._cap_offset = self.model.body("button").pos.copy() - np.asarray(context.button_pos)

    def set_context(self, context: TaskContext) -> None:
        """Moves and re-springs the button in place (no recompilation)."""
        m = self.model
        x, y, _ = context.button_pos
        button = m.body("button")
        button.pos[:] = np.asarray(context.button_pos) + self._cap_offset
        pedestal = m.geom("pedestal")
        top = button.pos[2] - CAP_HALF_HEIGHT - BUTTON_TRAVEL - 0.003
        pedestal.pos[:] = [x, y, top / 2]
        pedestal.size[2] = top / 2
        joint = m.joint("button")
        m.jnt_stiffness[joint.id] = context.spring_stiffness
        m.qpos_spring[joint.qposadr[0]] = context.preload
        self.context = context

    def reset(self, start: F64) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qadr] = _ik_cached(tuple(float(v) for v in start))
        mujoco.mj_forward(self.model, self.data)
        self.controller.reset(self.data)

    def run(self, p_d: F64, stiffness: F64, record: bool = False) -> Outcome:
        """Tracks ``p_d`` ([S, 3], one row per control step) with stiffness ``stiffness``
        ([S, 3, 3]); ``record`` keeps the traces."""
        p_d = np.asarray(p_d, float)
        stiffness = np.asarray(stiffness, float)
        steps = len(p_d)
        if p_d.shape != (steps, 3) or stiffness.shape != (steps, 3, 3) or steps < 2:
            raise ValueError(
                f"p_d must be [S, 3] and stiffness [S, 3, 3] with S >= 2, "
                f"got {p_d.shape} and {stiffness.shape}"
            )
        if not np.all(np.isfinite(stiffness)) or not np.all(np.isfinite(p_d)):
            return Outcome(False, 0.0, 0.0, 0.0, failure="non-finite desired path or stiffness")
        check_stiffness_profile(stiffness)
        v_d = np.gradient(p_d, self.dt, axis=0)
        self.reset(p_d[0])
        m, d, ctrl = self.model, self.data, self.controller
        threshold = self.context.press_threshold
        travel_max = hold = hold_best = peak = 0.0
        failure = None
        if record:
            tr = {k: np.zeros((steps, 3)) for k in ("p", "force", "contact")}
            tr_travel = np.zeros(steps)
            tr_qpos = np.zeros((steps, m.nq))
        if not np.array_equal(ctrl.actuators, np.arange(len(ctrl.actuators))):
            raise ValueError("actuator1..7 must be the model's first actuators")
        ctrl_view = d.ctrl[: len(ctrl.actuators)]
        step1, step2, compute = mujoco.mj_step1, mujoco.mj_step2, ctrl.compute
        for i in range(steps):
            step1(m, d)
            ctrl_view[:] = compute(d, p_d[i], v_d[i], stiffness[i])
            step2(m, d)
            travel = -float(d.qpos[self.button_q])
            if not (math.isfinite(travel) and abs(travel) < 2 * BUTTON_TRAVEL) or (
                i % 10 == 0
                and not (
                    np.abs(d.qvel[ctrl.dofs]).max() <= MAX_JOINT_SPEED
                    and d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
                )
            ):
                failure = f"unstable simulation at t = {(i + 1) * self.dt:.3f} s"
                break
            travel_max = max(travel_max, travel)
            hold = hold + self.dt if travel > threshold else 0.0
            hold_best = max(hold_best, hold)
            if d.ncon:
                fc = contact_force_on(m, d, self.peg, self.cap)
                peak = max(peak, float(np.linalg.norm(fc)))
            else:
                fc = np.zeros(3)
            if record:
                tr["p"][i] = d.site_xpos[ctrl.site]
                tr["force"][i] = ctrl.force
                tr["contact"][i] = fc
                tr_travel[i] = travel
                tr_qpos[i] = d.qpos
        pressed = failure is None and hold_best >= self.context.hold_time - 1e-9
        traces = None
        if record:
            traces = Traces(
                t=(np.arange(steps) + 1) * self.dt,
                p=tr["p"],
                p_d=p_d,
                stiffness=stiffness,
                force=tr["force"],
                contact_force=tr["contact"],
                travel=tr_travel,
                qpos=tr_qpos,
            )
        return Outcome(pressed, float(travel_max), float(hold_best), float(peak), failure, traces)
