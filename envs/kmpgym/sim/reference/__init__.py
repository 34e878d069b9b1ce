"""The NumPy reference of the native runner, for cross-checks and debugging
(``PushButtonSim(runner="python")``): the impedance controller, the step loop and the IK."""

from kmpgym.sim.reference.controller import CartesianImpedanceController, damping_from_inertia
from kmpgym.sim.reference.execution import (
    ExecutionState,
    PythonExecution,
    contact_force_on,
    solve_ik,
)

__all__ = [
    "CartesianImpedanceController",
    "ExecutionState",
    "PythonExecution",
    "contact_force_on",
    "damping_from_inertia",
    "solve_ik",
]
