"""What the push-button environments share: the reward weights, the button family and the
stiffness action (:mod:`~kmpgym.envs.families`, :mod:`~kmpgym.envs.actions`), metadata,
rendering, the single-caller guard and the info keys of an execution state."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from kmpgym._spdkmp import ExecutionState
from kmpgym.envs.actions import StiffnessAction, as_action
from kmpgym.envs.checks import SingleCaller, check_reset_options
from kmpgym.envs.families import ButtonFamily, ContextDistribution, as_family, as_guide
from kmpgym.sim.scene import TaskContext
from kmpgym.task.attempts import Perception, PushButtonTask, episode_context

__all__ = [
    "ButtonFamily",
    "ContextDistribution",
    "PushButtonEnvBase",
    "RewardWeights",
    "StiffnessAction",
    "as_guide",
]

F32 = NDArray[np.float32]


MAX_REWARD_WEIGHT = 1e6
"""The largest reward weight an env accepts (every term is bounded by its weight)."""


@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward terms (each term is reported in ``info``); finite and >= 0."""

    success_bonus: float = 1.0
    progress_weight: float = 0.3
    force_penalty_weight: float = 1.0
    effort_weight: float = 0.1
    side_load_weight: float = 1.0
    """Weight of ``reward_side_load`` (only families with a ``lateral_force_limit`` have it)."""
    contact_weight: float = 0.0
    """Weight of ``reward_contact`` (closed loop; the term exists only when it is > 0)."""

    def __post_init__(self) -> None:
        for name in (
            "success_bonus",
            "progress_weight",
            "force_penalty_weight",
            "effort_weight",
            "side_load_weight",
            "contact_weight",
        ):
            value = float(getattr(self, name))
            # Bounded: the terms are summed, and 1e308-sized weights overflow to -inf rewards.
            if not (math.isfinite(value) and 0 <= value <= MAX_REWARD_WEIGHT):
                raise ValueError(
                    f"{name} must be in [0, {MAX_REWARD_WEIGHT:g}], got {getattr(self, name)!r}"
                )
            object.__setattr__(self, name, value)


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
        family: ButtonFamily | str | dict[str, Any] | None,
        default_family: str,
        action: StiffnessAction | str | dict[str, Any] | None,
        default_action: StiffnessAction,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.success_bonus = weights.success_bonus
        self.progress_weight = weights.progress_weight
        self.force_penalty_weight = weights.force_penalty_weight
        self.effort_weight = weights.effort_weight
        self.side_load_weight = weights.side_load_weight
        self.contact_weight = weights.contact_weight
        self.family = as_family(family, default_family)
        self.action = as_action(action, default_action)
        self.contexts = self.family.contexts
        self.position_range, self.force_range = (
            self.contexts.position_range,
            self.contexts.force_range,
        )
        self.position_noise = self.family.position_noise
        self.stiffness_range = self.action.stiffness_range
        self._single_caller = SingleCaller()

    def _make_task(self, prior: Any, runner: str) -> PushButtonTask:
        """The task of the family with the action's saturation range."""
        return PushButtonTask(
            prior,
            runner=runner,
            stiffness_range=self.action.stiffness_range,
            **self.family.task_kwargs(),
        )

    def __reduce__(self) -> Any:
        raise TypeError(
            f"{type(self).__name__} holds native MuJoCo simulations and cannot be pickled or "
            "deep-copied; make another one instead (gym.make(env.spec.id, **env.spec.kwargs)); "
            "subprocess vector envs take env factories, not envs"
        )

    def __deepcopy__(self, memo: dict[int, Any]) -> Any:
        return self.__reduce__()

    # -- the button family and the action --------------------------------------------------

    @property
    def perception(self) -> Perception:
        """What the robot perceives of this episode's button (seat and axis)."""
        return self._perception

    @property
    def observes_axis(self) -> bool:
        """Whether the perceived axis is observed (tilted or axis-noisy families)."""
        return self.family.observes_axis

    @property
    def tangent_width(self) -> int:
        """Tangent coordinates per via-point in the action: 6 (full SPD) or 3 (per-axis)."""
        return self.action.tangent_width

    def action_rotation(self) -> NDArray[np.float64]:
        """R of the frame the action is written in: the identity (world axes) or the
        perceived button frame (+z onto the perceived axis)."""
        return self.action.rotation(self._perception.axis)

    def draw_episode(self, options: dict[str, Any] | None) -> tuple[TaskContext, Perception]:
        """The episode's context and perception (from ``self.np_random``), with the task moved
        to it, its path planned to the perceived pose where the family says so, and the
        executed profiles projected onto the action's structure in this episode's frame."""
        f = self.family
        context, perception = episode_context(
            self.np_random,
            options,
            f.position_range,
            f.force_range,
            f.position_noise,
            f.tilt_range,
            f.axis_noise,
        )
        self.task.set_context(context, perception if f.plan_to_perceived else None)
        if self.action.diagonal:
            rotation = self.action.rotation(perception.axis)
            self.task.project = functools.partial(self.action.project, rotation=rotation)
        return context, perception

    def state_info(self, state: ExecutionState) -> dict[str, Any]:
        """The ``info`` entries both envs report for an execution (so far)."""
        return {
            "peak_force": state.peak_force,
            "travel": state.max_travel,
            "hold_time": state.hold_time,
            "pressed": state.pressed,
            "failure": state.failure,
            "required_force": self.context.required_force,
        }

    # -- Gymnasium API ---------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[F32, dict[str, Any]]:
        """Seeds ``self.np_random`` (Gymnasium's rule) and starts an episode; ``options``:
        ``None`` or ``{"context": TaskContext}``. One thread at a time."""
        options = check_reset_options(options)
        with self._single_caller("reset"):
            super().reset(seed=seed)
            return self._reset(options)

    def step(self, action: F32) -> tuple[F32, float, bool, bool, dict[str, Any]]:
        """One decision (see the env's Action Space). One thread at a time."""
        with self._single_caller("step"):
            return self._step(action)

    def _reset(self, options: dict[str, Any] | None) -> tuple[F32, dict[str, Any]]:
        raise NotImplementedError

    def _step(self, action: F32) -> tuple[F32, float, bool, bool, dict[str, Any]]:
        raise NotImplementedError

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
