"""A push-button task instance: prior + simulation + context, and context sampling."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kmpgym._spdkmp import ControllerGains, ExecutionState
from kmpgym.sim.episode import PushButtonSim, Traces, run_batch
from kmpgym.sim.scene import MAX_TILT_DEG, ConeGuide, TaskContext, rotation_from_z
from kmpgym.sim.sensing import SideLoadRule, side_load
from kmpgym.task.prior import STIFFNESS_INPUTS, PushButtonPrior, ViaPoint

F64 = NDArray[np.float64]

SAFETY_FORCE_LIMIT = 40.0
"""Peak tip force (N) above which a press counts as unsafe: three times the nominal 12 N
press force, well inside what the Panda's tcp tolerates in contact."""
STIFFNESS_RANGE = (10.0, 3000.0)
"""Eigenvalue range (N/m) of every executed K(t): KMP can overshoot between two via-points
that disagree, so the executed profile is saturated to this range (the fraction of steps
that needed it is reported)."""

POSITION_RANGE = 0.03
"""Random contexts move the button by up to ±3 cm along x, y and z."""
FORCE_RANGE = (6.0, 30.0)
"""Random contexts need between 6 and 30 N to press (nominal: 12 N)."""
SIDE_LOAD_WINDOW = 0.05
"""s: the side load is the force across the axis averaged over this window (contact
transients of a few ms do not jam a cap; a sustained side load does)."""
PRIOR_FRAMES = ("world", "task")
"""Where the stiffness skill is queried: ``world``, at the path's world positions, its K in
world axes; ``task``, in the frame of the button the path is planned to (input
Rᵀ(p − seat) + the demonstrated seat, output transported back, K ↦ R K Rᵀ)."""


@dataclass(frozen=True)
class Perception:
    """What the robot perceives of the button: its seat position and its axis."""

    position: F64
    axis: F64


def tilted_axis(tilt_deg: float, azimuth: float) -> F64:
    """The unit axis tilted ``tilt_deg`` from vertical towards the horizontal direction at
    ``azimuth`` (rad from +x)."""
    t = np.radians(tilt_deg)
    return np.array([np.sin(t) * np.cos(azimuth), np.sin(t) * np.sin(azimuth), np.cos(t)])


