"""``kmpgym/PushButtonViaSPD-v0``: place via-SPD stiffness points on a learned KMP prior."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from kmpgym import spd
from kmpgym.envs.base import (
    ButtonFamily,
    ContextDistribution,
    PushButtonEnvBase,
    RewardWeights,
    as_guide,
)
from kmpgym.envs.checks import (
    action_array,
    check_finite,
    check_reset_options,
    check_stiffness_range,
)
from kmpgym.errors import KmpgymError
from kmpgym.pushbutton.prior import PushButtonPrior, ViaPoint
from kmpgym.pushbutton.task import (
    FORCE_RANGE,
    POSITION_RANGE,
    SAFETY_FORCE_LIMIT,
    STIFFNESS_RANGE,
    Attempt,
    Perception,
    PushButtonTask,
    diagonal_part,
)
from kmpgym.sim.episode import Outcome
from kmpgym.sim.scene import ConeGuide, TaskContext

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

PHASE_RANGE = (0.3, 1.0)
"""Via-points are placed between 30 % of the episode (the approach) and its end."""
VIA_POINT_WIDTH = 7
"""Action entries per via-point with full SPD via-points (phase + 6 tangent coordinates);
per-axis gains (``stiffness_structure="diagonal"``) take 4 (phase + 3)."""


class PushButtonViaSPDEnv(PushButtonEnvBase):
    """Push a spring-loaded button with a Panda whose stiffness comes from a KMP prior.

    ## Description

    The section 6.4 task of Abu-Dakka et al. (RAS 2021) as a one-decision (episodic,
    black-box) RL problem. A prior learned from five demonstrations gives the path (time →
    position, adapted to the button's position) and the stiffness (position → 3×3 SPD,
    Cholesky mapping); the demonstrated stiffness (200 N/m) is too low to press the button.
    The agent places ``n_via`` via-SPD points on the stiffness prior; KMP adapts the profile
    to them (the stored Cholesky factor is block-extended, no refit) and a MuJoCo Panda
    executes the 4 s task with a Cartesian variable-impedance controller.

    ## Action Space

    ``Box(-1, 1, (7 * n_via,), float32)``; per via-point ``i``:

    | index | meaning |
    |---|---|
    | ``7i`` | phase φ = 0.3 + 0.35 (a + 1) of the episode; the point sits at p_d(φ · 4 s) |
    | ``7i+1 .. 7i+6`` | tangent coordinates ``a``: K = P^½ expm(S) P^½ = Exp_P(P^½ S P^½) |

    ``P`` is the prior stiffness at that position, ``c = tangent_scale`` and the eigenvalues
    of S = unmandel(c·a) are clipped to ±``max_log_ratio``: every action gives an SPD matrix,
    a zero tangent gives the prior, and the eigenvalues of K lie in
    [λmin(P) e^(−max_log_ratio), λmax(P) e^(max_log_ratio)] — with the defaults (c = 2.5,
    2.0) and the demonstrated P (eigenvalues 150 and 250 N/m), within [20, 1850] N/m. One
    coordinate can multiply the stiffness along an axis by up to e^2 ≈ 7.4.

    ## Observation Space

    ``Box(-1, 1, (4,), float32)``, the task context normalised:

    | index | meaning | range |
    |---|---|---|
    | 0, 1, 2 | button offset from the nominal (0.50, 0, 0.20) m, / 3 cm | [-1, 1] |
    | 3 | required press force, (F − 18 N) / 12 N | [-1, 1] ↔ [6, 30] N |

    ## Rewards

    ``reward = reward_success + reward_progress + reward_force + reward_effort`` with

    * ``reward_success = success_bonus`` if the episode is a success, else 0;
    * ``reward_progress = progress_weight · min(1, max travel / threshold) ·
      min(1, hold / hold time)`` (shaping: how close the press came);
    * ``reward_force = −force_penalty_weight · min(1, max(0, peak − limit) / limit)``;
    * ``reward_effort = −effort_weight · mean_t(tr K(t) / 3) / 1000 N/m`` (prefer compliance).

    Every term is in ``info``. The executed profile is saturated to ``stiffness_range``
    (eigenvalues, default [10, 3000] N/m) — KMP can overshoot between two via-points that
    disagree — so every term is bounded and every in-Box action executes. An action that
    cannot be executed at all (NaN, or a profile the core refuses to build) is a failure
    scored with the worst reward a real execution can get:
    ``−force_penalty_weight − effort_weight · high / 1000``. An action of the wrong size or
    of complex numbers is a caller's bug: ``step`` raises (:class:`~kmpgym.ShapeError`,
    :class:`~kmpgym.InvalidParameterError`). A second thread calling ``step``/``reset``
    while one is running gets a :class:`~kmpgym.ConcurrentUseError`.

    ## Starting State

    ``reset`` samples a context from ``self.np_random``: the button within ±3 cm of the
    nominal position along x, y and z, the spring such that the required force is uniform in
    [6, 30] N (nominal: 12 N). The robot starts at rest at the path's start.

    ## Episode End

    Every episode is one step: ``terminated=True`` after the execution. ``info["is_success"]``
    is True when the button was pressed (travel > threshold held for the hold time) and the
    peak tip force stayed within ``safety_force_limit``. An execution that becomes
    numerically unstable ends as a failure (``info["failure"]`` says why).

    ## Uncertain, fragile buttons

    ``force_margin`` (N): success also needs the peak force within the context's required
    force plus the margin (``kmpgym/PushButtonFragileViaSPD-v0``: 8 N). ``position_noise``
    (m): the observed button position is the true one plus N(0, σ²) per axis, drawn from
    ``self.np_random`` at reset (the fragile id: 1 cm); the path is still planned to the true
    button, so the error is in what the agent sees, not in the reach. ``observe_force=False``
    drops the required force from the observation (then ``Box(-1, 1, (3,))``). The closed-loop
    ``kmpgym/PushButtonReplanSPD-v0`` decides on this family while pressing. ``position_range`` (m,
    default 0.03) and ``force_range`` (N, default (6, 30)) set the context distribution (and
    the observation's normalisation).

    ## Tilted, perceived buttons

    ``kmpgym/PushButtonTiltedViaSPD-v0`` (``kmpgym.envs.TILTED_KWARGS``): the button's axis
    is tilted by a uniform angle in ``tilt_range`` (10–25°) about a random horizontal
    direction; the cap has a conical guide (``guide``, a
    :class:`~kmpgym.sim.scene.ConeGuide`: a 45° chamfer of 24 capsules whose seat is narrower
    than the peg's tip); the robot perceives the seat with N(0, ``position_noise``²) per axis
    (5 mm) and the axis turned by N(0, ``axis_noise``²) about two directions (3°); the
    **path is planned to the perceived pose** (``plan_to_perceived``: the demonstrated
    approach and press run along the perceived axis), so the error moves the contact. A
    success also needs the **side load** — the force across the true axis, averaged over
    50 ms, while the cap is past the threshold — within ``lateral_force_limit`` (3 N):
    a tip that lands off-centre is centred by the guide only if the arm is compliant
    across the axis, and a jammed, side-loaded cap fails. The observation is then the
    perceived seat offset (3) and the perceived axis (3) (``Box(-1, 1, (6,))``, the force
    not observed); ``reward_side_load = −side_load_weight · min(1, max(0, side load −
    limit) / limit)`` joins the terms (0.2 on the tilted ids: below the progress weight, so
    that pressing side-loaded still beats not pressing, and the bonus is what rewards a
    clean press). ``stiffness_structure="diagonal"`` restricts the action
    to **per-axis gains in world axes** (robosuite's ``variable_kp``, Isaac Lab's
    ``impedance_mode="variable"``): 4 entries per via-point (phase, 3 diagonal tangent
    coordinates at the diagonal of the prior) and every executed K(t) is the diagonal of the
    planned one.

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | ``n_via`` | 2 | via-points per action (1–16) |
    | ``success_bonus`` … ``effort_weight`` | 1, 0.3, 1, 0.1 | weights (``RewardWeights``, >= 0) |
    | ``safety_force_limit`` | 40.0 | N; a press above it is no success |
    | ``stiffness_range`` | (10, 3000) | N/m; the executed eigenvalues are saturated to it |
    | ``tangent_scale`` | 2.5 | c: tangent coordinates are c · action |
    | ``max_log_ratio`` | 2.0 | ρ: eigenvalues of S clipped to ±ρ (K within e^±ρ of the prior) |
    | ``via_covariance`` | 1e-6 | KMP covariance of each via-point |
    | ``mapping`` | ``"cholesky"`` | the prior's SPD → Euclidean map |
    | ``force_margin`` | None | N; fragile buttons: peak within required + margin |
    | ``position_noise`` | 0.0 | m; σ of the perceived button position per axis |
    | ``observe_force`` | True | the required force is part of the observation |
    | ``position_range``, ``force_range`` | 0.03, (6, 30) | contexts (``ContextDistribution``) |
    | ``tilt_range`` | (0, 0) | deg; axis tilt, uniform in it (0 <= low <= high <= 60) |
    | ``axis_noise`` | 0.0 | deg; σ of the perceived axis (0–30) |
    | ``guide`` | None | a ``ConeGuide`` or a dict of its fields (``{}``: the default) |
    | ``lateral_force_limit`` | None | N; success needs the side load within it |
    | ``plan_to_perceived`` | False | the path goes to the perceived seat and axis |
    | ``stiffness_structure`` | ``"full"`` | ``"diagonal"``: per-axis gains only |
    | ``side_load_weight`` | 1.0 | weight of ``reward_side_load`` (tilted ids: 0.2) |
    | ``action_frame`` | ``"world"`` | ``"perceived"``: tangents in the perceived button frame |
    | ``render_mode`` | None | ``"rgb_array"`` or ``"rgb_array_list"`` |
    | ``prior`` | None | a ``PushButtonPrior`` (default: learned from the shipped demos) |
    | ``runner`` | ``"native"`` | ``"python"``: the NumPy reference (same numbers, 4–5× slower) |

    The closed-loop env shares most arguments; where the same name has another default there,
    it is said in :class:`~kmpgym.envs.push_button_replan.PushButtonReplanSPDEnv` (one table).
    N envs in one process: ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``.

    ## Version History

    * v0: initial release; executions native (Rust) since the native runner, same task and
      numbers to rounding; executed profiles saturated before the SPD check, so every in-Box
      action executes.
    """

    def __init__(
        self,
        n_via: int = 2,
        success_bonus: float = 1.0,
        progress_weight: float = 0.3,
        force_penalty_weight: float = 1.0,
        effort_weight: float = 0.1,
        safety_force_limit: float = SAFETY_FORCE_LIMIT,
        stiffness_range: tuple[float, float] = STIFFNESS_RANGE,
        tangent_scale: float = 2.5,
        max_log_ratio: float = 2.0,
        via_covariance: float = 1e-6,
        mapping: str = "cholesky",
        render_mode: str | None = None,
        prior: PushButtonPrior | None = None,
        runner: str = "native",
        force_margin: float | None = None,
        position_noise: float = 0.0,
        observe_force: bool = True,
        position_range: float = POSITION_RANGE,
        force_range: tuple[float, float] = FORCE_RANGE,
        tilt_range: tuple[float, float] = (0.0, 0.0),
        axis_noise: float = 0.0,
        guide: ConeGuide | dict[str, Any] | None = None,
        lateral_force_limit: float | None = None,
        plan_to_perceived: bool = False,
        stiffness_structure: str = "full",
        side_load_weight: float = 1.0,
        action_frame: str = "world",
    ) -> None:
        if not (isinstance(n_via, (int, np.integer)) and 1 <= n_via <= 16):
            raise ValueError(f"n_via must be an integer in [1, 16], got {n_via!r}")
        self._init_common(
            render_mode,
            RewardWeights(
                success_bonus,
                progress_weight,
                force_penalty_weight,
                effort_weight,
                side_load_weight,
            ),
            ContextDistribution(position_range, force_range, tilt_range),
            ButtonFamily(
                axis_noise,
                as_guide(guide),
                lateral_force_limit,
                plan_to_perceived,
                stiffness_structure,
                action_frame,
            ),
        )
        stiffness_range = check_stiffness_range(stiffness_range)
        check_finite(
            {
                "tangent_scale": tangent_scale,
                "max_log_ratio": max_log_ratio,
                "via_covariance": via_covariance,
                "safety_force_limit": safety_force_limit,
            },
            {"position_noise": position_noise},
        )
        self.n_via = int(n_via)
        self.safety_force_limit = safety_force_limit
        self.tangent_scale = tangent_scale
        self.max_log_ratio = max_log_ratio
        self.via_covariance = via_covariance
        self.position_noise = float(position_noise)
        self.observe_force = bool(observe_force)
        self.task = PushButtonTask(
            prior or PushButtonPrior(mapping=mapping),
            runner=runner,
            stiffness_range=stiffness_range,
            safety_force_limit=safety_force_limit,
            force_margin=force_margin,
            **self.family_task_kwargs(),
        )
        self.stiffness_range = self.task.stiffness_range
        self.context = TaskContext()
        self._perception = Perception(np.asarray(self.context.button_pos), np.eye(3)[2])
        self.via_width = 1 + self.tangent_width
        self.action_space = spaces.Box(-1.0, 1.0, (self.via_width * n_via,), dtype=np.float32)
        obs_dim = 3 + (3 if self.observes_axis else 0) + (1 if self.observe_force else 0)
        self.observation_space = spaces.Box(-1.0, 1.0, (obs_dim,), dtype=np.float32)
        self._last_outcome: Outcome | None = None
        self._frames: list[NDArray[np.uint8]] = []

    # -- helpers ---------------------------------------------------------------------------

    def observe(self, context: TaskContext) -> F32:
        """The normalised observation of ``context`` (with this episode's perception error of
        the button position; without the force when it is not observed)."""
        error = self._perception.position - np.asarray(self.context.button_pos)
        seat = np.asarray(context.button_pos) + error
        offset = (seat - TaskContext().button_pos) / self.position_range
        parts: list[Any] = [offset]
        if self.observes_axis:
            parts.append(self._perception.axis)
        if self.observe_force:
            lo, hi = self.force_range
            parts.append([(context.required_force - 0.5 * (lo + hi)) / (0.5 * (hi - lo))])
        return np.clip(np.concatenate(parts), -1.0, 1.0).astype(np.float32)

    def via_points(self, action: F32 | NDArray[np.float64]) -> list[ViaPoint]:
        """Decodes an action into via-points (see Action Space); a ``ValueError`` for an
        action that is not finite (a :class:`ShapeError` for one of the wrong size)."""
        a = action_array(action, self.action_space)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {self.action_space.shape} finite numbers")
        a = np.clip(a, -1.0, 1.0).reshape(self.n_via, self.via_width)
        p_d = self.task.desired_path
        lo, hi = PHASE_RANGE
        phases = lo + 0.5 * (a[:, 0] + 1.0) * (hi - lo)
        inputs = np.stack([self.task.prior.input_at(float(ph), p_d) for ph in phases])
        bases = self.task.prior.stiffness.predict(inputs)
        if self.family.diagonal:
            bases = diagonal_part(bases)
        return [
            ViaPoint(
                float(phase),
                spd.bounded_exp_map(
                    base, self.tangent(row[1:]), self.tangent_scale, self.max_log_ratio
                ),
                self.via_covariance,
            )
            for phase, base, row in zip(phases, bases, a, strict=True)
        ]

    def is_success(self, outcome: Outcome) -> bool:
        """Pressed (threshold held for the hold time) within the safety force limit."""
        return self.task.is_success(outcome)

    def reward_terms(self, attempt: Attempt) -> dict[str, float]:
        """Each reward term of an attempt (see Rewards); the worst ones for an attempt whose
        profile could not be built."""
        side = self.task.lateral_force_limit is not None
        if attempt.mean_stiffness is None:
            terms = {
                "reward_success": 0.0,
                "reward_progress": 0.0,
                "reward_force": -self.force_penalty_weight,
                "reward_effort": -self.effort_weight * self.stiffness_range[1] / 1000.0,
            }
            if side:
                terms["reward_side_load"] = -self.side_load_weight
            return terms
        # Bounded, so that early exploration (which slams the cap) does not swamp the rest.
        progress, over = self.task.press_scores(attempt.outcome)
        terms = {
            "reward_success": self.success_bonus * float(attempt.success),
            "reward_progress": self.progress_weight * progress,
            "reward_force": -self.force_penalty_weight * over,
            "reward_effort": -self.effort_weight * attempt.mean_stiffness / 1000.0,
        }
        if side:
            score = self.task.side_load_score(attempt.side_load)
            terms["reward_side_load"] = -self.side_load_weight * score
        return terms

    # -- Gymnasium API ---------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[F32, dict[str, Any]]:
        options = check_reset_options(options)
        with self._single_caller("reset"):
            super().reset(seed=seed)
            self.context, self._perception = self.draw_episode(options)
            self._last_outcome = None
            self._frames = []
            return self.observe(self.context), {"required_force": self.context.required_force}

    def step(self, action: F32) -> tuple[F32, float, bool, bool, dict[str, Any]]:
        with self._single_caller("step"):
            a = action_array(action, self.action_space)  # wrong size or complex: raised
            try:
                points = self.via_points(a)
            except (ValueError, KmpgymError) as e:  # NaN, or a via-point the core refuses
                return self.finish(self.failed_attempt(f"action: {e}"), [])
            return self.step_via_points(points)

    def failed_attempt(self, reason: str) -> Attempt:
        """An attempt that could not be executed (scored with the worst reward)."""
        return Attempt(Outcome.failed(reason), False, 0.0, None)

    def step_via_points(
        self, points: list[ViaPoint]
    ) -> tuple[F32, float, bool, bool, dict[str, Any]]:
        """Executes the prior adapted to ``points`` (none: the bare reproduction) in the
        current context; the same pipeline, reward and info as :meth:`step`, so hand-set
        via-points (the baseline) are scored exactly like the agent. A profile the core
        cannot build (e.g. a ``via_covariance`` too small to invert) is a failed attempt."""
        try:
            attempt = self.task.attempt(points, record=self.render_mode is not None)
        except KmpgymError as e:
            attempt = self.failed_attempt(f"profile: {e}")
        return self.finish(attempt, points)

    def finish(
        self, attempt: Attempt, points: list[ViaPoint]
    ) -> tuple[F32, float, bool, bool, dict[str, Any]]:
        """The step's return value for an attempt: observation, reward, info."""
        terms = self.reward_terms(attempt)
        reward = float(sum(terms.values()))
        outcome = attempt.outcome
        self._last_outcome = outcome
        self._frames = []  # rendered lazily: make_vec_env sets a render mode on every env
        mean = attempt.mean_stiffness
        info: dict[str, Any] = {
            "is_success": attempt.success,
            **self.outcome_info(outcome),
            "mean_stiffness": float("nan") if mean is None else mean,
            "via_points": [{"phase": v.phase, "stiffness": v.stiffness.tolist()} for v in points],
            "stiffness_clipped": attempt.stiffness_saturated,
            "side_load": attempt.side_load,
            **terms,
        }
        return self.observe(self.context), reward, True, False, info

    def _recent_frames(self) -> list[NDArray[np.uint8]]:
        traces = None if self._last_outcome is None else self._last_outcome.traces
        if not self._frames and traces is not None:
            from kmpgym.render import render_frames

            self._frames = render_frames(self.task.sim.model, traces)
        return self._frames
