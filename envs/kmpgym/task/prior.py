"""The learned prior of the push-button task and its adaptation (paper, section 6.4).

* a trajectory skill, time → tcp position, adapted with via/end-points when the context
  moves the button, so that the path still reaches it;
* a stiffness skill, tcp position → 3×3 stiffness (Cholesky mapping as in the paper, the
  Riemannian one selectable), queried at the desired position p_d(t) of every control step
  and adapted with via-SPD points;
* the same stiffness learned over time instead (``stiffness_over_time``): where the path
  stands still (the press's end and the hold) a position-indexed profile is one value, a
  time-indexed one can still change, so a closed loop can set the hold's stiffness.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kmpgym import SpdSkill, TrajectorySkill
from kmpgym.sim.scene import TIMESTEP, TaskContext, rotation_from_z
from kmpgym.task.demonstrations import (
    DURATION,
    PHASE_TIMES,
    Demonstrations,
    load_demos,
)

F64 = NDArray[np.float64]


def spd_vector_dim(m: int) -> int:
    """n = m(m+1)/2, the length of the Euclidean vector of an m×m SPD matrix (6 for 3×3)."""
    return m * (m + 1) // 2


PATH_POINT_COVARIANCE = 1e-8
"""Covariance (m²) of the points that move the path to a new button: tight."""
PATH_POINT_SPACING = 0.1
"""Seconds between those points."""
PATH_LENGTH_SCALE = 0.25
"""Kernel length scale (s) of the trajectory skill: adaptations bend the path smoothly."""
PATH_OUTPUT_NOISE = 1e-4
"""Variance (m²) added to the trajectory GMR, for the same reason as for the stiffness."""
STIFFNESS_LENGTH_SCALE = 0.025
"""Kernel length scale (m) of the stiffness skill over positions: a via-SPD point shapes the
profile over a few centimetres of path, not just at its own input."""
STIFFNESS_TIME_SCALE = 0.25
"""Kernel length scale (s) of the stiffness skill over time: one decision period of the
closed loop (0.25 s). A pin and a via-point one period apart are then followed within ~8 %
between them (a 0.1 s scale sagged to the prior's 200 N/m in between, a 0.35 s one rang)."""
STIFFNESS_INPUTS = ("position", "time")
"""What the stiffness skill is indexed by: the desired position (the paper's) or time."""
STIFFNESS_OUTPUT_NOISE = 30.0
"""Variance added to the stiffness GMR (Cholesky units, √(N/m)²): the demonstrated stiffness
is constant, so GMR alone would leave the prior no freedom to follow a via-point."""


@dataclass(frozen=True)
class ViaPoint:
    """A desired stiffness at a phase of the execution.

    ``phase`` ∈ [0, 1] is the fraction of the episode; the via-point sits at the desired
    position p_d(phase · duration), the stiffness skill's input. ``covariance`` is the
    Euclidean (Cholesky- or tangent-space) covariance of the point, a scalar times identity.
    """

    phase: float
    stiffness: F64
    covariance: float = 1e-6

    def __post_init__(self) -> None:
        if not 0.0 <= self.phase <= 1.0:
            raise ValueError(f"phase must be in [0, 1], got {self.phase}")
        if not self.covariance > 0:
            raise ValueError(f"covariance must be positive, got {self.covariance}")


class PushButtonPrior:
    """Trajectory and stiffness skills learned from the demonstrations.

    Parameters
    ----------
    demos
        Demonstrations; the shipped set by default.
    mapping
        ``"cholesky"`` (the paper's choice for this task) or ``"riemannian"``.
    n_components
        Gaussians of both GMMs (the paper uses five).
    seed
        Seed of the GMM initialisation.
    stiffness_length_scale
        Kernel length scale (m) of the stiffness skill over positions (default
        ``STIFFNESS_LENGTH_SCALE``); replanning during the press needs a shorter one.
    stiffness_time_scale
        Kernel length scale (s) of :attr:`stiffness_over_time` (``STIFFNESS_TIME_SCALE``).
    """

    def __init__(
        self,
        demos: Demonstrations | None = None,
        mapping: str = "cholesky",
        n_components: int = 5,
        seed: int = 0,
        timestep: float = TIMESTEP,
        stiffness_length_scale: float = STIFFNESS_LENGTH_SCALE,
        stiffness_time_scale: float = STIFFNESS_TIME_SCALE,
    ) -> None:
        for name, value in (
            ("stiffness_length_scale", stiffness_length_scale),
            ("stiffness_time_scale", stiffness_time_scale),
        ):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        self.demos = demos if demos is not None else load_demos()
        self.mapping = mapping
        self.timestep = timestep
        self.time = (np.arange(round(DURATION / timestep)) + 1) * timestep
        t = self.demos.time[..., None]
        self.trajectory = TrajectorySkill.learn(
            t,
            self.demos.position,
            n_components=n_components,
            seed=seed,
            r=1.0 / (2.0 * PATH_LENGTH_SCALE**2),
            output_noise=PATH_OUTPUT_NOISE,
        )
        self.stiffness = SpdSkill.learn(
            self.demos.position,
            self.demos.stiffness,
            mapping=mapping,
            n_components=n_components,
            seed=seed,
            r=1.0 / (2.0 * stiffness_length_scale**2),
            output_noise=STIFFNESS_OUTPUT_NOISE,
        )
        self.nominal_button = np.asarray(self.demos.button_pos, float)
        self._n_components, self._seed = n_components, seed
        self.stiffness_time_scale = float(stiffness_time_scale)
        self._over_time: SpdSkill | None = None

    @property
    def stiffness_over_time(self) -> SpdSkill:
        """The stiffness skill over time, t → K (learned on first use, then kept): the same
        demonstrations, GMM and output noise as :attr:`stiffness`, the input the time of each
        sample instead of its position, queried at :attr:`time`."""
        if self._over_time is None:
            self._over_time = SpdSkill.learn(
                self.demos.time[..., None],
                self.demos.stiffness,
                r=1.0 / (2.0 * self.stiffness_time_scale**2),
                output_noise=STIFFNESS_OUTPUT_NOISE,
                mapping=self.mapping,
                n_components=self._n_components,
                seed=self._seed,
            )
        return self._over_time

    def stiffness_skill(self, indexed_by: str = "position") -> SpdSkill:
        """:attr:`stiffness` (``"position"``) or :attr:`stiffness_over_time` (``"time"``)."""
        if indexed_by not in STIFFNESS_INPUTS:
            raise ValueError(f"indexed_by must be one of {STIFFNESS_INPUTS}, got {indexed_by!r}")
        return self.stiffness if indexed_by == "position" else self.stiffness_over_time

    @property
    def steps(self) -> int:
        return len(self.time)

    def desired_path(self, context: TaskContext) -> F64:
        """p_d(t) at every control step, [S, 3], adapted to the context's button (its seat
        and axis)."""
        return self.desired_path_to(context.button_pos, context.axis)

    def desired_path_to(
        self,
        button_pos: tuple[float, float, float] | F64,
        axis: tuple[float, float, float] | F64 = (0.0, 0.0, 1.0),
    ) -> F64:
        """p_d(t), [S, 3], to a button seated at ``button_pos`` whose axis is ``axis`` (a
        perceived pose, or a context's true one).

        The pressing part of the path (from the approach point on) moves rigidly with the
        button and turns with its axis (the shortest rotation of +z onto it), so the approach
        and the press run along the axis; the part before deforms smoothly towards it.
        """
        pos = np.asarray(button_pos, float)
        n = np.asarray(axis, float)
        n = n / np.linalg.norm(n)
        shift = pos - self.nominal_button
        queries = self.time[:, None]
        if not np.any(np.abs(shift) > 1e-9) and n[2] > 1.0 - 1e-12:
            return self.trajectory.predict(queries)
        times = np.arange(PHASE_TIMES[0], DURATION + 1e-9, PATH_POINT_SPACING)[:, None]
        rotation = rotation_from_z(n)
        points = (self.trajectory.predict(times) - self.nominal_button) @ rotation.T + pos
        return self.trajectory.predict_adapted(
            times, points, queries, covariances=PATH_POINT_COVARIANCE
        )

    def input_at(self, phase: float, p_d: F64) -> F64:
        """The stiffness skill's input at ``phase`` of ``p_d`` (the path's positions, or
        the times of a time-indexed skill)."""
        i = round(float(np.clip(phase, 0.0, 1.0)) * (len(p_d) - 1))
        return np.asarray(p_d[i])

    def _points(self, p_d: F64, via_points: Sequence[ViaPoint]) -> dict[str, F64]:
        n = spd_vector_dim(self.stiffness.matrix_dim)
        return {
            "inputs": np.stack([self.input_at(v.phase, p_d) for v in via_points]),
            "spd": np.stack([np.asarray(v.stiffness, float) for v in via_points]),
            "covariances": np.stack([np.eye(n) * v.covariance for v in via_points]),
        }

    def stiffness_profile(
        self, p_d: F64, via_points: Sequence[ViaPoint] = (), skill: SpdSkill | None = None
    ) -> F64:
        """K(t) = stiffness skill at p_d(t), [S, 3, 3], adapted to ``via_points`` (each K(t)
        checked SPD; the skill itself is not changed). ``skill`` (default :attr:`stiffness`)
        is queried at the rows of ``p_d``: positions, or times for
        :attr:`stiffness_over_time`."""
        skill = self.stiffness if skill is None else skill
        if not via_points:
            return skill.predict(p_d)
        points = self._points(p_d, via_points)
        return skill.predict_adapted(
            points["inputs"], points["spd"], p_d, covariances=points["covariances"]
        )

    def saturated_stiffness_profile(
        self,
        p_d: F64,
        via_points: Sequence[ViaPoint],
        low: float,
        high: float,
        skill: SpdSkill | None = None,
    ) -> tuple[F64, float]:
        """The profile of :meth:`stiffness_profile` with the eigenvalues of every K(t)
        saturated to [low, high] N/m (SPD by construction: the saturation runs where the SPD
        check would, one eigen-decomposition per step); returns it and the fraction of steps
        that needed it."""
        skill = self.stiffness if skill is None else skill
        points = self._points(p_d, via_points) if via_points else {}
        profile, saturated = skill.predict_saturated(p_d, low, high, **points)
        return profile, saturated / len(p_d)
