"""Headless rendering of executions (``MUJOCO_GL=egl`` or ``osmesa``) and MP4 export."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from kmpgym.sim.episode import Traces

U8 = NDArray[np.uint8]


@functools.lru_cache(maxsize=1)
def _load_triton_before_mesa() -> None:
    """Imports ``triton`` (when installed, as PyTorch's CUDA wheels install it) before the
    first renderer: triton bundles its own LLVM, and loading it after Mesa's llvmpipe (EGL or
    OSMesa) has loaded the system LLVM segfaults the process, which happened when a training
    run (SB3 imports triton through torch lazily) followed a rendered video in one process."""
    import importlib.util

    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


def _renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    _load_triton_before_mesa()
    return mujoco.Renderer(model, height, width)


def render_frames(
    model: mujoco.MjModel,
    traces: Traces,
    fps: int = 30,
    width: int = 320,
    height: int = 240,
    camera: str = "side",
    since: float = 0.0,
) -> list[U8]:
    """RGB frames ``[height, width, 3]`` of a recorded execution at ``fps``: the state at
    t = 1/fps, 2/fps, ... (a 4 s execution at 30 fps is 120 frames); with ``since``, only
    those after that time (one replanning segment; segments in order give the whole video)."""
    data = mujoco.MjData(model)
    if len(traces.t) == 0:
        return []
    times = np.arange(1, math.floor(float(traces.t[-1]) * fps + 1e-6) + 1) / fps
    times = times[times > since + 1e-9]
    rows = np.clip(np.searchsorted(traces.t, times - 1e-9), 0, len(traces.t) - 1)
    frames: list[U8] = []
    with _renderer(model, height, width) as renderer:
        for q in traces.qpos[rows]:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            frames.append(renderer.render().copy())
    return frames


def render_state(
    model: mujoco.MjModel, data: mujoco.MjData, width: int = 320, height: int = 240
) -> U8:
    """One RGB frame of the current state."""
    with _renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera="side")
        return renderer.render().copy()


def save_episode_video(env: object, path: str | Path, fps: int = 30) -> Path:
    """Saves the last execution of a kmpgym environment (made with a render mode) as MP4."""
    frames = getattr(getattr(env, "unwrapped", env), "frames", None)
    if not frames:
        raise ValueError("no frames: make the env with render_mode='rgb_array' and step it first")
    return save_mp4(frames, path, fps)


def save_mp4(frames: list[U8], path: str | Path, fps: int = 30) -> Path:
    """Writes ``frames`` as an H.264 MP4 (needs the ``video`` extra: imageio + ffmpeg)."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=1) as writer:
        for frame in frames:
            writer.append_data(frame)  # type: ignore[attr-defined]
    return path
