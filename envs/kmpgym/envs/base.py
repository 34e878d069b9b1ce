"""What the push-button environments share: the reward weights, the context distribution,
metadata, rendering, the single-caller guard and the info keys of an outcome."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from kmpgym import spd
from kmpgym.envs.checks import SingleCaller, check_ranges
from kmpgym.pushbutton.task import (
    FORCE_RANGE,
    POSITION_RANGE,
    Perception,
    PushButtonTask,
    check_tilt_range,
    episode_context,
    sample_context,
)
from kmpgym.sim.episode import Outcome
from kmpgym.sim.scene import ConeGuide, TaskContext, rotation_from_z

F32 = NDArray[np.float32]


@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward terms (each term is reported in ``info``); finite and >= 0."""

    success_bonus: float = 1.0
    progress_weight: float = 0.3
    force_penalty_weight: float = 1.0
    effort_weight: float = 0.1
    side_load_weight: float = 1.0
    """Weight of ``reward_side_load`` (only families with a ``lateral_force_limit`` have it)."""

    def __post_init__(self) -> None:
        for name in (
            "success_bonus",
            "progress_weight",
            "force_penalty_weight",
            "effort_weight",
            "side_load_weight",
        ):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class ContextDistribution:
    """Where random contexts come from: the button within ±``position_range`` (m) of the
    nominal position along x, y and z, the required force uniform in ``force_range`` (N).
    The envs sample their episodes from it, and ``agents.common.evaluation_contexts`` draws
    the evaluation contexts of an env from the same one."""

    position_range: float = POSITION_RANGE
    force_range: tuple[float, float] = FORCE_RANGE
    tilt_range: tuple[float, float] = (0.0, 0.0)
    """deg: the axis is tilted by a uniform angle in it (vertical buttons by default)."""

    def __post_init__(self) -> None:
        position, force = check_ranges(self.position_range, self.force_range)
        object.__setattr__(self, "position_range", position)
        object.__setattr__(self, "force_range", force)
        object.__setattr__(self, "tilt_range", check_tilt_range(self.tilt_range))

    def sample(self, rng: np.random.Generator) -> TaskContext:
        return sample_context(
            rng,
            position_range=self.position_range,
            force_range=self.force_range,
            tilt_range=self.tilt_range,
        )


def as_guide(guide: ConeGuide | dict[str, Any] | None) -> ConeGuide | None:
    """An env's ``guide`` argument as a :class:`ConeGuide`: one, a dict of its fields (JSON
    env kwargs; ``{}`` is the default guide) or ``None`` (a flat cap)."""
    if not isinstance(guide, dict):
        return guide
    try:
        return ConeGuide(**guide)
    except TypeError as e:
        raise ValueError(f"guide: {e} (the fields of kmpgym.sim.scene.ConeGuide)") from None


ACTION_FRAMES = ("world", "perceived")


@dataclass(frozen=True)
class ButtonFamily:
    """The tilted, perceived button family's settings, shared by the one-shot and the
    closed-loop env (the defaults are the vertical, flat-capped family of the v0 ids).

    ``axis_noise`` (deg, >= 0): σ of the perceived axis; ``guide``: the cap's
    :class:`~kmpgym.sim.scene.ConeGuide` (or a dict of its fields; ``None``: a flat cap);
    ``lateral_force_limit`` (N): success also needs the side load within it;
    ``plan_to_perceived``: the path goes to the perceived seat and axis, not the true ones;
    ``stiffness_structure``: ``"full"`` SPD or ``"diagonal"`` per-axis gains;
    ``action_frame``: the frame the via-points' tangent coordinates are written in,
    ``"world"`` or ``"perceived"`` (the perceived button frame: +z along the perceived axis,
    as in task-frame impedance control; full SPD only). ``lateral_force_limit`` and
    ``stiffness_structure`` are checked where they act, by
    :class:`~kmpgym.pushbutton.task.PushButtonTask`.
    """

    axis_noise: float = 0.0
    guide: ConeGuide | None = None
    lateral_force_limit: float | None = None
    plan_to_perceived: bool = False
    stiffness_structure: str = "full"
    action_frame: str = "world"

    def __post_init__(self) -> None:
        noise = float(self.axis_noise)
        if not (math.isfinite(noise) and 0.0 <= noise <= 30.0):
            raise ValueError(f"axis_noise must be in [0, 30] deg, got {self.axis_noise!r}")
        object.__setattr__(self, "axis_noise", noise)
        if self.guide is not None and not isinstance(self.guide, ConeGuide):
            raise ValueError(f"guide must be a ConeGuide or None, got {type(self.guide).__name__}")
        if self.action_frame not in ACTION_FRAMES:
            raise ValueError(
                f"action_frame must be one of {ACTION_FRAMES}, got {self.action_frame!r}"
            )
        if self.action_frame != "world" and self.stiffness_structure == "diagonal":
            raise ValueError(
                "per-axis gains are gains along the world axes: stiffness_structure='diagonal' "
                "needs action_frame='world'"
            )

    @property
    def diagonal(self) -> bool:
        return self.stiffness_structure == "diagonal"


