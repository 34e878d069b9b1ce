"""``kmpgym/PushButtonViaSPD-v0``: place via-SPD stiffness points on a learned KMP prior."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from kmpgym._spdkmp import ExecutionState
from kmpgym.envs.actions import StiffnessAction
from kmpgym.envs.base import PushButtonEnvBase, RewardWeights
from kmpgym.envs.checks import action_array
from kmpgym.envs.families import ButtonFamily
from kmpgym.errors import KmpgymError
from kmpgym.sim.scene import NOMINAL_BUTTON_POS, TaskContext
from kmpgym.task.attempts import Attempt, Perception
from kmpgym.task.prior import PushButtonPrior, ViaPoint

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

PHASE_RANGE = (0.3, 1.0)
"""Via-points are placed between 30 % of the episode (the approach) and its end."""
VIA_POINT_WIDTH = 7
"""Action entries per via-point with full SPD via-points (phase + 6 tangent coordinates);
per-axis gains (``action="diagonal"``) take 4 (phase + 3)."""
ONE_SHOT_ACTION = StiffnessAction(tangent_scale=2.5, max_log_ratio=2.0)
"""The one-shot env's default action: full SPD in world axes, c = 2.5, ρ = 2.0."""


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

    ## Families and actions

    The button world is a :class:`~kmpgym.envs.families.ButtonFamily` (``family``: a
    registered name, a dict of fields over one, ``{"base": "tilted", "axis_noise": 10.0}``,
    or the object); the action's parameterisation is a
    :class:`~kmpgym.envs.actions.StiffnessAction` (``action``: ``"full-world"``,
    ``"full-task"``, ``"diagonal-world"``, ``"diagonal-task"``, a dict of fields over this
    env's default, or the object).

    * ``fragile`` (``kmpgym/PushButtonFragileViaSPD-v0``): the peak force within required +
      8 N, the seat perceived with 1 cm noise (the path still goes to the true button:
      the error is in what the agent sees); with ``observe_force=False`` the observation is
      ``Box(-1, 1, (3,))``.
    * ``tilted`` (``kmpgym/PushButtonTiltedViaSPD-v0``): the axis tilted 10–25° about a random
      horizontal direction; a conical guide (:class:`~kmpgym.sim.scene.ConeGuide`, a 45°
      chamfer whose seat is narrower than the peg's tip); the seat perceived with σ = 5 mm
      per axis and the axis with 3°; the **path planned to the perceived pose**; a success
      also needs the **side load** (the force across the true axis, 50 ms mean, while the
      cap is past the threshold) within 3 N. The observation is the perceived seat offset (3)
      and axis (3), ``Box(-1, 1, (6,))``; ``reward_side_load = −side_load_weight · min(1,
      max(0, side load − limit) / limit)`` joins the terms (0.2 on the tilted ids).
    * ``tilted-task-prior`` (``kmpgym/PushButtonTiltedViaSPD-v1``): the same buttons with the
      stiffness prior in the planned button frame: the skill is queried at Rᵀ(p − seat) +
      the demonstrated seat and its K transported back, R K Rᵀ, so the nominal plan is the
      demonstration moved and turned with the button.

    Per-axis gains (``action="diagonal-world"``: robosuite's ``variable_kp``;
    ``"diagonal-task"``: Isaac Lab's operational-space ``impedance_mode="variable"`` in the
    perceived button frame) take 4 entries per via-point (phase, 3 diagonal tangent
    coordinates at the prior's diagonal in that frame), and every executed K(t) is the
    diagonal of the planned one in that frame. ``"full-task"`` writes the 6 coordinates in
    the perceived button frame.

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | ``n_via`` | 2 | via-points per action (1–16) |
    | ``family`` | ``"v0"`` | the button world (``ButtonFamily``, see above) |
    | ``action`` | full, world, c = 2.5, ρ = 2 | ``StiffnessAction``: structure, frame, bounds |
    | ``observe_force`` | True | the required force is part of the observation |
    | ``success_bonus`` … ``side_load_weight`` | 1, 0.3, 1, 0.1, 1 | ``RewardWeights`` (>= 0) |
    | ``mapping`` | ``"cholesky"`` | the prior's SPD → Euclidean map |
    | ``render_mode`` | None | ``"rgb_array"`` or ``"rgb_array_list"`` |
    | ``prior`` | None | a ``PushButtonPrior`` (default: learned from the shipped demos) |
    | ``runner`` | ``"native"`` | ``"python"``: the NumPy reference (same numbers, slower) |

    ``StiffnessAction`` fields: ``structure`` (``full``/``diagonal``), ``frame``
    (``world``/``task``), ``tangent_scale`` c, ``max_log_ratio`` ρ, ``stiffness_range`` (N/m,
    default (10, 3000): the executed eigenvalues are saturated to it), ``via_covariance``
    (1e-6). ``ButtonFamily`` fields: ``position_range``, ``force_range``, ``tilt_range``,
    ``position_noise``, ``axis_noise``, ``guide``, ``safety_force_limit`` (40 N),
    ``force_margin``, ``lateral_force_limit``, ``plan_to_perceived``, ``prior_frame``. The
    closed-loop env takes the same ``family`` and ``action`` (its defaults: ``fragile``, c =
    ρ = 1). N envs in one process: ``gymnasium.make_vec(...,
    vectorization_mode="vector_entry_point")``.

    ## Version History

    * v1 (tilted only): the stiffness prior and the via-points in the perceived button frame.
    * v0: initial release; executions native (Rust) since the native runner, same task and
      numbers to rounding; executed profiles saturated before the SPD check, so every in-Box
      action executes. The family and action arguments replaced the flat ones (same episodes,
      bitwise).
    """

    def __init__(
        self,
        n_via: int = 2,
        family: ButtonFamily | str | dict[str, Any] | None = None,
        action: StiffnessAction | str | dict[str, Any] | None = None,
        observe_force: bool = True,
        success_bonus: float = 1.0,
        progress_weight: float = 0.3,
        force_penalty_weight: float = 1.0,
        effort_weight: float = 0.1,
        side_load_weight: float = 1.0,
        mapping: str = "cholesky",
        render_mode: str | None = None,
        prior: PushButtonPrior | None = None,
        runner: str = "native",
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
            family,
            "v0",
            action,
            ONE_SHOT_ACTION,
        )
        if self.action.anchor != "prior":
            raise ValueError(
                "action.anchor must be 'prior' in the one-shot env (nothing is executed before "
                f"its one decision), got {self.action.anchor!r}"
            )
        if prior is not None and not isinstance(prior, PushButtonPrior):
            raise ValueError(f"prior must be a PushButtonPrior or None, got {type(prior).__name__}")
        self.n_via = int(n_via)
        self.safety_force_limit = self.family.safety_force_limit
        self.observe_force = bool(observe_force)
        self.task = self._make_task(prior or PushButtonPrior(mapping=mapping), runner)
        self.context = TaskContext()
        self._perception = Perception(np.asarray(self.context.button_pos), np.eye(3)[2])
        self.via_width = 1 + self.tangent_width
        self.action_space = spaces.Box(-1.0, 1.0, (self.via_width * n_via,), dtype=np.float32)
        obs_dim = 3 + (3 if self.observes_axis else 0) + (1 if self.observe_force else 0)
        self.observation_space = spaces.Box(-1.0, 1.0, (obs_dim,), dtype=np.float32)
        self._last_attempt: Attempt | None = None
        self._frames: list[NDArray[np.uint8]] = []

    # -- helpers ---------------------------------------------------------------------------

    def observe(self, context: TaskContext) -> F32:
        """The normalised observation of ``context`` (with this episode's perception error of
        the button position; without the force when it is not observed)."""
        error = self._perception.position - np.asarray(self.context.button_pos)
        seat = np.asarray(context.button_pos) + error
        offset = (seat - NOMINAL_BUTTON_POS) / self.position_range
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
        lo, hi = PHASE_RANGE
        phases = lo + 0.5 * (a[:, 0] + 1.0) * (hi - lo)
        r = self.action_rotation()
        bases = self.action.project(self.task.prior_stiffness_at(phases), r)
        return [
            ViaPoint(
                float(phase),
                self.action.decode(base, row[1:], r),
                self.action.via_covariance,
            )
            for phase, base, row in zip(phases, bases, a, strict=True)
        ]

    def reward_terms(self, attempt: Attempt) -> dict[str, float]:
        """Each reward term of an attempt (see Rewards); the worst ones for an attempt whose
        profile could not be built."""
        side = self.task.judges_side_load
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
        progress, over = self.task.press_scores(attempt.state)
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

    def _reset(self, options: dict[str, Any] | None) -> tuple[F32, dict[str, Any]]:
        self.context, self._perception = self.draw_episode(options)
        self._last_attempt = None
        self._frames = []
        return self.observe(self.context), {"required_force": self.context.required_force}

    def _step(self, action: F32) -> tuple[F32, float, bool, bool, dict[str, Any]]:
        a = action_array(action, self.action_space)  # wrong size or complex: raised
        try:
            points = self.via_points(a)
        except (ValueError, KmpgymError) as e:  # NaN, or a via-point the core refuses
            return self.finish(self.failed_attempt(f"action: {e}"), [])
        return self.step_via_points(points)

    def failed_attempt(self, reason: str) -> Attempt:
        """An attempt that could not be executed (scored with the worst reward)."""
        return Attempt(ExecutionState.failed(reason), False, 0.0, None)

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
        self._last_attempt = attempt
        self._frames = []  # rendered lazily: make_vec_env sets a render mode on every env
        mean = attempt.mean_stiffness
        info: dict[str, Any] = {
            "is_success": attempt.success,
            **self.state_info(attempt.state),
            "mean_stiffness": float("nan") if mean is None else mean,
            "via_points": [{"phase": v.phase, "stiffness": v.stiffness.tolist()} for v in points],
            "stiffness_saturated": attempt.stiffness_saturated,
            **terms,
        }
        if attempt.side_load is not None:  # absent (masked), not None, where not judged
            info["side_load"] = attempt.side_load
        return self.observe(self.context), reward, True, False, info

    def _recent_frames(self) -> list[NDArray[np.uint8]]:
        traces = None if self._last_attempt is None else self._last_attempt.traces
        if not self._frames and traces is not None:
            from kmpgym.render import render_frames

            self._frames = render_frames(self.task.sim.model, traces)
        return self._frames
