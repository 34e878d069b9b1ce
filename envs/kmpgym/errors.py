"""Exceptions raised by kmpgym: one class per error kind of the Rust core.

Every class derives from :class:`KmpgymError`; those caused by bad input also derive from
:class:`ValueError`, so ``except ValueError`` keeps working.
"""

from __future__ import annotations


class KmpgymError(Exception):
    """Base class of every kmpgym error."""


class NotSpdError(KmpgymError, ValueError):
    """A matrix that must be symmetric positive definite is not.

    Attributes ``index`` (position in the batch) and ``min_eigenvalue``.
    """

    index: int
    min_eigenvalue: float


class NotSymmetricError(KmpgymError, ValueError):
    """A matrix that must be symmetric is not. Attributes ``index`` and ``asymmetry``."""

    index: int
    asymmetry: float


class ShapeError(KmpgymError, ValueError):
    """An array has the wrong shape. Attributes ``what``, ``expected`` and ``got``."""

    what: str
    expected: str
    got: str


class NonFiniteError(KmpgymError, ValueError):
    """NaN or infinity in an input. Attributes ``what`` and ``index`` (the flat index, or the
    control step for the runner's per-step inputs)."""

    what: str
    index: int


class InvalidParameterError(KmpgymError, ValueError):
    """A parameter outside its valid range. Attribute ``name``."""

    name: str


class ConvergenceError(KmpgymError, RuntimeError):
    """An iterative method did not converge or a model degenerated. Attribute ``what``."""

    what: str


class SkillFormatError(KmpgymError, ValueError):
    """A saved skill file is corrupt or of an incompatible version."""


class ProblemTooLargeError(KmpgymError, ValueError):
    """A problem too large to allocate, refused before allocating (e.g. a KMP system over
    ``kmpgym.kmp.MAX_SYSTEM_ROWS`` rows). Attributes ``what``, ``size`` and ``limit``."""

    what: str
    size: int
    limit: int


class NumericalOverflowError(KmpgymError, OverflowError):
    """A result that double precision cannot represent (it would be inf or NaN) although the
    inputs were finite, e.g. ``expm`` of a matrix with eigenvalues above 709. Attribute
    ``what``."""

    what: str


class InvalidContextError(KmpgymError, ValueError):
    """A task context (button position, spring, thresholds) is out of its valid range."""


class InvalidModelError(KmpgymError, ValueError):
    """A MuJoCo model lacks what the native runner needs (the Panda's joints and actuators,
    the ``tcp`` site, the ``peg``/``cap`` geoms, the ``button`` joint)."""


class MujocoLibraryError(KmpgymError, RuntimeError):
    """The MuJoCo library of the installed ``mujoco`` wheel cannot be opened."""


class MujocoVersionError(KmpgymError, RuntimeError):
    """The installed MuJoCo is not the version the native runner was generated from."""


class SimulationError(KmpgymError, RuntimeError):
    """MuJoCo reported an error during a native call (e.g. ``mj_stackAlloc: out of memory``),
    where its default handler would have exited the process; the message is MuJoCo's. The
    episode counts as failed; reset the simulation before reusing it."""


class ConcurrentUseError(KmpgymError, RuntimeError):
    """A second thread called an environment (or a simulation's native runner) while another
    call on it was running. Environments are not thread-safe: give each thread its own."""


__all__ = [
    "ConcurrentUseError",
    "ConvergenceError",
    "InvalidContextError",
    "InvalidModelError",
    "InvalidParameterError",
    "KmpgymError",
    "MujocoLibraryError",
    "MujocoVersionError",
    "NonFiniteError",
    "NotSpdError",
    "NotSymmetricError",
    "NumericalOverflowError",
    "ProblemTooLargeError",
    "ShapeError",
    "SimulationError",
    "SkillFormatError",
]
