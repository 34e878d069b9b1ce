"""What the push-button environments share: the reward weights, the context distribution,
metadata, rendering, the single-caller guard and the info keys of an outcome."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from kmpgym.envs.checks import SingleCaller, check_ranges
from kmpgym.pushbutton.task import (
    FORCE_RANGE,
    POSITION_RANGE,
    PushButtonTask,
    sample_context,
)
from kmpgym.sim.episode import Outcome
from kmpgym.sim.scene import TaskContext

F32 = NDArray[np.float32]


@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward terms (each term is reported in ``info``); finite and >= 0."""

    success_bonus: float = 1.0
    progress_weight: float = 0.3
    force_penalty_weight: float = 1.0
    effort_weight: float = 0.1

    def __post_init__(self) -> None:
        for name in ("success_bonus", "progress_weight", "force_penalty_weight", "effort_weight"):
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

    def __post_init__(self) -> None:
        position, force = check_ranges(self.position_range, self.force_range)
        object.__setattr__(self, "position_range", position)
        object.__setattr__(self, "force_range", force)

    def sample(self, rng: np.random.Generator) -> TaskContext:
        return sample_context(rng, position_range=self.position_range, force_range=self.force_range)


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

    def _init_common(
        self,
        render_mode: str | None,
        weights: RewardWeights,
        contexts: ContextDistribution,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.weights = weights
        self.success_bonus = weights.success_bonus
        self.progress_weight = weights.progress_weight
        self.force_penalty_weight = weights.force_penalty_weight
        self.effort_weight = weights.effort_weight
        self.contexts = contexts
        self.position_range, self.force_range = contexts.position_range, contexts.force_range
        self._single_caller = SingleCaller()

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
