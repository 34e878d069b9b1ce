"""The push-button task of the paper (section 6.4), apart from any RL env: the demonstrations
(:mod:`~kmpgym.task.demonstrations`), the prior learned from them (:mod:`~kmpgym.task.prior`),
contexts, perception and scored attempts (:mod:`~kmpgym.task.attempts`), and the reproduction
and hand-set via-point baseline (:mod:`~kmpgym.task.hand_set`). The Gymnasium envs
(:mod:`kmpgym.envs`) pose decisions on top of it."""

from kmpgym.task.attempts import PushButtonTask, sample_context
from kmpgym.task.demonstrations import Demonstrations, generate_demos, load_demos, save_demos
from kmpgym.task.hand_set import (
    BASELINE_VIA_POINTS,
    SAFETY_FORCE_LIMIT,
    run_baseline,
    run_reproduction,
)
from kmpgym.task.prior import PushButtonPrior, ViaPoint

__all__ = [
    "BASELINE_VIA_POINTS",
    "SAFETY_FORCE_LIMIT",
    "Demonstrations",
    "PushButtonPrior",
    "PushButtonTask",
    "ViaPoint",
    "generate_demos",
    "load_demos",
    "run_baseline",
    "run_reproduction",
    "sample_context",
    "save_demos",
]
