r"""Arguments of the wrong type at the FFI boundary (the bindings of every core type) are
:class:`~kmpgym.InvalidParameterError`\ s, never a panic or a silent default."""

from __future__ import annotations

import numpy as np
import pytest

import kmpgym
from kmpgym import Gmm, Kmp, TrajectorySkill, spd


@pytest.mark.parametrize(
    "call",
    [
        lambda: Gmm(-1),
        lambda: Gmm(2, seed=-1),
        lambda: Gmm(2, max_iter=2**70),
        lambda: Gmm(2, init=None),
        lambda: spd.distance(np.eye(2), np.eye(2), metric=None),
        lambda: spd.karcher_mean(np.stack([np.eye(2)] * 2), max_iter=-3),
        lambda: Kmp(np.zeros((3, 1)), np.zeros((3, 1)), 1e-3, insert_mode=None),
        lambda: TrajectorySkill.learn(np.zeros((1, 5, 1)), np.zeros((1, 5, 1)), seed=-1),
        lambda: spd.chol_vec(np.eye(2) * (1 + 1j)),
    ],
)
def test_wrong_argument_types_are_invalid_parameter_errors(call) -> None:
    with pytest.raises(kmpgym.InvalidParameterError):
        call()
