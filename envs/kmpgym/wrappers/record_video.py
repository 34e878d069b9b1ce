"""``RecordVideo`` that records whole executions.

One ``step`` of a kmpgym environment is a whole 4 s execution (or a replanning segment), so
Gymnasium's ``RecordVideo``, which captures one frame per ``step``, writes a video of a single
frame per episode. This drop-in subclass captures every frame the step rendered (at the env's
``render_fps``), in order, and otherwise behaves exactly like Gymnasium's wrapper (triggers,
naming, ``video_length``; it needs ``moviepy``, which the ``video`` extra installs).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.wrappers import RecordVideo as GymnasiumRecordVideo


class RecordVideo(GymnasiumRecordVideo):  # type: ignore[type-arg]
    """Gymnasium's ``RecordVideo``, capturing every frame of each execution.

    Works with ``render_mode="rgb_array"`` and ``"rgb_array_list"``; with envs other than
    kmpgym's it behaves as Gymnasium's wrapper does.
    """

    def _capture_frame(self) -> None:
        assert self.recording, "Cannot capture a frame, recording wasn't started."
        execution = getattr(self.env.unwrapped, "frames", None)
        if execution:  # the frames of the last execution, at render_fps
            self.recorded_frames.extend(np.asarray(f) for f in execution)
            return
        frame: Any = self.env.render()  # the state before any execution (after reset)
        if isinstance(frame, list):
            if not frame:
                return
            frame = frame[-1]
        if isinstance(frame, np.ndarray):
            self.recorded_frames.append(frame)
        else:
            super()._capture_frame()
