"""Small seeded synthetic data sets generated on the fly (nothing is downloaded)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SpdDemos:
    """Demonstrations ``inputs [L, T, b]`` paired with SPD matrices ``spd [L, T, m, m]``."""

    inputs: F64
    spd: F64


def rotation_2d(theta: F64 | float) -> F64:
    """Rotation matrices ``[..., 2, 2]``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def rotating_stiffness(
    n_demos: int = 5,
    n_steps: int = 100,
    eigenvalues: tuple[float, float] = (500.0, 100.0),
    angle_noise: float = 0.05,
    scale_noise: float = 0.05,
    seed: int = 0,
) -> SpdDemos:
    """Stiffness ``R(θ) diag(k1, k2) R(θ)ᵀ`` rotating from θ = 0 to π/2 over time in [0, 1].

    Each demonstration gets a smooth random angle offset (amplitude ``angle_noise`` rad,
    vanishing at both ends so all demos share start and end) and a random eigenvalue scale
    (log-normal, ``scale_noise``) that also vanishes at the ends.
    """
    if n_demos < 1 or n_steps < 2:
        raise ValueError(f"need n_demos >= 1 and n_steps >= 2, got {n_demos}, {n_steps}")
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_steps)
    bump = np.sin(np.pi * t)
    inputs = np.broadcast_to(t[None, :, None], (n_demos, n_steps, 1)).copy()
    spd = np.empty((n_demos, n_steps, 2, 2))
    for demo in range(n_demos):
        theta = 0.5 * np.pi * t + angle_noise * rng.normal() * bump
        scale = np.exp(scale_noise * rng.normal(size=2)[None, :] * bump[:, None])
        d = np.asarray(eigenvalues)[None, :] * scale
        r = rotation_2d(theta)
        spd[demo] = (r * d[:, None, :]) @ np.swapaxes(r, -1, -2)
    spd = 0.5 * (spd + np.swapaxes(spd, -1, -2))
    return SpdDemos(inputs=inputs, spd=spd)
