"""The NumPy reference runner, for cross-checks: the controller, the step loop with its press
bookkeeping and instability checks, the IK and the contact force of the native runner
(``rust/mjsim``), written in NumPy on the ``mujoco`` package. ``PushButtonSim(runner="python")``
runs it; ``tests/test_native_runner.py`` holds the two runners together (same outcomes to
~1e-13)."""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

from kmpgym._spdkmp import ExecutionState
from kmpgym.errors import (
    ConvergenceError,
    InvalidParameterError,
    NonFiniteError,
    SimulationError,
)
from kmpgym.sim.panda import HOME_QPOS, JOINT_NAMES
from kmpgym.sim.reference.controller import CartesianImpedanceController
from kmpgym.sim.scene import TaskContext, build_model

if TYPE_CHECKING:
    from kmpgym._spdkmp import PressRule
    from kmpgym.sim.episode import PushButtonSim

F64 = NDArray[np.float64]

CHECK_EVERY = 10
"""Steps between the joint-speed / bad-acceleration checks (as ``rust/mjsim/src/episode.rs``)."""
BAD_STATE_WARNINGS = (
    (mujoco.mjtWarning.mjWARN_BADQPOS, "bad qpos"),
    (mujoco.mjtWarning.mjWARN_BADQVEL, "bad qvel"),
    (mujoco.mjtWarning.mjWARN_BADCTRL, "bad ctrl"),
)
"""MuJoCo warnings that end an execution as unstable (as ``rust/mjsim/src/sim.rs``)."""


def solve_ik(
    model: mujoco.MjModel, target: F64, quat: F64 | None = None, iterations: int = 200
) -> F64:
    """Joint angles (7,) that put the ``tcp`` at ``target`` with the home orientation
    (damped least squares from the home posture, within the joint limits). A state that
    leaves the finite numbers is a :class:`ConvergenceError`, as in the native IK."""
    target = np.asarray(target, float)
    if not np.all(np.isfinite(target)):
        raise NonFiniteError(f"IK target {target} contains a non-finite value")
    if quat is not None:
        quat = np.asarray(quat, float)
        if not (np.all(np.isfinite(quat)) and np.linalg.norm(quat) > 1e-9):
            raise InvalidParameterError(f"quat must be a finite, non-zero quaternion, got {quat}")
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
    for it in range(iterations):
        mujoco.mj_forward(model, data)
        err_p = target - data.site_xpos[site]
        mujoco.mju_mat2Quat(cur, data.site_xmat[site])
        mujoco.mju_negQuat(neg, cur)
        mujoco.mju_mulQuat(err_q, quat, neg)
        mujoco.mju_quat2Vel(err_r, err_q, 1.0)
        err = np.concatenate([err_p, err_r])
        norm = np.linalg.norm(err)
        if not math.isfinite(norm):
            raise _ik_diverged(it, "the pose error")
        if norm < 1e-9:
            break
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        j = np.vstack([jacp[:, dofs], jacr[:, dofs]])
        dq = j.T @ np.linalg.solve(j @ j.T + 1e-6 * np.eye(6), err)
        dq += 0.05 * (np.eye(7) - np.linalg.pinv(j) @ j) @ (HOME_QPOS - data.qpos[qadr])
        data.qpos[qadr] = np.clip(data.qpos[qadr] + dq, lo, hi)
        if not np.all(np.isfinite(data.qpos[qadr])):
            raise _ik_diverged(it, "the joint angles")
    return data.qpos[qadr].copy()


def _ik_diverged(iteration: int, what: str) -> ConvergenceError:
    err = ConvergenceError(
        f"inverse kinematics failed: {what} became non-finite at iteration {iteration}; is "
        "the target within reach (metres, near the robot)?"
    )
    err.what = "inverse kinematics"
    return err


@lru_cache(maxsize=256)
def ik_from_home(target: tuple[float, float, float]) -> tuple[float, ...]:
    """:func:`solve_ik` of the nominal scene, cached (the robot is the same in every scene)."""
    return tuple(solve_ik(_nominal_model(), np.array(target)))


@lru_cache(maxsize=1)
def _nominal_model() -> mujoco.MjModel:
    return build_model(TaskContext())


def contact_force_on(model: mujoco.MjModel, data: mujoco.MjData, geom_a: int, body_b: int) -> F64:
    """Total contact force (world frame, N) that ``geom_a`` exerts on the geoms of body
    ``body_b`` (the cap and, on guided buttons, its guide)."""
    total = np.zeros(3)
    f6 = np.zeros(6)
    bodies = model.geom_bodyid
    for i in range(data.ncon):
        c = data.contact[i]
        on1, on2 = bodies[c.geom1] == body_b, bodies[c.geom2] == body_b
        if not ((c.geom1 == geom_a and on2) or (on1 and c.geom2 == geom_a)):
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        f = c.frame.reshape(3, 3).T @ f6[:3]  # force on geom2 from geom1, world frame
        total += f if on2 else -f
    return total


