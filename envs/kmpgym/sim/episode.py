"""Executes a push-button attempt: desired path p_d(t) and stiffness K(t) → outcome."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kmpgym._spdkmp import NativeEpisode, run_native_batch, solve_ik_native
from kmpgym.errors import (
    ConvergenceError,
    InvalidParameterError,
    NonFiniteError,
    SimulationError,
)
from kmpgym.sim.controller import CartesianImpedanceController
from kmpgym.sim.panda import HOME_QPOS, JOINT_NAMES
from kmpgym.sim.scene import (
    BUTTON_TRAVEL,
    CAP_HALF_HEIGHT,
    PEDESTAL_GAP,
    TaskContext,
    build_model,
)

F64 = NDArray[np.float64]

MAX_JOINT_SPEED = 20.0
"""rad/s; faster means the simulation blew up."""
TRAVEL_LIMIT = 2 * BUTTON_TRAVEL
"""|travel| (m) beyond which the button state is not physical."""
CHECK_EVERY = 10
"""Steps between the joint-speed / bad-acceleration checks."""
BAD_STATE_WARNINGS = (
    (mujoco.mjtWarning.mjWARN_BADQPOS, "bad qpos"),
    (mujoco.mjtWarning.mjWARN_BADQVEL, "bad qvel"),
    (mujoco.mjtWarning.mjWARN_BADCTRL, "bad ctrl"),
)
"""MuJoCo warnings that end an execution as unstable (as ``rust/mjsim``'s ``sim.rs``)."""
RUNNERS = ("native", "python")
HOME_TUPLE = tuple(float(v) for v in HOME_QPOS)
"""``"native"``: the Rust step loop (default); ``"python"``: the NumPy reference."""


@lru_cache(maxsize=1)
def mujoco_library() -> str:
    """Path of the ``libmujoco.so.<version>`` that the ``mujoco`` package ships and uses."""
    from pathlib import Path

    from kmpgym.errors import MujocoLibraryError

    folder = Path(mujoco.__file__).parent
    found = sorted(folder.glob(f"libmujoco.so.{mujoco.__version__}")) or sorted(
        folder.glob("libmujoco.so*")
    )
    if not found:
        raise MujocoLibraryError(
            f"no libmujoco.so* next to {mujoco.__file__}; reinstall the wheel (mujoco==4.0.1)"
        )
    return str(found[0])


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
    torque: F64
    """Joint torques sent to actuator1..7 per step (N·m)."""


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
    """Raises :class:`NotSpdError` / :class:`NotSymmetricError` (``index`` = the step) unless
    every K(t) is symmetric positive definite: the core's ``spd.check_spd``, one rule for
    the whole library."""
    from kmpgym import spd

    spd.check_spd(stiffness)


class _PythonExecution:
    """The NumPy reference of one execution, run in segments (see :class:`Execution`)."""

    def __init__(self, sim: PushButtonSim, record: bool) -> None:
        self.sim = sim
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
        ctrl = sim.controller
        if not np.array_equal(ctrl.actuators, np.arange(len(ctrl.actuators))):
            raise ValueError("actuator1..7 must be the model's first actuators")

    def run(self, p_d: F64, v_d: F64, stiffness: F64) -> int:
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
        sim, m, d, ctrl = self.sim, self.sim.model, self.sim.data, self.sim.controller
        threshold = sim.context.press_threshold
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
            if not (math.isfinite(travel) and abs(travel) < TRAVEL_LIMIT) or (
                i % CHECK_EVERY == 0
                and not (
                    np.abs(d.qvel[ctrl.dofs]).max() <= MAX_JOINT_SPEED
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
                fc = contact_force_on(m, d, sim.peg, sim.cap)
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

    def outcome(self) -> tuple[bool, float, float, float, str | None, int]:
        """As ``NativeEpisode.outcome``: (pressed, max_travel, hold_time, peak, failure, steps)."""
        pressed = self.failure is None and self.hold_best >= self.sim.context.hold_time - 1e-9
        return pressed, self.travel_max, self.hold_best, self.peak, self.failure, self.step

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


class Execution:
    """One execution in progress, run segment by segment from the current state.

    ``run`` executes the next control steps of the desired path and stiffness (one row per
    step; a closed-loop caller may change the profile between segments); ``outcome`` is the
    result so far. Both runners give the same numbers (``tests/test_native_runner.py``).
    """

    def __init__(self, sim: PushButtonSim, record: bool) -> None:
        self.sim = sim
        self._p_d: list[F64] = []
        self._stiffness: list[F64] = []
        self._record = record
        if sim.runner == "native":
            c = sim.controller
            self._impl: NativeEpisode | _PythonExecution = NativeEpisode(
                sim.model,
                sim.data,
                mujoco_library(),
                press_threshold=sim.context.press_threshold,
                hold_time=sim.context.hold_time,
                travel_limit=TRAVEL_LIMIT,
                max_joint_speed=MAX_JOINT_SPEED,
                damping_ratio=c.damping_ratio,
                rotational_stiffness=c.rot_k,
                posture_stiffness=c.null_k,
                inertia_every=c.inertia_every,
                posture=tuple(float(v) for v in c.posture),
                record=record,
            )
        else:
            self._impl = _PythonExecution(sim, record)

    @property
    def native(self) -> NativeEpisode | None:
        return self._impl if isinstance(self._impl, NativeEpisode) else None

    @property
    def steps_done(self) -> int:
        return self._impl.outcome()[5]

    def prepare(
        self, p_d: F64, v_d: F64, stiffness: F64, spd_checked: bool = False
    ) -> tuple[F64, F64, F64]:
        """Checks a segment (shapes: ``ValueError``; NaN/inf: :class:`NonFiniteError`; every
        K(t) SPD: :class:`NotSpdError`, as :meth:`PushButtonSim.run`, unless ``spd_checked``)
        and remembers it for the traces; returns the arrays."""
        p_d, v_d, stiffness = _segment_arrays(p_d, v_d, stiffness)
        for name, a in (("p_d", p_d), ("v_d", v_d), ("stiffness", stiffness)):
            if not np.all(np.isfinite(a)):
                bad = int(np.flatnonzero(~np.isfinite(a.reshape(len(a), -1)).all(axis=1))[0])
                err = NonFiniteError(f"{name} contains a non-finite value at step {bad}")
                err.what, err.index = name, bad
                raise err
        if not spd_checked and len(stiffness):
            check_stiffness_profile(stiffness)
        if self._record:
            self._p_d.append(p_d)
            self._stiffness.append(stiffness)
        return p_d, v_d, stiffness

    def run(self, p_d: F64, v_d: F64, stiffness: F64, spd_checked: bool = False) -> int:
        """Executes ``len(p_d)`` control steps (fewer if the simulation becomes unstable).
        Inputs are checked first (:meth:`prepare`); ``spd_checked`` skips the SPD check of a
        profile that is SPD by construction (saturated by the core)."""
        return self._impl.run(*self.prepare(p_d, v_d, stiffness, spd_checked))

    def recorded_since(self, step: int) -> dict[str, F64]:
        """The recorded rows (``p``, ``contact_force``, ...) from control step ``step`` on: what
        a closed-loop caller's sensors saw during the last segment (``record`` must be set)."""
        if not self._record:
            raise ValueError("recorded_since needs an execution begun with record=True")
        tr = self._impl.traces(max(step, 0))
        assert tr is not None
        return tr

    def summary(self) -> Outcome:
        """The outcome so far without its traces: what a closed-loop caller reads after every
        segment (no copy of the recorded rows)."""
        pressed, travel, hold, peak, failure, _ = self._impl.outcome()
        return Outcome(pressed, travel, hold, peak, failure=failure)

    def outcome(self) -> Outcome:
        """The outcome so far (with the traces when recording)."""
        pressed, travel, hold, peak, failure, _ = self._impl.outcome()
        traces = None
        if self._record:
            tr = self._impl.traces()
            assert tr is not None
            p_d = np.concatenate(self._p_d) if self._p_d else np.zeros((0, 3))
            k = np.concatenate(self._stiffness) if self._stiffness else np.zeros((0, 3, 3))
            n = len(p_d)

            def pad(a: F64) -> F64:  # rows after a failure stay zero, as before
                out = np.zeros((n, *a.shape[1:]))
                out[: len(a)] = a
                return out

            traces = Traces(
                t=(np.arange(n) + 1) * self.sim.dt,
                p=pad(tr["p"]),
                p_d=p_d,
                stiffness=k,
                force=pad(tr["force"]),
                contact_force=pad(tr["contact_force"]),
                travel=pad(tr["travel"]),
                qpos=pad(tr["qpos"]),
                torque=pad(tr["torque"]),
            )
        return Outcome(bool(pressed), float(travel), float(hold), float(peak), failure, traces)


def _segment_arrays(p_d: F64, v_d: F64, stiffness: F64) -> tuple[F64, F64, F64]:
    p_d = np.ascontiguousarray(p_d, dtype=float)
    v_d = np.ascontiguousarray(v_d, dtype=float)
    stiffness = np.ascontiguousarray(stiffness, dtype=float)
    steps = len(p_d)
    if p_d.shape != (steps, 3) or v_d.shape != (steps, 3) or stiffness.shape != (steps, 3, 3):
        raise ValueError(
            f"p_d and v_d must be [S, 3] and stiffness [S, 3, 3], "
            f"got {p_d.shape}, {v_d.shape} and {stiffness.shape}"
        )
    return p_d, v_d, stiffness


def desired_velocity(p_d: F64, dt: float) -> F64:
    """v_d(t) of a sampled path (central differences)."""
    return np.gradient(p_d, dt, axis=0)


class PushButtonSim:
    """One compiled scene plus controller; runs executions for a fixed ``context``.

    Parameters
    ----------
    context
        The task context (button, spring, thresholds).
    runner
        ``"native"`` (default): the step loop and controller in Rust on the wheel's own
        libmujoco, no Python per step; ``"python"``: the NumPy reference implementation
        (:class:`CartesianImpedanceController`), for debugging and cross-checks.
    controller_kwargs
        Passed to :class:`CartesianImpedanceController` (both runners use its gains).
    """

    def __init__(
        self, context: TaskContext, runner: str = "native", **controller_kwargs: Any
    ) -> None:
        if runner not in RUNNERS:
            raise InvalidParameterError(f"runner must be one of {RUNNERS}, got {runner!r}")
        self.runner = runner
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
        top = button.pos[2] - CAP_HALF_HEIGHT - BUTTON_TRAVEL - PEDESTAL_GAP
        pedestal.pos[:] = [x, y, top / 2]
        pedestal.size[2] = top / 2
        joint = m.joint("button")
        m.jnt_stiffness[joint.id] = context.spring_stiffness
        m.qpos_spring[joint.qposadr[0]] = context.preload
        self.context = context

    def reset(self, start: F64) -> None:
        """The robot at rest with the tcp at ``start`` (IK from the home posture: native for
        the native runner, the NumPy reference for the Python one)."""
        mujoco.mj_resetData(self.model, self.data)
        q: tuple[float, ...]
        if self.runner == "native":
            # Solved on this data (then reset again): the robot is the same in every scene.
            q = solve_ik_native(
                self.model, self.data, mujoco_library(), tuple(map(float, start)), HOME_TUPLE
            )
            mujoco.mj_resetData(self.model, self.data)
        else:
            q = _ik_cached(tuple(float(v) for v in start))
        self.data.qpos[self.qadr] = q
        mujoco.mj_forward(self.model, self.data)
        self.controller.reset(self.data)

    def begin(self, start: F64, record: bool = False) -> Execution:
        """Resets the robot at rest at ``start`` and returns an :class:`Execution` to run in
        segments from there."""
        self.reset(start)
        return Execution(self, record)

    def run(
        self, p_d: F64, stiffness: F64, record: bool = False, spd_checked: bool = False
    ) -> Outcome:
        """Tracks ``p_d`` ([S, 3], one row per control step) with stiffness ``stiffness``
        ([S, 3, 3]); ``record`` keeps the traces. ``spd_checked`` skips the SPD check of a
        profile that is SPD by construction (saturated by the core)."""
        p_d, stiffness, failed = self.check_inputs(p_d, stiffness, spd_checked)
        if failed is not None:
            return failed
        execution = self.begin(p_d[0], record)
        execution.run(p_d, desired_velocity(p_d, self.dt), stiffness, spd_checked=True)
        return execution.outcome()

    @staticmethod
    def check_inputs(
        p_d: F64, stiffness: F64, spd_checked: bool = False
    ) -> tuple[F64, F64, Outcome | None]:
        """Shapes (a ``ValueError`` if wrong), finiteness (a failed :class:`Outcome`) and
        the SPD check of a whole profile."""
        p_d = np.asarray(p_d, float)
        stiffness = np.asarray(stiffness, float)
        steps = len(p_d)
        if p_d.shape != (steps, 3) or stiffness.shape != (steps, 3, 3) or steps < 2:
            raise ValueError(
                f"p_d must be [S, 3] and stiffness [S, 3, 3] with S >= 2, "
                f"got {p_d.shape} and {stiffness.shape}"
            )
        if not np.all(np.isfinite(stiffness)) or not np.all(np.isfinite(p_d)):
            failed = Outcome(False, 0.0, 0.0, 0.0, failure="non-finite desired path or stiffness")
            return p_d, stiffness, failed
        if not spd_checked:
            check_stiffness_profile(stiffness)
        return p_d, stiffness, None


def run_batch(
    sims: list[PushButtonSim],
    paths: list[F64],
    profiles: list[F64],
    record: bool = False,
    threads: int | None = None,
    spd_checked: bool = False,
) -> list[Outcome]:
    """Runs one whole execution per simulation; native simulations run in parallel threads
    with the GIL released (``threads``: default, the CPU count), Python ones one by one."""
    outcomes: list[Outcome | None] = [None] * len(sims)
    native: list[tuple[int, Execution, F64, F64, F64]] = []
    for i, (sim, p_d, k) in enumerate(zip(sims, paths, profiles, strict=True)):
        p_d, k, failed = sim.check_inputs(p_d, k, spd_checked)
        if failed is not None:
            outcomes[i] = failed
            continue
        if sim.runner != "native":
            outcomes[i] = sim.run(p_d, k, record=record, spd_checked=True)
            continue
        execution = sim.begin(p_d[0], record)
        v_d = desired_velocity(p_d, sim.dt)
        native.append((i, execution, *execution.prepare(p_d, v_d, k, spd_checked=True)))
    if native:
        run_native_batch(
            [e.native for _, e, *_ in native],  # type: ignore[misc]
            [n[2] for n in native],
            [n[3] for n in native],
            [n[4] for n in native],
            threads,
        )
        for i, e, *_ in native:
            outcomes[i] = e.outcome()
    return [o for o in outcomes if o is not None]
