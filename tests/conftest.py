from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))


def random_spd(rng: np.random.Generator, m: int, n: int | None = None, spread: float = 2.0):
    """SPD matrices Q diag(exp(u)) Qᵀ, u ~ U(-spread, spread)."""
    shape = () if n is None else (n,)
    g = rng.normal(size=(*shape, m, m))
    q, _ = np.linalg.qr(g)
    w = np.exp(rng.uniform(-spread, spread, size=(*shape, m)))
    x = (q * w[..., None, :]) @ np.swapaxes(q, -1, -2)
    return 0.5 * (x + np.swapaxes(x, -1, -2))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _run_in_a_scratch_folder(tmp_path, monkeypatch):
    """Tests never write into the checkout: MuJoCo writes ``MUJOCO_LOG.TXT`` into the working
    directory when a simulation goes unstable (as some tests make it on purpose)."""
    monkeypatch.chdir(tmp_path)
