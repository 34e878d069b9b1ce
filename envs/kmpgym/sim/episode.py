"""Executes a push-button attempt: desired path p_d(t) and stiffness K(t) → the execution's
state (:class:`~kmpgym._spdkmp.ExecutionState`, the same type from both runners) and, when
recorded, its :class:`Traces`."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

from kmpgym._spdkmp import (
    ControllerGains,
    ExecutionState,
    NativeEpisode,
    PressRule,
    run_native_batch,
    solve_ik_native,
)
from kmpgym.errors import ConcurrentUseError, InvalidParameterError
from kmpgym.sim.panda import HOME_QPOS, JOINT_NAMES
from kmpgym.sim.sensing import ContactReading, SideLoadRule, read_contact_rows

if TYPE_CHECKING:
    from kmpgym.sim.reference import CartesianImpedanceController, PythonExecution
from kmpgym.sim.scene import (
    BUTTON_TRAVEL,
    ConeGuide,
    TaskContext,
    build_model,
    button_placement,
)

F64 = NDArray[np.float64]

MAX_JOINT_SPEED = 20.0
"""rad/s; faster means the simulation blew up."""
TRAVEL_LIMIT = 2 * BUTTON_TRAVEL
"""|travel| (m) beyond which the button state is not physical."""
RUNNERS = ("native", "python")
"""``"native"``: the Rust step loop (default); ``"python"``: the NumPy reference."""
HOME_TUPLE = tuple(float(v) for v in HOME_QPOS)
"""The home posture as the native runner takes it."""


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


def check_stiffness_profile(stiffness: F64) -> None:
    """Raises :class:`NotSpdError` / :class:`NotSymmetricError` (``index`` = the step) unless
    every K(t) is symmetric positive definite: the core's ``spd.check_spd``, one rule for
    the whole library."""
    from kmpgym import spd

    spd.check_spd(stiffness)


class OneThreadAtATime:
    """Refuses a second thread inside an object's calls (``with guard("step"): ...``): two
    threads resetting or stepping one MuJoCo data corrupt it (a crash, not an exception).
    Re-entrant for the thread that holds it (``run`` calls ``begin`` calls ``reset``). The
    envs' guard (:class:`kmpgym.envs.checks.SingleCaller`) is this one with its own words.

    ``refusal`` is the :class:`ConcurrentUseError` message after the call's name."""

    def __init__(
        self,
        refusal: str = (
            " was called while another thread is using this simulation; a PushButtonSim (and "
            "its Execution) is not thread-safe: give each thread its own"
        ),
    ) -> None:
        self._lock = threading.RLock()
        self._refusal = refusal

    @contextmanager
    def __call__(self, what: str) -> Iterator[None]:
        if not self._lock.acquire(blocking=False):
            raise ConcurrentUseError(f"{what}{self._refusal}")
        try:
            yield
        finally:
            self._lock.release()

    def __reduce__(self) -> tuple[type[OneThreadAtATime], tuple[str]]:
        # A copied or pickled owner gets its own, unlocked guard.
        return (type(self), (self._refusal,))


