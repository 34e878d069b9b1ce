"""The NumPy reference of the Cartesian variable-impedance controller of the Panda's ``tcp``
site (mjctrl style); the native runner (``rust/mjsim/src/controller.rs``) implements the same
law step for step, and the tests hold the two together.

    τ = Jᵀ [F; M] + N τ_posture + qfrc_bias,
    F = −K (p − p_d) − D (v − v_d),      M = −K_r e_R − D_r ω,

with ``K`` the 3×3 translational stiffness of the skill (SPD, checked), a fixed rotational
stiffness holding the home orientation, and a posture torque in the dynamically consistent
nullspace ``N = I − Jᵀ J̄ᵀ``. The damping accounts for the arm's translational task-space
inertia Λ = (J_p M⁻¹ J_pᵀ)⁻¹: D = 2ζ Λ^½ (Λ^-½ K Λ^-½)^½ Λ^½ gives every mode of the
mass–spring pair (Λ, K) the damping ratio ζ. (D = 2ζ√K would assume unit mass; the Panda's
effective mass along z is ~8 kg.) Λ and the nullspace projector change slowly and are
refreshed (with D) every ``inertia_every`` steps. Torques are clipped to the actuator limits.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from kmpgym._spdkmp import ControllerGains
from kmpgym.sim.panda import HOME_QPOS, JOINT_NAMES

F64 = NDArray[np.float64]


def _sym_sqrt(a: F64) -> tuple[F64, F64]:
    if not np.all(np.isfinite(a)):  # as the native runner: NaN torques end the execution
        nan = np.full_like(a, np.nan)
        return nan, nan
    w, v = np.linalg.eigh(a)
    w = np.maximum(w, 1e-12)
    return (v * np.sqrt(w)) @ v.T, (v / np.sqrt(w)) @ v.T


def damping_from_inertia(stiffness: F64, inertia: F64, ratio: float) -> F64:
    """D = 2ζ Λ^½ (Λ^-½ K Λ^-½)^½ Λ^½ (modal damping ratio ζ for mass Λ, stiffness K)."""
    s, si = _sym_sqrt(inertia)
    inner, _ = _sym_sqrt(si @ stiffness @ si)
    d = 2.0 * ratio * s @ inner @ s
    return 0.5 * (d + d.T)


class CartesianImpedanceController:
    """Torque controller for the ``tcp`` site with a time-varying stiffness.

    Parameters
    ----------
    model
        A compiled scene with the Panda's ``joint1..7``, ``actuator1..7`` and site ``tcp``.
    gains
        :class:`kmpgym._spdkmp.ControllerGains` (damping ratio, rotational and posture
        stiffness, inertia refresh period): the same object the native runner takes.
    """

    def __init__(self, model: mujoco.MjModel, gains: ControllerGains | None = None) -> None:
        gains = gains or ControllerGains()
        damping_ratio = gains.damping_ratio
        rotational_stiffness = gains.rotational_stiffness
        posture_stiffness = gains.posture_stiffness
        inertia_every = gains.inertia_every
        self.model = model
        self.damping_ratio = damping_ratio
        self.rot_k = rotational_stiffness
        self.rot_d = 2.0 * np.sqrt(rotational_stiffness)
        self.null_k = posture_stiffness
        self.null_d = 2.0 * np.sqrt(posture_stiffness)
        self.inertia_every = max(1, int(inertia_every))
        self.site = model.site("tcp").id
        dofs = [model.joint(n).dofadr[0] for n in JOINT_NAMES]
        qadr = [model.joint(n).qposadr[0] for n in JOINT_NAMES]
        if dofs != list(range(dofs[0], dofs[0] + 7)) or qadr != list(range(qadr[0], qadr[0] + 7)):
            raise ValueError("the Panda's joints must be consecutive in qpos and qvel")
        # Slices, not index arrays: views avoid a copy per access in the control loop.
        self.dofs = slice(dofs[0], dofs[0] + 7)
        self.qadr = slice(qadr[0], qadr[0] + 7)
        self.actuators = np.array([model.actuator(f"actuator{i}").id for i in range(1, 8)])
        self.torque_limit = model.actuator_ctrlrange[self.actuators, 1].copy()
        nv = model.nv
        self._jac6 = np.zeros((6, nv))
        # Row slices of a C-ordered array stay contiguous: mj_jacSite writes into them.
        self._jacp = self._jac6[:3]
        self._jacr = self._jac6[3:]
        self._wrench = np.zeros(6)
        self._eye7 = np.eye(7)
        self._minv_jt = np.zeros((6, nv))
        self._jt6 = np.zeros((6, nv))
        self._quat = np.zeros(4)
        self._quat_err = np.zeros(4)
        self._neg = np.zeros(4)
        self._rot_err = np.zeros(3)
        self.target_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.posture = HOME_QPOS.copy()
        self._lambda_p = np.eye(3)
        self._null = np.eye(7)
        self._damping = np.eye(3)
        self._steps = 0
        self._data: mujoco.MjData | None = None
        self.force = np.zeros(3)
        """Last commanded translational force F (N)."""

    def reset(self, data: mujoco.MjData, posture: F64 | None = None) -> None:
        """Holds the current tcp orientation and ``posture`` (home by default) from now on."""
        mujoco.mju_mat2Quat(self.target_quat, data.site_xmat[self.site])
        self.posture = HOME_QPOS.copy() if posture is None else np.asarray(posture, float)
        self._steps = 0
        # Views into `data` (MjData's buffers persist): no attribute lookups per step.
        self._data = data
        self._q = data.qpos[self.qadr]
        self._qd = data.qvel[self.dofs]
        self._p = data.site_xpos[self.site]
        self._xmat = data.site_xmat[self.site]
        self._bias = data.qfrc_bias[self.dofs]
        self._j = self._jac6[:, self.dofs]

    def _refresh_inertia(self, data: mujoco.MjData) -> None:
        m = self.model
        self._jt6[:3] = self._jacp
        self._jt6[3:] = self._jacr
        mujoco.mj_solveM(m, data, self._minv_jt, self._jt6)  # rows: M⁻¹ Jᵀ, transposed
        j = self._jt6[:, self.dofs]
        minv_jt = self._minv_jt[:, self.dofs].T  # (7, 6)
        lam6_inv = j @ minv_jt
        lam6_inv[np.diag_indices(6)] += 1e-9
        lam6 = np.linalg.inv(lam6_inv)
        self._lambda_p = np.linalg.inv(lam6_inv[:3, :3])
        jbar = minv_jt @ lam6  # dynamically consistent inverse (7, 6)
        self._null = self._eye7 - j.T @ jbar.T

    def compute(self, data: mujoco.MjData, p_d: F64, v_d: F64, stiffness: F64) -> F64:
        """Joint torques (7,) for the current state; call between mj_step1 and mj_step2."""
        m = self.model
        mujoco.mj_jacSite(m, data, self._jacp, self._jacr, self.site)
        if self._steps % self.inertia_every == 0:
            # K(t) varies smoothly along the skill: D follows it at the same rate as Λ.
            self._refresh_inertia(data)
            self._damping = damping_from_inertia(stiffness, self._lambda_p, self.damping_ratio)
        self._steps += 1

        if data is not self._data:
            self.reset(data)
        qvel, j, wrench = self._qd, self._j, self._wrench
        twist = j @ qvel
        self.force = -(stiffness @ (self._p - p_d)) - self._damping @ (twist[:3] - v_d)
        wrench[:3] = self.force

        mujoco.mju_mat2Quat(self._quat, self._xmat)
        mujoco.mju_negQuat(self._neg, self._quat)
        mujoco.mju_mulQuat(self._quat_err, self.target_quat, self._neg)
        mujoco.mju_quat2Vel(self._rot_err, self._quat_err, 1.0)
        wrench[3:] = self.rot_k * self._rot_err - self.rot_d * twist[3:]

        posture = self.null_k * (self.posture - self._q) - self.null_d * qvel
        tau = j.T @ wrench + self._null @ posture + self._bias
        np.minimum(tau, self.torque_limit, out=tau)
        np.maximum(tau, -self.torque_limit, out=tau)
        return tau
