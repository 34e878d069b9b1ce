"""kmpgym: geometry-aware SPD skills (Abu-Dakka et al., RAS 2021) as RL action structures.

The numerical core (SPD geometry, GMM/EM, GMR, KMP) is written in Rust; this package
re-exports it and adds the MuJoCo push-button task and Gymnasium environments.
"""

from kmpgym import errors, spd
from kmpgym._spdkmp import (
    LEARN_DEFAULTS,
    SKILL_FORMAT_VERSION,
    ControllerGains,
    Gmm,
    Kmp,
    SpdSkill,
    TrajectorySkill,
    gmr,
)
from kmpgym._spdkmp import __version__ as _core_version
from kmpgym.errors import *  # noqa: F403  (the error classes, listed once in errors.py)

__version__ = _core_version

from kmpgym.envs import ENV_IDS, register_envs

register_envs()

__all__ = [
    *errors.__all__,
    "ENV_IDS",
    "LEARN_DEFAULTS",
    "SKILL_FORMAT_VERSION",
    "ControllerGains",
    "Gmm",
    "Kmp",
    "SpdSkill",
    "TrajectorySkill",
    "__version__",
    "gmr",
    "spd",
]
