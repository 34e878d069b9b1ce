"""Simulated kinesthetic demonstrations of the push-button task (paper, section 6.4).

A teacher guides the tcp from a start above the table to 5 cm above the cap (0–1.4 s),
slows down onto it (to 2.2 s), pushes to 30 mm below the cap surface (to 3.4 s) and holds
until 4 s. Each demonstration varies its start (±1 cm), its timing (±5 %) and has
a smooth lateral deviation (±3 mm). No force is recorded (the Panda has no force sensor);
every datapoint is paired with the constant stiffness of the paper, [[200, 50], [50, 200]]
N/m in the x–z plane and 200 N/m along y.

File format (``.npz``, written by :func:`save_demos`): ``time [L, T]`` (s), ``position
[L, T, 3]`` (m, robot base frame), ``stiffness [L, T, 3, 3]`` (N/m), ``button_pos [3]``
(m), ``format`` = ``"kmpgym-pushbutton-demos"`` and ``version`` = 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from kmpgym.errors import ShapeError, SkillFormatError

F64 = NDArray[np.float64]

FORMAT = "kmpgym-pushbutton-demos"
VERSION = 1
DEMO_STIFFNESS = np.array([[200.0, 0.0, 50.0], [0.0, 200.0, 0.0], [50.0, 0.0, 200.0]])
START = np.array([0.40, 0.0, 0.40])
APPROACH_HEIGHT = 0.05
"""Height above the cap (m) that the approach reaches at ``PHASE_TIMES[0]``."""
NEAR_HEIGHT = 0.0
PRESS_DEPTH = 0.03
"""How far below the cap surface (m) the demonstrated path goes."""
PHASE_TIMES = (1.4, 2.2, 3.4)
DURATION = 4.0
SAMPLE_RATE = 50.0


@dataclass(frozen=True)
class Demonstrations:
    """``time [L, T]``, ``position [L, T, 3]``, ``stiffness [L, T, 3, 3]`` and the button
    position the demonstrations pressed."""

    time: F64
    position: F64
    stiffness: F64
    button_pos: F64

    def __post_init__(self) -> None:
        n_demos, steps = self.time.shape
        if self.position.shape != (n_demos, steps, 3) or self.stiffness.shape != (
            n_demos,
            steps,
            3,
            3,
        ):
            raise ShapeError(
                f"demonstrations: expected time [L, T], position [L, T, 3], stiffness "
                f"[L, T, 3, 3]; got {self.time.shape}, {self.position.shape}, "
                f"{self.stiffness.shape}"
            )


def _min_jerk(s: F64) -> F64:
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def nominal_waypoints(button_pos: F64, start: F64 = START) -> F64:
    """The four waypoints of the demonstrated path: start, above, near and below the cap."""
    b = np.asarray(button_pos, float)
    up = np.array([0.0, 0.0, 1.0])
    return np.stack([start, b + APPROACH_HEIGHT * up, b + NEAR_HEIGHT * up, b - PRESS_DEPTH * up])


def path(time: F64, waypoints: F64, phase_times: tuple[float, float, float]) -> F64:
    """Piecewise minimum-jerk path through ``waypoints`` at ``(0, *phase_times)``, then hold."""
    knots = (0.0, *phase_times)
    out = np.repeat(waypoints[-1][None], len(time), axis=0)
    for k in range(3):
        t0, t1 = knots[k], knots[k + 1]
        mask = time < t1 if k == 0 else (time >= t0) & (time < t1)
        s = _min_jerk((time[mask] - t0) / (t1 - t0))[:, None]
        out[mask] = waypoints[k] + (waypoints[k + 1] - waypoints[k]) * s
    return out


def generate_demos(
    n_demos: int = 5,
    button_pos: F64 | tuple[float, float, float] = (0.50, 0.0, 0.20),
    seed: int = 0,
) -> Demonstrations:
    """Seeded demonstrations (the shipped file is ``generate_demos()``)."""
    if n_demos < 1:
        raise ValueError(f"n_demos must be >= 1, got {n_demos}")
    rng = np.random.default_rng(seed)
    time = np.arange(int(DURATION * SAMPLE_RATE)) / SAMPLE_RATE
    positions = []
    for _ in range(n_demos):
        start = START + rng.uniform(-0.01, 0.01, size=3)
        scale = 1.0 + rng.uniform(-0.05, 0.05)
        times = tuple(t * scale for t in PHASE_TIMES)
        p = path(time, nominal_waypoints(np.asarray(button_pos), start), times)  # type: ignore[arg-type]
        # Smooth lateral wobble of the teacher's hand, vanishing at the button.
        wobble = 0.003 * rng.uniform(-1, 1) * np.sin(np.pi * np.clip(time / times[1], 0, 1))
        p[:, 1] += wobble
        positions.append(p)
    position = np.stack(positions)
    stiffness = np.broadcast_to(DEMO_STIFFNESS, (*position.shape[:2], 3, 3)).copy()
    return Demonstrations(
        time=np.broadcast_to(time, (n_demos, len(time))).copy(),
        position=position,
        stiffness=stiffness,
        button_pos=np.asarray(button_pos, float),
    )


def save_demos(demos: Demonstrations, path_: str | Path) -> None:
    np.savez_compressed(
        path_,
        format=FORMAT,
        version=VERSION,
        time=demos.time,
        position=demos.position,
        stiffness=demos.stiffness,
        button_pos=demos.button_pos,
    )


def load_demos(path_: str | Path | None = None) -> Demonstrations:
    """Loads demonstrations in the documented format; the shipped set by default."""
    if path_ is None:
        ref = resources.files("kmpgym") / "assets" / "push_button_demos.npz"
        with resources.as_file(ref) as p:
            return load_demos(p)
    try:
        with np.load(path_, allow_pickle=False) as f:
            if str(f["format"]) != FORMAT or int(f["version"]) != VERSION:
                raise SkillFormatError(
                    f"{path_}: not a version-{VERSION} {FORMAT} file "
                    f"(format={f['format']!s}, version={f['version']!s})"
                )
            return Demonstrations(
                time=f["time"].astype(float),
                position=f["position"].astype(float),
                stiffness=f["stiffness"].astype(float),
                button_pos=f["button_pos"].astype(float),
            )
    except KeyError as e:
        raise SkillFormatError(f"{path_}: missing field {e}") from e
