"""``kmpgym/PushButtonReplanSPD-v0``: replan the stiffness with one via-SPD point per decision,
from what the robot senses, while the press runs."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from kmpgym.envs.actions import StiffnessAction
from kmpgym.envs.base import PushButtonEnvBase, RewardWeights
from kmpgym.envs.checks import action_array, check_positive
from kmpgym.envs.families import ButtonFamily
from kmpgym.envs.sensing import FORCE_FILTER_STEPS, ContactSensing
from kmpgym.envs.spring_press import ANCHOR_STATE_WIDTH, SpringPress
from kmpgym.errors import KmpgymError
from kmpgym.sim.episode import Execution, desired_velocity
from kmpgym.sim.scene import NOMINAL_BUTTON_POS, TaskContext
from kmpgym.task.attempts import Attempt, Perception
from kmpgym.task.demonstrations import DURATION, PHASE_TIMES
from kmpgym.task.prior import PushButtonPrior

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

OBSERVATION_DIM = 19
OBSERVATION_DIM_TILTED = 25
"""With a tilted or axis-noisy family: the perceived axis and the measured force vector too."""
MIN_DECISION_STEPS = 10
"""Fewest control steps (20 ms) between two decisions: shorter periods only multiply the
knots and the memory of an episode."""
NOMINAL_STIFFNESS = 200.0
"""N/m: the demonstrated stiffness, the centre of the observed log-stiffness scale."""
LOG_STIFFNESS_SCALE = float(np.log(15.0))
"""The observed ln(K_ii / 200 N/m) is divided by ln 15 (±1 at 200·15^±1 N/m)."""
MAX_SEGMENT_SAMPLES = 25
"""Most sensed instants per segment in the observation (``segment_samples``)."""
SEGMENT_SAMPLE_WIDTH = 4
"""Entries per sensed instant: the force vector (3) and the progress along the axis (1)."""
CLOSED_LOOP_ACTION = StiffnessAction(tangent_scale=1.0, max_log_ratio=1.0, anchor="executed")
"""The closed-loop env's default action: full SPD in world axes at the executed stiffness,
c = 1, ρ = 1 (a bounded change per decision)."""


class PushButtonReplanSPDEnv(PushButtonEnvBase):
    """Press an uncertain, fragile button by replanning the stiffness while pressing.

    ## Description

    The push-button task of Abu-Dakka et al. (RAS 2021, section 6.4) as a closed-loop,
    multi-decision problem on the uncertain, fragile family: the required force (spring)
    is unobserved, the button position is perceived with noise, and a success must keep
    the peak tip force within the required force plus ``force_margin``. From the approach on
    (``first_decision`` = 1.4 s) the agent decides every ``decision_period`` = 0.25 s: it
    places **one via-SPD point** ahead of the current time on the stiffness KMP, and the
    current stiffness is pinned as a tight point at the current input (the paper's
    start-point adaptation), so the executed K(t) is continuous. The KMP takes both points
    **incrementally**: its stored factor is block-extended decision after decision (never
    refit); steps already executed are never rewritten. The simulation continues from the
    current state (segment execution of the native runner).

    ## Action Space

    ``Box(-1, 1, (7,), float32)``:

    | index | meaning |
    |---|---|
    | 0 | via-point ahead of now by Δ = lo + (hi − lo)(a + 1)/2 s (``offset_range``) |
    | 1..6 | tangent coordinates at the **executed** stiffness K₀: K = K₀^½ expm(S) K₀^½ |

    With one ``offset_range`` value (low = high) the via-point always goes that far ahead and
    the action is the tangent alone (``Box(-1, 1, (6,))``, ``chooses_offset`` false).

    S = unmandel(``tangent_scale`` · a) with eigenvalues clipped to ±``max_log_ratio``
    (defaults 1.0, 1.0): SPD by construction, a zero tangent holds the current stiffness,
    one decision scales the stiffness along an axis by at most e ≈ 2.7. With
    ``action={"anchor": "prior"}`` the tangent is taken at the prior's K at the via-point's
    input instead (a zero action returns to the prior; a constant action, a constant
    stiffness); with ``{"anchor": "nominal"}`` at a constant R diag(a, a, k) Rᵀ turned onto the
    perceived axis (``nominal_stiffness`` = (a, k)): the action is a residual about it; with
    ``{"anchor": "spring"}`` (needs ``segment_samples`` > 0 on a tilted family) at the target
    of the sensed-spring press controller (:class:`~kmpgym.envs.spring_press.SpringPress`,
    updated from each observation's segment samples): the action is a residual about that
    feedback rule.

    ## Observation Space

    ``Box(-1, 1, (19,), float32)``, what the robot senses (each entry clipped):

    | index | meaning | scale |
    |---|---|---|
    | 0..2 | perceived button offset from the nominal position (true + noise) | / 3 cm |
    | 3 | phase 2t/T − 1 | |
    | 4..6 | tcp tracking error p_d − p | / 3 cm |
    | 7..9 | tcp velocity | / 0.2 m/s |
    | 10 | measured contact force (mean of the last 20 ms + N(0, ``force_noise``²)) | / 40 N |
    | 11 | peak measured force so far | / 40 N |
    | 12 | press depth: tcp descent since the measured contact onset (> 1 N) | / 15 mm |
    | 13..15 | log of the executed diagonal stiffness, ln(K_ii / 200 N/m) | / ln 15 |
    | 16..18 | executed stiffness correlations K_xy, K_xz, K_yz / √(K_ii K_jj) | |

    With ``segment_samples`` = n > 0 the observation ends with what the sensors saw during
    the segment just executed, at n evenly spaced instants (the last at the decision): the
    force sensor's vector (20 ms mean + noise, in the action's frame, / 40 N) and the tcp's
    progress along the perceived axis since the contact onset (/ 15 mm), 4n entries.

    With ``action={"anchor": "spring", "observe_anchor": True}`` it then ends with the
    sensed-spring controller's state after the decision's update, 6 entries
    (:meth:`~kmpgym.envs.spring_press.SpringPress.observed`: spring sensed or not, ln of its
    estimate, ln of the axial stiffness asked for, the stiff direction in the action's frame).

    The spring and the button travel are not observed. On a tilted or axis-noisy family
    (``kmpgym/PushButtonTiltedReplanSPD-v0``) the observation is ``Box(-1, 1, (25,))``: the
    19 above (the depth measured along the perceived axis), then the perceived axis (19..21)
    and the measured contact force vector (22..24, same filter and noise per component,
    / 40 N).

    ## Rewards

    Per decision (each in ``info``; the sums over an episode equal the one-shot env's terms):

    * ``reward_progress = progress_weight · Δ[min(1, travel/threshold) · min(1, hold/hold time)]``;
    * ``reward_force = −force_penalty_weight · Δ[min(1, max(0, peak − budget) / budget)]``;
    * ``reward_effort = −effort_weight · Σ_segment (tr K / 3) / (steps · 1000 N/m)``;
    * ``reward_success = success_bonus`` on the final step of a success;
    * with ``contact_weight`` > 0 (default 0: no such term),
      ``reward_contact = contact_weight · Δ[min(1, peak / required force)]``: how close the
      peak contact force has come to the (unobserved) required force, a dense signal before
      the cap moves.

    ## Starting State

    A context from ``self.np_random`` (button within ±``position_range`` = 3 cm, required
    force uniform in ``force_range`` = [6, 30] N), a perception error N(0,
    ``position_noise``²) per axis; the prior stiffness runs from rest until the first
    decision.

    ## Episode End

    ``terminated`` after the decision whose segment reaches t = 4 s (11 decisions with the
    defaults) or when the simulation becomes unstable. ``info["is_success"]`` on the final
    step: pressed (travel past the threshold for the hold time) with the peak force within
    the budget min(``safety_force_limit``, required + ``force_margin``).

    ## Tilted, perceived buttons

    ``kmpgym/PushButtonTiltedReplanSPD-v0`` poses this env on the ``tilted`` family of
    :class:`~kmpgym.envs.push_button.PushButtonViaSPDEnv` (axis tilted 10–25°, perceived with
    5 mm and 3°, path planned to the perceived pose, conical guide, side load within 3 N);
    ``-v1`` on ``tilted-task-prior`` (the stiffness prior in the perceived button frame) with
    the action in that frame and c = 0.5. ``reward_side_load`` is potential-based like the
    force term: −side_load_weight · Δ[min(1, max(0, side load − limit) / limit)], the side
    load of the execution so far, judged on the true axis. ``action="diagonal-world"`` or
    ``"diagonal-task"`` is the same env with per-axis gains: ``Box(-1, 1, (4,))`` (offset, 3
    diagonal tangent coordinates at the executed stiffness, diagonal in that frame) and
    every executed K(t) diagonal in that frame; ``"full-task"`` writes the 6 coordinates,
    and the observation reports K and the force vector, in the perceived button frame.

    ## Stiffness over time

    ``family="tilted-over-time"`` (or any family with ``stiffness_input="time"``) indexes the
    stiffness skill by time instead of the path's position. With the position-indexed skill
    an executed K(t) swings by tens of percent between a decision's pin and its via-point of
    the same value (the prior's reference points pull it towards 200 N/m between them), and
    where the path stands still (the press's end and the hold) no via-point can be placed, so
    K relaxes towards the prior. Over time, with ``offset_range=(0.25, 0.25)`` (the via-point
    at the next decision, as the next pin), K stays within ~8 % of a held target, the hold
    included (``tests/test_over_time.py``).

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | ``family`` | ``"fragile"`` | the button world (``ButtonFamily``, as in the one-shot env) |
    | ``action`` | full SPD, world, c = 1, ρ = 1 | ``StiffnessAction`` (as in the one-shot env) |
    | ``decision_period`` | 0.25 | s between decisions (>= 10 control steps) |
    | ``first_decision`` | 1.4 | s; the prior runs alone until then |
    | ``offset_range`` | (0.25, 0.5) | s ahead of now where a decision's via-point goes |
    | ``min_spacing`` | 0.002 | m; no replan where the path moves less |
    | ``pin_covariance`` | 1e-8 | KMP covariance of the pin at the current stiffness |
    | ``force_noise`` | 0.5 | N; σ of the force sensor |
    | ``segment_samples`` | 0 | sensed instants of the last segment in the observation (0–25) |
    | ``success_bonus`` … ``contact_weight`` | 1, 0.3, 1, 0.1, 1, 0 | ``RewardWeights`` |
    | ``mapping`` | ``"cholesky"`` | the prior's SPD → Euclidean map |
    | ``stiffness_length_scale`` | 0.005 | m; KMP length scale of the stiffness skill |
    | ``render_mode``, ``prior``, ``runner`` | None, None, ``"native"`` | as in the one-shot env |

    Other defaults than the one-shot ``kmpgym/PushButtonViaSPD-v0``:

    | argument | one-shot | closed loop | why |
    |---|---|---|---|
    | ``action`` c, ρ | 2.5, 2.0 | 1.0, 1.0 | many decisions per episode: a bounded change each |
    | ``family`` | ``v0`` (fragile id: ``fragile``) | ``fragile`` | posed on the fragile family |

    Every float is
    checked finite and in range at construction (a ``ValueError`` naming it):
    ``decision_period`` in [10 control steps = 0.02 s, 4 s], ``first_decision`` in
    [dt, 4 s − 2 dt], ``0 < offset_range`` low <= high <= 4 s, reward weights >= 0; the
    family's and the action's fields by their own classes.

    ## Bad actions and calls

    A NaN action, or one the core refuses (a via-point whose tangent overflows), ends the
    decision as a failure (``info["failure"]`` says why, the worst force term), as does a
    MuJoCo error during the segment. An action of the wrong size or of complex numbers
    raises (:class:`~kmpgym.ShapeError`, :class:`~kmpgym.InvalidParameterError`);
    ``reset(options=...)`` accepts ``None`` or ``{"context": TaskContext}``; a second thread
    inside ``step``/``reset`` gets a :class:`~kmpgym.ConcurrentUseError`.

    ## Vector env

    ``gymnasium.make_vec("kmpgym/PushButtonReplanSPD-v0", num_envs=N,
    vectorization_mode="vector_entry_point")`` steps N of these envs per call on worker
    threads (:class:`~kmpgym.envs.push_button_vector.PushButtonReplanSPDVectorEnv`); env i
    seeded with s + i equals this env seeded with s + i.

    ## Version History

    * v4 (``kmpgym/PushButtonTiltedReplanSPD-v4``): v3 with the press controller bounded by
      the family (``action={"press": ...}``): springs estimated within 580–3500 N/m (v3:
      300–4000), at most 18 N over the commanded penetration until the spring is sensed, a
      press that senses force but stalls stiffened by 1.5 per decision.
    * v3 (``kmpgym/PushButtonTiltedReplanSPD-v3``): v2 with the action a residual about the
      sensed-spring press controller (``anchor="spring"``, 80 N/m across and 550 N/m along
      until the spring is sensed), c = 0.5.
    * v2 (``kmpgym/PushButtonTiltedReplanSPD-v2``): the stiffness skill over time
      (``family="tilted-over-time"``), each via-point at the next decision
      (``offset_range=(0.25, 0.25)``: a 6-D action), 5 sensed instants of the last segment in
      the observation (45 entries) and the action a residual about R diag(80, 80, 958) Rᵀ
      (``anchor="nominal"``, the blind constant tuned on training contexts), c = 0.5.
    * v1 (tilted only): the stiffness prior and the action in the perceived button frame.
    * v0: initial release; the plan is predicted one segment at a time and
      ``info["stiffness_saturated"]`` (was ``stiffness_clipped``; ``force_limit`` was
      ``force_budget``) counts executed steps (same dynamics). The family and
      action arguments replaced the flat ones (same episodes, bitwise); ``info["via_point"]``
      is absent (not ``None``) at decisions that place none, so vector envs out of phase
      batch it.
    """

    RGB_ARRAY_FROM_FRAMES = False  # rgb_array: the current state

    def __init__(
        self,
        family: ButtonFamily | str | dict[str, Any] | None = None,
        action: StiffnessAction | str | dict[str, Any] | None = None,
        decision_period: float = 0.25,
        first_decision: float = PHASE_TIMES[0],
        offset_range: tuple[float, float] = (0.25, 0.5),
        min_spacing: float = 0.002,
        pin_covariance: float = 1e-8,
        force_noise: float = 0.5,
        segment_samples: int = 0,
        success_bonus: float = 1.0,
        progress_weight: float = 0.3,
        force_penalty_weight: float = 1.0,
        effort_weight: float = 0.1,
        side_load_weight: float = 1.0,
        contact_weight: float = 0.0,
        mapping: str = "cholesky",
        stiffness_length_scale: float = 0.005,
        render_mode: str | None = None,
        prior: PushButtonPrior | None = None,
        runner: str = "native",
    ) -> None:
        check_positive(
            {
                "decision_period": decision_period,
                "pin_covariance": pin_covariance,
                "min_spacing": min_spacing,
                "stiffness_length_scale": stiffness_length_scale,
                "first_decision": first_decision,
            },
            {"force_noise": force_noise},
        )
        self._init_common(
            render_mode,
            RewardWeights(
                success_bonus,
                progress_weight,
                force_penalty_weight,
                effort_weight,
                side_load_weight,
                contact_weight,
            ),
            family,
            "fragile",
            action,
            CLOSED_LOOP_ACTION,
        )
        if prior is not None and not isinstance(prior, PushButtonPrior):
            raise ValueError(f"prior must be a PushButtonPrior or None, got {type(prior).__name__}")
        if not decision_period <= DURATION:
            raise ValueError(f"decision_period must be <= {DURATION} s, got {decision_period}")
        try:
            lo, hi = (float(v) for v in offset_range)
        except (TypeError, ValueError):
            raise ValueError(
                f"offset_range must be two numbers (s), low <= high, got {offset_range!r}"
            ) from None
        if not (0.0 < lo <= hi <= DURATION):
            raise ValueError(
                f"offset_range must be 0 < low <= high <= {DURATION} s, got {offset_range}"
            )
        self.decision_period = float(decision_period)
        self.first_decision = float(first_decision)
        self.offset_range = (float(lo), float(hi))
        self.pin_covariance = float(pin_covariance)
        self.min_spacing = float(min_spacing)
        self.force_noise = float(force_noise)
        if (
            isinstance(segment_samples, bool)
            or not isinstance(segment_samples, (int, np.integer))
            or not 0 <= segment_samples <= MAX_SEGMENT_SAMPLES
        ):
            raise ValueError(
                f"segment_samples must be an integer in [0, {MAX_SEGMENT_SAMPLES}], "
                f"got {segment_samples!r}"
            )
        self.segment_samples = int(segment_samples)
        self._press: SpringPress | None = None
        if self.action.anchor == "spring":
            if not (self.segment_samples and self.observes_axis):
                raise ValueError(
                    'action anchor "spring" senses the spring from the segment\'s samples: it '
                    "needs segment_samples > 0 and a family with a perceived axis (tilted), "
                    f"got segment_samples={self.segment_samples}"
                )
            self._press = self.action.spring_press()
        self.chooses_offset = self.offset_range[1] > self.offset_range[0]
        """Whether the action's first entry places the via-point (else it is always the
        ``offset_range`` value ahead and the action is the tangent alone)."""
        self.task = self._make_task(
            prior
            or PushButtonPrior(mapping=mapping, stiffness_length_scale=stiffness_length_scale),
            runner,
        )
        # The episode's own copy of the stiffness skill: decisions adapt it in place (block by
        # block) and reset clears them; the shared prior is never changed.
        self.skill = self.task.stiffness_skill.copy()
        self.dt = self.task.sim.dt
        self.steps = self.task.prior.steps
        self.period_steps = round(self.decision_period / self.dt)
        if self.period_steps < MIN_DECISION_STEPS:
            raise ValueError(
                f"decision_period must be >= {MIN_DECISION_STEPS} control steps "
                f"({MIN_DECISION_STEPS * self.dt:g} s), got {decision_period} s"
            )
        self.first_step = round(self.first_decision / self.dt)
        if not 1 <= self.first_step <= self.steps - 2:
            raise ValueError(
                f"first_decision must leave one control step before it and a decision after "
                f"it: in [{self.dt:g}, {(self.steps - 2) * self.dt:g}] s, got {first_decision}"
            )
        self.n_decisions = math.ceil((self.steps - self.first_step) / self.period_steps)
        width = int(self.chooses_offset) + self.tangent_width
        self.action_space = spaces.Box(-1.0, 1.0, (width,), dtype=np.float32)
        obs_dim = OBSERVATION_DIM_TILTED if self.observes_axis else OBSERVATION_DIM
        obs_dim += SEGMENT_SAMPLE_WIDTH * self.segment_samples
        obs_dim += ANCHOR_STATE_WIDTH if self.action.observe_anchor else 0
        self.observation_space = spaces.Box(-1.0, 1.0, (obs_dim,), dtype=np.float32)
        self.context = TaskContext()
        self._tcp = self.task.sim.model.site("tcp").id
        self._jacp = np.zeros((3, self.task.sim.model.nv))
        self._reset_episode_state()

    def _reset_episode_state(self) -> None:
        self._execution: Execution | None = None
        self._perception = Perception(np.asarray(self.context.button_pos), np.eye(3)[2])
        self._frame = np.eye(3)
        self._step_index = 0
        self._plan = np.zeros((0, 3, 3))
        self._v_d = np.zeros((0, 3))
        self._k_now = np.eye(3) * NOMINAL_STIFFNESS
        self._potential = {"progress": 0.0, "force": 0.0, "side_load": 0.0, "contact": 0.0}
        self._sensing = ContactSensing(self.task.side_load_rule)
        self._stiffness_sum = 0.0
        self._effort_paid = 0.0
        self._saturated = 0
        self._decisions = 0
        self._frames: list[NDArray[np.uint8]] = []
        self._last_segment = (0, 0)
        self._sensed_segment = (np.zeros((0, 3)), np.zeros(0))

    # -- helpers ---------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Seconds executed so far."""
        return self._step_index * self.dt

    @property
    def needs_reset(self) -> bool:
        """True before the first ``reset`` and after an episode ended."""
        return self._execution is None or self._step_index >= self.steps

    @property
    def executed_stiffness(self) -> F64:
        """K (N/m, world axes) executed at the last control step (a copy)."""
        return np.array(self._k_now)

    @property
    def tcp_position(self) -> F64:
        """The tcp's position now (m, world; a copy): what the robot's kinematics give."""
        return np.array(self.task.sim.data.site_xpos[self._tcp])

    @property
    def contact_onset(self) -> F64 | None:
        """The tcp position where the measured force first exceeded
        ``CONTACT_FORCE_THRESHOLD`` (``None`` before the sensed contact)."""
        onset = self._sensing.onset
        return None if onset is None else np.array(onset)

    @property
    def force_limit(self) -> float:
        """The peak force (N) a success may reach in this context."""
        return self.task.force_limit

    def _run_until(self, stop: int) -> None:
        """Executes the plan from the current step to ``stop`` (exclusive)."""
        assert self._execution is not None
        start = self._step_index
        stop = min(stop, self.steps)
        if stop <= start:
            return
        self._extend_plan(stop - start)
        p_d = self.task.desired_path
        rows = self._plan[: stop - start]
        v_d = self._v_d[start:stop]
        self._execution.run(p_d[start:stop], v_d, rows, spd_checked=True)  # saturated: SPD
        self._stiffness_sum += float(np.trace(rows, axis1=1, axis2=2).sum() / 3.0)
        self._plan = self._plan[stop - start :]
        self._k_now = rows[-1].copy()
        self._step_index = stop
        self._sensing.update(self._execution, start)

    def _extend_plan(self, rows: int) -> None:
        """Predicts the plan (saturated to the range) up to ``rows`` steps ahead of now. Only
        what the next segment executes is predicted: a replan discards the rest, and until
        one the skill is unchanged, so a later extension equals one prediction of it all."""
        begin = self._step_index + len(self._plan)
        stop = min(self.steps, self._step_index + rows)
        if begin >= stop:
            return
        more, saturated = self.skill.predict_saturated(
            self.task.stiffness_queries[begin:stop], *self.stiffness_range
        )
        more = self.task.from_prior_frame(more)
        if self.action.diagonal:
            more = self.action.project(more, self._frame)
        self._plan = np.concatenate([self._plan, more]) if len(self._plan) else more
        self._saturated += saturated

    def observe(self) -> F32:
        """The sensed observation (see Observation Space). It draws the sensor noise, and with
        ``anchor="spring"`` it updates the controller from the segment it reports: ``reset``
        and ``step`` call it once per decision."""
        sim = self.task.sim
        data = sim.data
        i = min(max(self._step_index - 1, 0), self.steps - 1)
        p = data.site_xpos[self._tcp].copy()
        mujoco.mj_jacSite(sim.model, data, self._jacp, None, self._tcp)
        v = self._jacp @ data.qvel
        perceived = self._perception.position - NOMINAL_BUTTON_POS
        sensed = self._sensing
        force = sensed.force
        if self.force_noise:
            force += float(self.np_random.normal(0.0, self.force_noise))
        # Depth along the perceived axis (vertical for the v0 family: the descent in z).
        axis = self._perception.axis
        depth = 0.0 if sensed.onset is None else float((sensed.onset - p) @ axis)
        # The executed stiffness (and below the force vector) in the action's frame.
        r = self._frame
        k = self.action.observed(self._k_now, r)
        diag = np.clip(np.diag(k), 1e-9, None)
        corr = np.array([k[0, 1], k[0, 2], k[1, 2]]) / np.sqrt(
            np.array([diag[0] * diag[1], diag[0] * diag[2], diag[1] * diag[2]])
        )
        parts: list[Any] = [
            perceived / self.position_range,
            [2.0 * self.time / DURATION - 1.0],
            (self.task.desired_path[i] - p) / 0.03,
            v / 0.2,
            [force / 40.0, sensed.peak / 40.0, depth / 0.015],
            np.log(diag / NOMINAL_STIFFNESS) / LOG_STIFFNESS_SCALE,
            corr,
        ]
        if self.observes_axis:
            vector = sensed.force_vector
            if self.force_noise:
                vector = vector + self.np_random.normal(0.0, self.force_noise, 3)
            parts += [axis, r.T @ np.asarray(vector) / 40.0]
        if self.segment_samples:
            parts.append(self._segment_history(axis, r))
            if self._press is not None:
                vectors, progress = self._sensed_segment
                self._press.update(
                    progress,
                    vectors @ axis,
                    p,
                    axis,
                    self.task.desired_path[-1],
                    self.segment_samples,
                )
        if self.action.observe_anchor:  # after the update: what the next base is built from
            assert self._press is not None
            parts.append(self._press.observed(axis, r))
        obs = np.concatenate(parts)
        obs[np.isnan(obs)] = 0.0  # ±inf is clipped to ±1 below
        return np.clip(obs, -1.0, 1.0, out=obs).astype(np.float32)

    def _segment_history(self, axis: F64, frame: F64) -> F64:
        """At ``segment_samples`` evenly spaced instants of the last segment (the last at
        the decision): the force sensor's vector (20 ms mean + noise, in the action's frame,
        / 40 N) and the tcp's progress along the perceived axis since the contact onset
        (/ 15 mm). What a 500 Hz wrist sensor and the kinematics give between decisions."""
        assert self._execution is not None
        start, _ = self._last_segment
        rows = self._execution.recorded_since(start)
        force, p = rows["contact_force"], rows["p"]
        onset = self._sensing.onset
        n = self.segment_samples
        out = np.zeros((n, SEGMENT_SAMPLE_WIDTH))
        vectors, progress = np.zeros((n, 3)), np.zeros(n)
        if len(force) == 0:  # the segment never ran (its action was refused): nothing sensed
            self._sensed_segment = (vectors, progress)
            return out.ravel()
        for j in range(n):
            i = max(0, min(len(force) - 1, round((j + 1) * len(force) / n) - 1))
            vector = force[max(0, i - FORCE_FILTER_STEPS + 1) : i + 1].mean(axis=0)
            if self.force_noise:
                vector = vector + self.np_random.normal(0.0, self.force_noise, 3)
            vectors[j] = vector
            progress[j] = 0.0 if onset is None else float((onset - p[i]) @ axis)
            out[j, :3] = frame.T @ vector / 40.0
            out[j, 3] = progress[j] / 0.015
        self._sensed_segment = (vectors, progress)
        return out.ravel()

    @property
    def press_controller(self) -> SpringPress | None:
        """The sensed-spring controller a zero action executes (``anchor="spring"``; ``None``
        for every other anchor). The env updates it once per decision; analyses may read it,
        or tell it the truth (:attr:`SpringPress.told_spring`) after ``reset``."""
        return self._press

    @property
    def sensed_segment(self) -> tuple[F64, F64]:
        """What the observation's segment samples report, unscaled and unclipped (copies):
        the force vectors (world, N, noise included) and the tcp's progress along the
        perceived axis since the contact onset (m), at the ``segment_samples`` instants."""
        vectors, progress = self._sensed_segment
        return vectors.copy(), progress.copy()

    def via_point(self, action: F32 | NDArray[np.float64]) -> tuple[int, F64]:
        """Decodes an action: the step index of the via-point and its stiffness (SPD by
        construction); a ``ValueError`` for an action that is not all finite (a
        :class:`ShapeError` for one of the wrong size)."""
        a = action_array(action, self.action_space)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {self.action_space.shape} finite numbers")
        a = np.clip(a, -1.0, 1.0)
        lo, hi = self.offset_range
        if self.chooses_offset:
            offset, tangent = lo + 0.5 * (a[0] + 1.0) * (hi - lo), a[1:]
        else:
            offset, tangent = lo, a
        ahead = min(max(1, round(offset / self.dt)), self.steps - self._step_index - 1)
        via = self._step_index + ahead
        base = self.decode_base(via)
        return via, self.action.decode(base, tangent, self._frame)

    def decode_base(self, via_step: int | None = None) -> F64:
        """The stiffness P (N/m, world axes) a via-point's tangent at ``via_step`` is decoded
        at, by the action's ``anchor`` (only ``prior`` depends on the via-point's step)."""
        if self.action.anchor == "executed":
            # At the executed stiffness, not at the plan there (which relaxes towards the
            # prior beyond the last via-point): a zero tangent holds the current stiffness.
            return np.array(self._k_now)
        if self.action.anchor == "nominal":
            return self.action.nominal(self._perception.axis)
        if self.action.anchor == "spring":  # the sensed-spring controller's target
            assert self._press is not None
            return self.action.project(self._press.target(self._perception.axis), self._frame)
        # The prior's K at the via-point's input (the episode's skill before replans).
        if via_step is None:
            raise ValueError('decode_base needs the via-point\'s step for anchor "prior"')
        prior = self.task.stiffness_skill.predict(self.task.stiffness_queries[[via_step]])
        return self.action.project(self.task.from_prior_frame(prior)[0], self._frame)

    def replan(self, via_step: int, via_stiffness: F64) -> bool:
        """Adds the pin (current stiffness at the current input) and the via-point to the
        skill (one block); the plan is then predicted segment by segment from the adapted
        skill. False (the plan kept) where the path is within ``min_spacing`` of standing
        still (a position-indexed skill; one indexed by time has no such place)."""
        p_d = self.task.desired_path
        now = self._step_index - 1
        by_position = self.task.stiffness_input == "position"
        if by_position and np.linalg.norm(p_d[via_step] - p_d[now]) < self.min_spacing:
            # The path (the skill's input) barely moves: a stiffness there is one value, and
            # two tight points that disagree at almost one input would make the KMP ring.
            return False
        self.skill.adapt(
            self.task.stiffness_queries[[now, via_step]],
            self.task.to_prior_frame(np.stack([self._k_now, via_stiffness])),
            np.stack([np.eye(6) * self.pin_covariance, np.eye(6) * self.action.via_covariance]),
        )
        self._plan = np.zeros((0, 3, 3))
        return True

    # -- Gymnasium API ---------------------------------------------------------------------

    def _reset(self, options: dict[str, Any] | None) -> tuple[F32, dict[str, Any]]:
        self.context, perception = self.draw_episode(options)
        self._reset_episode_state()
        self._perception = perception
        self._frame = self.action_rotation()
        if self._press is not None:
            self._press.reset()
        self.skill.clear_adaptation()
        p_d = self.task.desired_path
        self._v_d = desired_velocity(p_d, self.dt)
        # Traces are kept on purpose: the force sensor and the contact onset read them.
        self._execution = self.task.sim.begin(p_d[0], record=True)
        self._run_until(self.first_step)
        self._last_segment = (0, self.first_step)
        return self.observe(), {"required_force": self.context.required_force}

    def _step(
        self, action: F32 | NDArray[np.float64]
    ) -> tuple[F32, float, bool, bool, dict[str, Any]]:
        if self._execution is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._step_index >= self.steps:
            raise gym.error.ResetNeeded("the episode has ended: call reset()")
        failure: str | None = None
        via: dict[str, Any] | None = None
        start = self._step_index
        action = action_array(action, self.action_space)  # wrong size or complex: raised
        try:
            via_step, via_k = self.via_point(action)
            if self.replan(via_step, via_k):
                via = {"phase": via_step / (self.steps - 1), "stiffness": via_k.tolist()}
        except (ValueError, KmpgymError) as e:  # NaN, or what the core refuses: report
            failure = f"action: {e}" if not isinstance(e, KmpgymError) else f"replan: {e}"
        if failure is None:
            try:
                self._run_until(start + self.period_steps)
            except KmpgymError as e:  # e.g. a MuJoCo error: the episode ends as a failure
                failure = f"execution: {e}"
        self._decisions += 1
        state = self._execution.state()
        progress, over = self.task.press_scores(state)
        if failure is not None:
            state = state.with_failure(failure)
            over = 1.0  # an action that cannot be executed ends with the worst force term
        terminated = self._step_index >= self.steps or state.failure is not None
        # The first decision also pays for the steps before it.
        segment_effort = self._stiffness_sum - self._effort_paid
        self._effort_paid = self._stiffness_sum
        side = self.task.side_load_score(self._sensing.side_load)
        if failure is not None:
            side = 1.0
        side_load = self._sensing.side_load
        success = bool(
            terminated and state.failure is None and self.task.is_success(state, side_load)
        )
        terms = {
            "reward_success": self.success_bonus * float(success),
            "reward_progress": self.progress_weight * (progress - self._potential["progress"]),
            "reward_force": -self.force_penalty_weight * (over - self._potential["force"]),
            "reward_effort": -self.effort_weight * segment_effort / (self.steps * 1000.0),
        }
        if self.task.judges_side_load:
            terms["reward_side_load"] = -self.side_load_weight * (
                side - self._potential["side_load"]
            )
        # How close the peak contact force came to the required force (privileged: the
        # reward may know the spring, the observation does not).
        contact = min(1.0, state.peak_force / self.context.required_force)
        if not math.isfinite(contact):  # a failed execution: no change of the potential
            contact = self._potential["contact"]
        if self.contact_weight > 0:
            terms["reward_contact"] = self.contact_weight * (contact - self._potential["contact"])
        self._potential = {
            "progress": progress,
            "force": over,
            "side_load": side,
            "contact": contact,
        }
        reward = float(sum(terms.values()))
        self._frames = []
        info: dict[str, Any] = {
            **terms,
            "time": self.time,
            "decision": self._decisions,
            "stiffness": self._k_now.tolist(),
            "measured_force": self._sensing.force,
            **self.state_info(state),
            "force_limit": self.force_limit,
            "knots": self.skill.n_added,
        }
        if via is not None:  # absent, not None, where no via-point was placed (one schema)
            info["via_point"] = via
        if self.task.judges_side_load:
            info["side_load"] = self._sensing.side_load
        if terminated:
            info["is_success"] = success
            info["mean_stiffness"] = self._stiffness_sum / max(self._step_index, 1)
            info["stiffness_saturated"] = self._saturated / self.steps
        # The segment just executed (a failed episode is over too), before the observation
        # reads its history.
        self._last_segment = (start, self.steps if terminated else self._step_index)
        obs = self.observe()
        if terminated:
            self._step_index = self.steps
        return obs, reward, terminated, False, info

    # -- rendering -------------------------------------------------------------------------

    def attempt(self) -> Attempt | None:
        """The execution so far, scored as if the episode ended now (with its traces;
        ``None`` before the first ``reset``)."""
        if self._execution is None:
            return None
        state = self._execution.state()
        return Attempt(
            state,
            self.task.is_success(state, self._sensing.side_load),
            self._saturated / self.steps,
            self._stiffness_sum / max(self._step_index, 1),
            self._sensing.side_load,
            self._execution.traces(),
        )

    def _recent_frames(self) -> list[NDArray[np.uint8]]:
        """The frames of the segment the last step executed."""
        if self._frames or self._execution is None:
            return self._frames
        from kmpgym.render import render_frames

        traces = self._execution.traces()
        start, _ = self._last_segment
        if traces is not None:
            self._frames = render_frames(
                self.task.sim.model, traces, self.metadata["render_fps"], since=start * self.dt
            )
        return self._frames