class PythonExecution:
    """The NumPy reference of one execution, run in segments (see
    :class:`kmpgym.sim.episode.Execution`), with the same press ``rule`` as the native one."""

    def __init__(
        self,
        sim: PushButtonSim,
        controller: CartesianImpedanceController,
        rule: PressRule,
        record: bool,
    ) -> None:
        self.sim = sim
        self.controller = controller
        self.rule = rule
        self.record = record
        self.step = 0
        self.travel_max = self.hold = self.hold_best = self.peak = 0.0
        self.failure: str | None = None
        self._rows: dict[str, list[F64]] = {
            "p": [],
            "force": [],
            "contact": [],
            "qpos": [],
            "torque": [],
        }
        self._travel: list[float] = []
        ctrl = controller
        if not np.array_equal(ctrl.actuators, np.arange(len(ctrl.actuators))):
            raise ValueError("actuator1..7 must be the model's first actuators")

    def run(self, p_d: F64, v_d: F64, stiffness: F64) -> int:
        for name, a in (("p_d", p_d), ("v_d", v_d), ("stiffness", stiffness)):
            rows = ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)
            if rows.any():  # as the native runner's check, before any step
                step = int(np.flatnonzero(rows)[0])
                err = NonFiniteError(f"{name} contains a non-finite value at step {step}")
                err.what, err.index = name, step
                raise err
        if self.failure is not None:
            return 0
        try:
            return self._steps(p_d, v_d, stiffness)
        except mujoco.FatalError as e:  # the native runner's SimulationError, same wording
            self.failure = f"MuJoCo error: {e}"
            raise SimulationError(
                f"{self.failure}; reset the simulation (mj_resetData) before using it again"
            ) from e

    def _steps(self, p_d: F64, v_d: F64, stiffness: F64) -> int:
        sim, m, d, ctrl = self.sim, self.sim.model, self.sim.data, self.controller
        rule = self.rule
        threshold = rule.threshold
        ctrl_view = d.ctrl[: len(ctrl.actuators)]
        step1, step2, compute = mujoco.mj_step1, mujoco.mj_step2, ctrl.compute
        done = 0
        for k in range(len(p_d)):
            i = self.step
            step1(m, d)
            tau = compute(d, p_d[k], v_d[k], stiffness[k])
            if not np.all(np.isfinite(tau)):
                self.failure = (
                    f"non-finite control torque at t = {(i + 1) * sim.dt:.3f} s (the desired "
                    "path or stiffness is beyond double precision)"
                )
                break
            ctrl_view[:] = tau
            step2(m, d)
            self.step += 1
            done += 1
            travel = -float(d.qpos[sim.button_q])
            warning = None
            if i % CHECK_EVERY == 0:
                warning = next(
                    (name for kind, name in BAD_STATE_WARNINGS if d.warning[kind].number), None
                )
            if not (math.isfinite(travel) and abs(travel) < rule.travel_limit) or (
                i % CHECK_EVERY == 0
                and not (
                    np.abs(d.qvel[ctrl.dofs]).max() <= rule.max_joint_speed
                    and d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
                    and warning is None
                )
            ):
                self.failure = f"unstable simulation at t = {(i + 1) * sim.dt:.3f} s"
                if warning is not None:
                    self.failure += f" (MuJoCo: {warning})"
                break
            self.travel_max = max(self.travel_max, travel)
            self.hold = self.hold + sim.dt if travel > threshold else 0.0
            self.hold_best = max(self.hold_best, self.hold)
            if d.ncon:
                fc = contact_force_on(m, d, sim.peg, sim.cap_body)
                self.peak = max(self.peak, float(np.linalg.norm(fc)))
            else:
                fc = np.zeros(3)
            if self.record:
                self._rows["p"].append(d.site_xpos[ctrl.site].copy())
                self._rows["force"].append(ctrl.force.copy())
                self._rows["contact"].append(fc)
                self._rows["qpos"].append(d.qpos.copy())
                self._rows["torque"].append(ctrl_view.copy())
                self._travel.append(travel)
        return done

    def state(self) -> ExecutionState:
        """As ``NativeEpisode.state``: the state so far, by name."""
        pressed = self.failure is None and self.hold_best >= self.rule.hold_time - 1e-9
        return ExecutionState(
            pressed, self.travel_max, self.hold_best, self.peak, self.failure, self.step
        )

    def traces(self, since: int = 0) -> dict[str, F64] | None:
        """As ``NativeEpisode.traces``: the recorded rows from step ``since`` on."""
        if not self.record:
            return None
        nq = self.sim.model.nq
        rows = self._rows

        def stack(v: list[F64], width: int) -> F64:
            v = v[since:]
            return np.array(v).reshape(-1, width) if v else np.zeros((0, width))

        return {
            "p": stack(rows["p"], 3),
            "force": stack(rows["force"], 3),
            "contact_force": stack(rows["contact"], 3),
            "travel": np.asarray(self._travel[since:], float),
            "qpos": stack(rows["qpos"], nq),
            "torque": stack(rows["torque"], 7),
        }