class PushButtonEnvBase(gym.Env[F32, F32]):
    """The common part of the one-shot and the closed-loop env (not registered itself)."""

    metadata: dict[str, Any] = {  # noqa: RUF012  (Gymnasium's own convention)
        "render_modes": ["rgb_array", "rgb_array_list"],
        "render_fps": 30,
    }
    RGB_ARRAY_FROM_FRAMES = True
    """``rgb_array`` shows the last frame of the recent frames (else the current state)."""

    task: PushButtonTask
    context: TaskContext

    position_noise: float
    _perception: Perception

    def _init_common(
        self,
        render_mode: str | None,
        weights: RewardWeights,
        contexts: ContextDistribution,
        family: ButtonFamily | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.weights = weights
        self.success_bonus = weights.success_bonus
        self.progress_weight = weights.progress_weight
        self.force_penalty_weight = weights.force_penalty_weight
        self.effort_weight = weights.effort_weight
        self.side_load_weight = weights.side_load_weight
        self.contexts = contexts
        self.position_range, self.force_range = contexts.position_range, contexts.force_range
        self.family = family or ButtonFamily()
        self._single_caller = SingleCaller()

    # -- the button family -----------------------------------------------------------------

    @property
    def observes_axis(self) -> bool:
        """Whether the perceived axis is observed (tilted or axis-noisy families)."""
        return self.contexts.tilt_range[1] > 0.0 or self.family.axis_noise > 0.0

    @property
    def tangent_width(self) -> int:
        """Tangent coordinates per via-point in the action: 6 (full SPD) or 3 (diagonal)."""
        return 3 if self.family.diagonal else 6

    def action_rotation(self) -> NDArray[np.float64]:
        """R of the frame the action is written in: the identity (world axes) or, with
        ``action_frame="perceived"``, the perceived button frame (+z onto the perceived
        axis)."""
        if self.family.action_frame == "world":
            return np.eye(3)
        return rotation_from_z(np.asarray(self._perception.axis))

    def tangent(self, coordinates: NDArray[np.float64]) -> NDArray[np.float64]:
        """The 6 Mandel tangent coordinates (world frame, diagonal first) of an action's
        via-point. Per-axis gains: the off-diagonal ones are 0, so a diagonal base stays
        diagonal. In the perceived frame: S_world = R S Rᵀ (a rotation keeps the eigenvalues
        of S, so the same bound on them holds)."""
        if self.family.diagonal:
            return np.concatenate([coordinates, np.zeros(3)])
        if self.family.action_frame == "world":
            return coordinates
        r = self.action_rotation()
        return np.asarray(spd.mandel(r @ spd.unmandel(coordinates) @ r.T))

    def family_task_kwargs(self) -> dict[str, Any]:
        """The :class:`PushButtonTask` arguments of the button family."""
        f = self.family
        return {
            "guide": f.guide,
            "lateral_force_limit": f.lateral_force_limit,
            "stiffness_structure": f.stiffness_structure,
        }

    def draw_episode(self, options: dict[str, Any] | None) -> tuple[TaskContext, Perception]:
        """The episode's context and perception (from ``self.np_random``), with the task moved
        to it and its path planned to the perceived pose where the family says so."""
        context, perception = episode_context(
            self.np_random,
            options,
            self.position_range,
            self.force_range,
            self.position_noise,
            self.contexts.tilt_range,
            self.family.axis_noise,
        )
        self.task.set_context(context, perception if self.family.plan_to_perceived else None)
        return context, perception

    def outcome_info(self, outcome: Outcome) -> dict[str, Any]:
        """The ``info`` entries both envs report for an execution (so far)."""
        return {
            "peak_force": outcome.peak_force,
            "travel": outcome.max_travel,
            "hold_time": outcome.hold_time,
            "pressed": outcome.pressed,
            "failure": outcome.failure,
            "required_force": self.context.required_force,
        }

    # -- rendering -------------------------------------------------------------------------

    def _recent_frames(self) -> list[NDArray[np.uint8]]:
        """The frames of what the last call executed (rendered lazily)."""
        raise NotImplementedError

    def render(self) -> Any:
        """``rgb_array``: one frame; ``rgb_array_list``: every frame of what the last call
        executed at ``render_fps`` (the current state alone before any)."""
        if self.render_mode not in self.metadata["render_modes"]:
            return None
        as_list = self.render_mode == "rgb_array_list"
        frames = self._recent_frames() if as_list or self.RGB_ARRAY_FROM_FRAMES else []
        if not frames:
            from kmpgym.render import render_state

            frames = [render_state(self.task.sim.model, self.task.sim.data)]
        return list(frames) if as_list else frames[-1]

    @property
    def frames(self) -> list[NDArray[np.uint8]]:
        """Frames of what the last call executed (in order, at ``render_fps``;
        ``kmpgym.wrappers.RecordVideo`` strings them into one video per episode)."""
        if self.render_mode is None:
            return []
        return list(self._recent_frames())