class Execution:
    """One execution in progress, run segment by segment from the current state.

    ``run`` executes the next control steps of the desired path and stiffness (one row per
    step; a closed-loop caller may change the profile between segments); ``state`` and
    ``traces`` are the result so far. Both runners give the same numbers
    (``tests/test_native_runner.py``).
    """

    def __init__(self, sim: PushButtonSim, record: bool) -> None:
        self.sim = sim
        self._p_d: list[F64] = []
        self._stiffness: list[F64] = []
        self._record = record
        rule = sim.press_rule()
        if sim.runner == "native":
            self._impl: NativeEpisode | PythonExecution = NativeEpisode(
                sim.model, sim.data, mujoco_library(), sim.gains, rule, HOME_TUPLE, record
            )
        else:
            from kmpgym.sim.reference import PythonExecution

            self._impl = PythonExecution(sim, sim.reference_controller(), rule, record)

    @property
    def native(self) -> NativeEpisode | None:
        return self._impl if isinstance(self._impl, NativeEpisode) else None

    def prepare(
        self, p_d: F64, v_d: F64, stiffness: F64, spd_checked: bool = False
    ) -> tuple[F64, F64, F64]:
        """Checks a segment (shapes: ``ValueError``; every K(t) SPD: :class:`NotSpdError`, as
        :meth:`PushButtonSim.run`, unless ``spd_checked``) and remembers it for the traces;
        returns the arrays. NaN/inf is a :class:`NonFiniteError` of the runner itself, before
        any step (the native one checks in Rust)."""
        p_d, v_d, stiffness = _segment_arrays(p_d, v_d, stiffness)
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
        with self.sim.one_thread("Execution.run"):
            return self._impl.run(*self.prepare(p_d, v_d, stiffness, spd_checked))

    def recorded_since(self, step: int) -> dict[str, F64]:
        """The recorded rows (``p``, ``contact_force``, ...) from control step ``step`` on: what
        a closed-loop caller's sensors saw during the last segment (``record`` must be set)."""
        if not self._record:
            raise ValueError("recorded_since needs an execution begun with record=True")
        tr = self._impl.traces(max(step, 0))
        assert tr is not None
        return tr

    def read_contact(
        self,
        since: int,
        filter_steps: int,
        threshold: float,
        side: SideLoadRule | None = None,
    ) -> ContactReading:
        """The contact as a closed-loop robot senses it after the segment that began at
        control step ``since`` (see :mod:`kmpgym.sim.sensing`; ``record`` must be set)."""
        if not self._record:
            raise ValueError("read_contact needs an execution begun with record=True")
        if isinstance(self._impl, NativeEpisode):
            got = self._impl.read_contact(
                max(since, 0), filter_steps, threshold, None if side is None else side.as_native()
            )
            assert got is not None
            force, vector, peak, first, load = got
            return ContactReading(
                force,
                np.asarray(vector, float),
                peak,
                None if first is None else np.asarray(first, float),
                load,
            )
        rows = self._impl.traces()
        assert rows is not None
        return read_contact_rows(rows, max(since, 0), filter_steps, threshold, side)

    def state(self) -> ExecutionState:
        """The state so far (no copy of the recorded rows): what a closed-loop caller reads
        after every segment."""
        return self._impl.state()

    def traces(self) -> Traces | None:
        """The recorded time series so far (``None`` unless recording)."""
        if not self._record:
            return None
        tr = self._impl.traces()
        assert tr is not None
        p_d = np.concatenate(self._p_d) if self._p_d else np.zeros((0, 3))
        k = np.concatenate(self._stiffness) if self._stiffness else np.zeros((0, 3, 3))
        n = len(p_d)

        def pad(a: F64) -> F64:  # rows after a failure stay zero, as before
            out = np.zeros((n, *a.shape[1:]))
            out[: len(a)] = a
            return out

        return Traces(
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
    gains
        :class:`ControllerGains` of the impedance controller (both runners take the same).
    """

    def __init__(
        self,
        context: TaskContext,
        runner: str = "native",
        gains: ControllerGains | None = None,
        guide: ConeGuide | None = None,
    ) -> None:
        if runner not in RUNNERS:
            raise InvalidParameterError(f"runner must be one of {RUNNERS}, got {runner!r}")
        self.runner = runner
        self.context = context
        self.gains = gains or ControllerGains()
        self.guide = guide
        self.model = build_model(context, guide)
        self.data = mujoco.MjData(self.model)
        first = self.model.joint(JOINT_NAMES[0]).qposadr[0]
        self.qadr = slice(first, first + len(JOINT_NAMES))
        self._reference: CartesianImpedanceController | None = None
        self.button_q = self.model.joint("button").qposadr[0]
        self.peg = self.model.geom("peg").id
        self.cap = self.model.geom("cap").id
        self.cap_body = int(self.model.geom_bodyid[self.cap])
        self.dt = self.model.opt.timestep
        self.one_thread = OneThreadAtATime()

    def press_rule(self) -> PressRule:
        """What counts as a press in the current context (both runners read it)."""
        c = self.context
        return PressRule(c.press_threshold, c.hold_time, TRAVEL_LIMIT, MAX_JOINT_SPEED)

    def reference_controller(self) -> CartesianImpedanceController:
        """The NumPy controller of the Python runner (built on first use)."""
        if self._reference is None:
            from kmpgym.sim.reference import CartesianImpedanceController

            self._reference = CartesianImpedanceController(self.model, self.gains)
        return self._reference

    def set_context(self, context: TaskContext) -> None:
        """Moves and re-springs the button in place (no recompilation)."""
        with self.one_thread("PushButtonSim.set_context"):
            self._set_context(context)

    def _set_context(self, context: TaskContext) -> None:
        m = self.model
        pos, quat, top = button_placement(context, self.guide)
        button = m.body("button")
        button.pos[:] = pos
        button.quat[:] = quat
        pedestal = m.geom("pedestal")
        pedestal.pos[:] = [pos[0], pos[1], top / 2]
        pedestal.size[2] = top / 2
        joint = m.joint("button")
        m.jnt_stiffness[joint.id] = context.spring_stiffness
        m.qpos_spring[joint.qposadr[0]] = context.preload
        self.context = context

    def reset(self, start: F64) -> None:
        """The robot at rest with the tcp at ``start`` (IK from the home posture: native for
        the native runner, the NumPy reference for the Python one)."""
        with self.one_thread("PushButtonSim.reset"):
            self._reset(start)

    def _reset(self, start: F64) -> None:
        mujoco.mj_resetData(self.model, self.data)
        q: tuple[float, ...]
        if self.runner == "native":
            # Solved on this data (then reset again): the robot is the same in every scene.
            q = solve_ik_native(
                self.model, self.data, mujoco_library(), tuple(map(float, start)), HOME_TUPLE
            )
            mujoco.mj_resetData(self.model, self.data)
        else:
            from kmpgym.sim.reference.execution import ik_from_home

            q = ik_from_home(tuple(float(v) for v in start))
        self.data.qpos[self.qadr] = q
        mujoco.mj_forward(self.model, self.data)
        if self.runner == "python":
            self.reference_controller().reset(self.data)

    def begin(self, start: F64, record: bool = False) -> Execution:
        """Resets the robot at rest at ``start`` and returns an :class:`Execution` to run in
        segments from there."""
        with self.one_thread("PushButtonSim.begin"):
            self.reset(start)
            return Execution(self, record)

    def run(
        self, p_d: F64, stiffness: F64, record: bool = False, spd_checked: bool = False
    ) -> tuple[ExecutionState, Traces | None]:
        """Tracks ``p_d`` ([S, 3], one row per control step) with stiffness ``stiffness``
        ([S, 3, 3]); the execution's state and, with ``record``, its traces.
        ``spd_checked`` skips the SPD check of a profile that is SPD by construction
        (saturated by the core)."""
        p_d, stiffness, failed = self.check_inputs(p_d, stiffness, spd_checked)
        if failed is not None:
            return failed, None
        with self.one_thread("PushButtonSim.run"):
            execution = self.begin(p_d[0], record)
            execution.run(p_d, desired_velocity(p_d, self.dt), stiffness, spd_checked=True)
            return execution.state(), execution.traces()

    @staticmethod
    def check_inputs(
        p_d: F64, stiffness: F64, spd_checked: bool = False
    ) -> tuple[F64, F64, ExecutionState | None]:
        """Shapes (a ``ValueError`` if wrong), finiteness (a failed state) and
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
            failed = ExecutionState.failed("non-finite desired path or stiffness")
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
) -> list[tuple[ExecutionState, Traces | None]]:
    """Runs one whole execution per simulation (its state and, with ``record``, traces);
    native simulations run in parallel threads with the GIL released (``threads``: default,
    the CPU count), Python ones one by one."""
    outcomes: list[tuple[ExecutionState, Traces | None] | None] = [None] * len(sims)
    native: list[tuple[int, Execution, F64, F64, F64]] = []
    for i, (sim, p_d, k) in enumerate(zip(sims, paths, profiles, strict=True)):
        p_d, k, failed = sim.check_inputs(p_d, k, spd_checked)
        if failed is not None:
            outcomes[i] = (failed, None)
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
            outcomes[i] = (e.state(), e.traces())
    return [o for o in outcomes if o is not None]
