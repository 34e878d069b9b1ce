"""The push-button task: demonstrations, the learned prior, the baseline and execution."""

from kmpgym.pushbutton.baseline import (
    BASELINE_VIA_POINTS,
    SAFETY_FORCE_LIMIT,
    run_baseline,
    run_reproduction,
)
from kmpgym.pushbutton.demos import Demonstrations, generate_demos, load_demos, save_demos
from kmpgym.pushbutton.prior import PushButtonPrior, ViaPoint
from kmpgym.pushbutton.task import PushButtonTask, sample_context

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