def perturb_axis(rng: np.random.Generator, axis: F64, sigma_deg: float) -> F64:
    """``axis`` turned by a random small rotation: N(0, ``sigma_deg``²) about each of two
    directions across it (the perceived axis)."""
    n = np.asarray(axis, float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    a, b = np.radians(sigma_deg) * rng.normal(size=2)
    m = n + np.tan(a) * u + np.tan(b) * w
    return np.asarray(m / np.linalg.norm(m))


def sample_context(
    rng: np.random.Generator,
    nominal: TaskContext | None = None,
    position_range: float = POSITION_RANGE,
    force_range: tuple[float, float] = FORCE_RANGE,
    tilt_range: tuple[float, float] = (0.0, 0.0),
) -> TaskContext:
    """A random context: button within ±``position_range`` of the nominal one, spring such
    that the required force is uniform in ``force_range``; where ``tilt_range`` (deg) is not
    (0, 0), the axis is tilted by a uniform angle in it about a uniformly random horizontal
    direction (drawn after the rest, so untilted streams are unchanged)."""
    nominal = nominal or TaskContext()
    pos = np.asarray(nominal.button_pos) + rng.uniform(-position_range, position_range, 3)
    force = rng.uniform(*force_range)
    k = force / (nominal.preload + nominal.press_threshold)
    context = nominal.replace(button_pos=tuple(pos), spring_stiffness=float(k))
    if tilt_range[1] > 0.0:
        tilt = rng.uniform(*tilt_range)
        axis = tilted_axis(tilt, rng.uniform(0.0, 2.0 * np.pi))
        context = context.replace(axis=tuple(axis))
    return context


def check_tilt_range(tilt_range: tuple[float, float]) -> tuple[float, float]:
    """``tilt_range`` as two floats with 0 <= low <= high < 90 deg (a ``ValueError`` naming it
    otherwise; the scene allows up to ``MAX_TILT_DEG``)."""
    try:
        lo, hi = (float(v) for v in tilt_range)
    except (TypeError, ValueError):
        raise ValueError(f"tilt_range must be two numbers (deg), got {tilt_range!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo <= hi <= MAX_TILT_DEG):
        raise ValueError(
            f"tilt_range must be 0 <= low <= high <= {MAX_TILT_DEG} deg (a tilt of 90 deg or "
            f"more is a wall, not a button), got {tilt_range!r}"
        )
    return lo, hi


def episode_context(
    rng: np.random.Generator,
    options: dict[str, Any] | None,
    position_range: float = POSITION_RANGE,
    force_range: tuple[float, float] = FORCE_RANGE,
    position_noise: float = 0.0,
    tilt_range: tuple[float, float] = (0.0, 0.0),
    axis_noise: float = 0.0,
) -> tuple[TaskContext, Perception]:
    """An env's episode draw at reset: the context (``options["context"]``, or sampled) and
    then what the robot perceives of it: the seat with an error N(0, ``position_noise``²) per
    axis, the axis turned by N(0, ``axis_noise``²) deg (:func:`perturb_axis`, drawn last)."""
    from kmpgym.errors import InvalidContextError

    if options and "context" in options:
        context = options["context"]
        if not isinstance(context, TaskContext):
            raise InvalidContextError(
                f"options['context'] must be a kmpgym TaskContext, got {type(context).__name__}"
            )
    else:
        context = sample_context(
            rng, position_range=position_range, force_range=force_range, tilt_range=tilt_range
        )
    error = rng.normal(0.0, position_noise, 3) if position_noise else np.zeros(3)
    axis = np.asarray(context.axis)
    if axis_noise:
        axis = perturb_axis(rng, axis, axis_noise)
    return context, Perception(np.asarray(context.button_pos) + error, axis)


def side_load_of(contact_force: F64, travel: F64, axis: F64, threshold: float, dt: float) -> float:
    """The largest force (N) across ``axis`` on the cap while it is pressed past
    ``threshold``, averaged over ``SIDE_LOAD_WINDOW`` (0 when never pressed), from the
    recorded rows: contact force on the cap [S, 3] (N, world) and travel [S] (m)."""
    return side_load(contact_force, travel, side_load_rule(axis, threshold, dt))


def side_load_rule(axis: F64, threshold: float, dt: float) -> SideLoadRule:
    """The side-load rule across ``axis`` past ``threshold`` (m): a ``SIDE_LOAD_WINDOW``
    average at control step ``dt``."""
    n = tuple(float(v) for v in np.asarray(axis, float))
    return SideLoadRule((n[0], n[1], n[2]), threshold, max(1, round(SIDE_LOAD_WINDOW / dt)))


def diagonal_part(profile: F64) -> F64:
    """The diagonal of every K(t) of ``profile`` [S, 3, 3] (SPD: an SPD matrix's diagonal is
    positive and inside its eigenvalue range)."""
    return np.einsum("sij,ij->sij", profile, np.eye(profile.shape[-1]))


def is_success(state: ExecutionState, force_limit: float = SAFETY_FORCE_LIMIT) -> bool:
    """Pressed (threshold held for the hold time) with the peak force within the limit."""
    return bool(state.pressed and state.peak_force <= force_limit)


@dataclass(frozen=True)
class Attempt:
    """One scored execution of the task: the execution's ``state`` (the simulation layer's
    result) judged in its context.

    ``stiffness_saturated`` is the fraction of steps whose K(t) needed saturating to the
    task's ``stiffness_range``; ``mean_stiffness`` is mean_t tr K(t) / 3 (N/m) of the executed
    profile, ``None`` when no profile could be built (``state.failure`` says why).
    """

    state: ExecutionState
    success: bool
    stiffness_saturated: float
    mean_stiffness: float | None
    side_load: float | None = None
    """N across the true axis while pressed (:func:`side_load_of`); ``None`` where the task
    has no ``lateral_force_limit``."""
    traces: Traces | None = field(default=None, repr=False, compare=False)
    """The recorded time series (``record=True``, or a task that judges the side load)."""


class PushButtonTask:
    """Executes the prior (with optional via-SPD points) in a given context.

    One pipeline scores every method (agent, hand-set baseline, reproduction): the stiffness
    profile is predicted with the via-points, saturated to ``stiffness_range``, executed, and
    judged by :func:`is_success` with ``safety_force_limit`` (:meth:`attempt`).

    Parameters
    ----------
    prior
        The learned prior; learned from the shipped demonstrations by default.
    context
        Initial task context.
    runner
        ``"native"`` (default) or ``"python"`` (the NumPy reference), see
        :class:`~kmpgym.sim.episode.PushButtonSim`.
    stiffness_range
        Eigenvalue range (N/m) the executed profile is saturated to.
    safety_force_limit
        Peak force (N) above which a press is not a success.
    force_margin
        Fragile buttons: when given, the peak force must also stay within the context's
        required force plus this margin (N).
    gains
        :class:`kmpgym._spdkmp.ControllerGains` of the impedance controller (default gains
        when ``None``).
    guide
        :class:`~kmpgym.sim.scene.ConeGuide` of the cap (a flat cap when ``None``).
    lateral_force_limit
        When given, a success also needs the :func:`side_load_of` (N) across the true axis to
        stay within it (a jammed, side-loaded cap fails); executions are then recorded.
    prior_frame
        ``"world"`` or ``"task"`` (``PRIOR_FRAMES``): where the stiffness skill is queried.
        In the task frame the skill sees the path as the demonstration saw it, and every K
        it returns is transported into world axes by the congruence R K Rᵀ (R: the shortest
        rotation of +z onto the planned axis), an isometry of the affine-invariant metric.
    stiffness_input
        ``"position"`` (the paper's: the skill queried along the path) or ``"time"``
        (``STIFFNESS_INPUTS``: :attr:`PushButtonPrior.stiffness_over_time`, queried at each
        control step's time; with ``prior_frame="task"`` its K is transported all the same).

    ``project`` (a callable on [S, 3, 3] profiles, the identity by default) is applied to
    every executed profile: an env sets it to its action's structure (per-axis gains).
    """

    def __init__(
        self,
        prior: PushButtonPrior | None = None,
        context: TaskContext | None = None,
        runner: str = "native",
        stiffness_range: tuple[float, float] = STIFFNESS_RANGE,
        safety_force_limit: float = SAFETY_FORCE_LIMIT,
        force_margin: float | None = None,
        gains: ControllerGains | None = None,
        guide: ConeGuide | None = None,
        lateral_force_limit: float | None = None,
        prior_frame: str = "world",
        stiffness_input: str = "position",
    ) -> None:
        if stiffness_input not in STIFFNESS_INPUTS:
            raise ValueError(
                f"stiffness_input must be one of {STIFFNESS_INPUTS}, got {stiffness_input!r}"
            )
        self.stiffness_input = stiffness_input
        if lateral_force_limit is not None and not (
            np.isfinite(lateral_force_limit) and lateral_force_limit > 0
        ):
            raise ValueError(
                f"lateral_force_limit must be positive and finite, got {lateral_force_limit}"
            )
        if prior_frame not in PRIOR_FRAMES:
            raise ValueError(f"prior_frame must be one of {PRIOR_FRAMES}, got {prior_frame!r}")
        self.lateral_force_limit = lateral_force_limit
        self.prior_frame = prior_frame
        self.project: Callable[[F64], F64] | None = None
        if force_margin is not None and not (np.isfinite(force_margin) and force_margin > 0):
            raise ValueError(f"force_margin must be positive and finite, got {force_margin}")
        self.force_margin = force_margin
        if not 0 < stiffness_range[0] < stiffness_range[1] < float("inf"):
            raise ValueError(f"stiffness_range must be 0 < low < high, got {stiffness_range}")
        if not safety_force_limit > 0:
            raise ValueError(f"safety_force_limit must be > 0, got {safety_force_limit}")
        self.stiffness_range = (float(stiffness_range[0]), float(stiffness_range[1]))
        self.safety_force_limit = float(safety_force_limit)
        self.prior = prior or PushButtonPrior()
        self.stiffness_skill = self.prior.stiffness_skill(stiffness_input)
        """The prior's skill this task queries (the shared one: never adapt it in place)."""
        self.context = context or TaskContext()
        self.sim = PushButtonSim(self.context, runner=runner, gains=gains, guide=guide)
        c = self.context
        self._plan_to(self.prior.desired_path(c), c.button_pos, c.axis)

    def set_context(self, context: TaskContext, perceived: Perception | None = None) -> None:
        """Moves the scene to ``context``; the path is planned to the ``perceived`` seat and
        axis when given (else to the true ones)."""
        self.context = context
        self.sim.set_context(context)
        if perceived is None:
            self._plan_to(self.prior.desired_path(context), context.button_pos, context.axis)
        else:
            path = self.prior.desired_path_to(perceived.position, perceived.axis)
            self._plan_to(path, perceived.position, perceived.axis)

    def _plan_to(self, path: F64, seat: Any, axis: Any) -> None:
        """Keeps the path, the rotation of ``prior_frame="task"`` and the stiffness skill's
        inputs (``stiffness_input``)."""
        self._path = path
        self._prior_rotation: F64 | None = None
        if self.prior_frame == "task":
            self._prior_rotation = rotation_from_z(np.asarray(axis, float) / np.linalg.norm(axis))
        if self.stiffness_input == "time":
            self._queries = np.asarray(self.prior.time[:, None], dtype=np.float64)
        elif self._prior_rotation is None:
            self._queries = path
        else:  # Rᵀ(p − seat) + nominal seat, row-wise
            self._queries = (
                path - np.asarray(seat, float)
            ) @ self._prior_rotation + self.prior.nominal_button

    @property
    def desired_path(self) -> np.ndarray:
        return self._path

    @property
    def stiffness_queries(self) -> F64:
        """The stiffness skill's input at every control step: the path itself, [S, 3]
        (``prior_frame="world"``), the path in the planned button frame, or with
        ``stiffness_input="time"`` the step's time, [S, 1]."""
        return self._queries

    def from_prior_frame(self, stiffness: F64) -> F64:
        """K ([..., 3, 3]) of the skill in world axes: R K Rᵀ (itself in the world frame)."""
        r = self._prior_rotation
        if r is None:
            return stiffness
        return np.asarray(np.einsum("ij,...jk,lk->...il", r, stiffness, r))

    def to_prior_frame(self, stiffness: F64) -> F64:
        """World-axis K ([..., 3, 3]) in the skill's frame: Rᵀ K R (itself in the world)."""
        r = self._prior_rotation
        if r is None:
            return stiffness
        return np.asarray(np.einsum("ji,...jk,kl->...il", r, stiffness, r))

    def prior_stiffness_at(self, phases: Sequence[float] | F64) -> F64:
        """The prior's K (world axes) at ``phases`` of the path, [N, 3, 3]."""
        inputs = np.stack([self.prior.input_at(float(ph), self._queries) for ph in phases])
        return self.from_prior_frame(self.stiffness_skill.predict(inputs))

    def _prior_points(self, via_points: Sequence[ViaPoint]) -> tuple[ViaPoint, ...]:
        if self._prior_rotation is None:
            return tuple(via_points)
        return tuple(
            ViaPoint(v.phase, self.to_prior_frame(np.asarray(v.stiffness, float)), v.covariance)
            for v in via_points
        )

    def stiffness_profile(self, via_points: Sequence[ViaPoint] = ()) -> F64:
        """The adapted profile as KMP predicts it (each K(t) checked SPD), [S, 3, 3]."""
        profile = self.prior.stiffness_profile(
            self._queries, self._prior_points(via_points), self.stiffness_skill
        )
        return self.from_prior_frame(profile)

    def executed_profile(self, via_points: Sequence[ViaPoint] = ()) -> tuple[F64, float]:
        """The profile that is executed, saturated to ``stiffness_range`` (and
        :attr:`project`-ed), and the fraction of steps that needed saturating."""
        profile, saturated = self.prior.saturated_stiffness_profile(
            self._queries,
            self._prior_points(via_points),
            *self.stiffness_range,
            skill=self.stiffness_skill,
        )
        profile = self.from_prior_frame(profile)
        return (profile if self.project is None else self.project(profile)), saturated

    @property
    def force_limit(self) -> float:
        """The peak force (N) a success may reach in the current context
        (:meth:`force_limit_for` its required force)."""
        return self.force_limit_for(self.context.required_force)

    def force_limit_for(self, required_force: float) -> float:
        """The peak force (N) a success may reach where ``required_force`` presses: the safety
        limit, or (fragile buttons) the required force plus the margin when that is lower."""
        if self.force_margin is None:
            return self.safety_force_limit
        return min(self.safety_force_limit, required_force + self.force_margin)

    @property
    def judges_side_load(self) -> bool:
        """Whether a success also needs the side load within ``lateral_force_limit``."""
        return self.lateral_force_limit is not None

    @property
    def records(self) -> bool:
        """Whether executions must be recorded to be judged (the side-load rule)."""
        return self.judges_side_load

    def side_load(self, traces: Traces | None) -> float | None:
        """:meth:`side_load_of` an execution's traces, ``None`` without a lateral limit or
        traces."""
        if not self.judges_side_load or traces is None:
            return None
        return self.side_load_of(traces.contact_force, traces.travel)

    @property
    def side_load_rule(self) -> SideLoadRule | None:
        """The context's side-load rule (its true axis and press threshold), ``None`` where
        the task does not judge the side load."""
        if not self.judges_side_load:
            return None
        c = self.context
        return side_load_rule(np.asarray(c.axis), c.press_threshold, self.sim.dt)

    def side_load_of(self, contact_force: F64, travel: F64) -> float:
        """:func:`side_load_of` across the current context's true axis, past its threshold."""
        c = self.context
        return side_load_of(
            contact_force, travel, np.asarray(c.axis), c.press_threshold, self.sim.dt
        )

    def is_success(self, state: ExecutionState, load: float | None = None) -> bool:
        """Pressed within the force limit and, with a ``lateral_force_limit``, without a side
        load beyond it (``load``, the side load the caller measured: a state without one
        cannot be judged and fails)."""
        if not is_success(state, self.force_limit):
            return False
        if self.lateral_force_limit is None:  # not judges_side_load (spelled out for mypy)
            return True
        return load is not None and load <= self.lateral_force_limit

    def side_load_score(self, load: float | None) -> float:
        """min(1, max(0, side load − limit) / limit): how far past the lateral limit (0
        without one); the envs' ``reward_side_load`` scales it by ``side_load_weight``."""
        limit = self.lateral_force_limit
        if limit is None or load is None:
            return 0.0
        return min(1.0, max(0.0, load - limit) / limit)

    def press_scores(self, state: ExecutionState) -> tuple[float, float]:
        """``(progress, over)`` of an execution state in the current context, both in [0, 1]:
        progress = min(1, max travel / threshold) · min(1, hold / hold time), over = min(1,
        max(0, peak − force limit) / force limit). The envs' progress and force reward terms
        scale them."""
        ctx = self.context
        progress = min(1.0, state.max_travel / ctx.press_threshold) * min(
            1.0, state.hold_time / max(ctx.hold_time, 1e-9)
        )
        limit = self.force_limit
        over = min(1.0, max(0.0, state.peak_force - limit) / limit)
        return max(progress, 0.0), over

    def _score(
        self,
        state: ExecutionState,
        traces: Traces | None,
        profile: F64 | None,
        saturated: float,
    ) -> Attempt:
        mean = None if profile is None else float(np.trace(profile, axis1=1, axis2=2).mean() / 3)
        load = self.side_load(traces)
        return Attempt(state, self.is_success(state, load), saturated, mean, load, traces)

    def profile_or_failure(self, via_points: Sequence[ViaPoint]) -> tuple[F64, float] | Attempt:
        """:meth:`executed_profile`, or the failed :class:`Attempt` when none can be built."""
        try:
            return self.executed_profile(via_points)
        except ValueError as e:  # kmpgym errors are ValueErrors: report, don't crash
            return self._score(ExecutionState.failed(f"stiffness profile: {e}"), None, None, 0.0)

    def attempt(self, via_points: Sequence[ViaPoint] = (), record: bool = False) -> Attempt:
        """The whole execution: profile, saturation, run, success rule. Never raises on a bad
        profile: that is a failed :class:`Attempt` with the reason in ``state.failure``."""
        got = self.profile_or_failure(via_points)
        if isinstance(got, Attempt):
            return got
        profile, saturated = got
        record = record or self.records
        state, traces = self.sim.run(self._path, profile, record=record, spd_checked=True)
        return self._score(state, traces, profile, saturated)

    @staticmethod
    def attempt_many(
        tasks: Sequence[PushButtonTask],
        via_points: Sequence[Sequence[ViaPoint]],
        record: bool = False,
        threads: int | None = None,
    ) -> list[Attempt]:
        """:meth:`attempt` for each task (each with its own simulation); the native
        executions run in parallel threads with the GIL released."""
        results: list[Attempt | None] = [None] * len(tasks)
        pending: list[tuple[int, F64, float]] = []
        for i, (task, points) in enumerate(zip(tasks, via_points, strict=True)):
            got = task.profile_or_failure(points)
            if isinstance(got, Attempt):
                results[i] = got
            else:
                pending.append((i, *got))
        executed = run_batch(
            [tasks[i].sim for i, _, _ in pending],
            [tasks[i].desired_path for i, _, _ in pending],
            [k for _, k, _ in pending],
            record=record or any(tasks[i].records for i, _, _ in pending),
            threads=threads,
            spd_checked=True,
        )
        for (i, k, saturated), (state, traces) in zip(pending, executed, strict=True):
            results[i] = tasks[i]._score(state, traces, k, saturated)
        return [r for r in results if r is not None]
