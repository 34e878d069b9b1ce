//! Cartesian variable-impedance control of the `tcp` site; the law of the NumPy reference
//! `kmpgym/sim/reference/controller.py`, step for step:
//!
//! $$\tau = J^\top [F; M] + N\,\tau_{posture} + q_{frc,bias},\qquad
//! F = -K(p - p_d) - D(v - v_d),\qquad M = -K_r e_R - D_r\omega,$$
//!
//! with the translational task-space inertia $\Lambda = (J_p M^{-1} J_p^\top)^{-1}$ and the
//! modal damping $D = 2\zeta\,\Lambda^{1/2}(\Lambda^{-1/2}K\Lambda^{-1/2})^{1/2}\Lambda^{1/2}$,
//! the dynamically consistent nullspace $N = I - J^\top\bar J^\top$,
//! $\bar J = M^{-1}J^\top\Lambda_6$; $\Lambda$, $N$ and $D$ are refreshed every
//! `inertia_every` steps. Torques are clipped to the actuator limits.

use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector3};

use crate::error::{Result, SimError};
use crate::library::Library;
use crate::sim::{PandaLayout, SimHandle};

type Matrix6x7 = SMatrix<f64, 6, 7>;
type Matrix7x6 = SMatrix<f64, 7, 6>;
type Matrix7 = SMatrix<f64, 7, 7>;
type Matrix6 = SMatrix<f64, 6, 6>;

/// Regularisation added to the diagonal of $J M^{-1} J^\top$ before inverting it.
const INERTIA_JITTER: f64 = 1e-9;
/// Eigenvalue floor of the symmetric square roots (as in the Python controller).
const SQRT_FLOOR: f64 = 1e-12;

/// Gains of the controller (the fields of Python's `kmpgym.ControllerGains`, which both
/// runners take).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerParams {
    /// Modal damping ratio ζ of the translational impedance.
    pub damping_ratio: f64,
    /// Orientation stiffness (N·m/rad), critically damped with unit inertia.
    pub rotational_stiffness: f64,
    /// Nullspace joint stiffness towards `posture` (N·m/rad).
    pub posture_stiffness: f64,
    /// Steps between refreshes of Λ, N and D.
    pub inertia_every: usize,
    /// Nullspace posture (rad).
    pub posture: [f64; 7],
}

impl ControllerParams {
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &str, reason: &str| Err(SimError::parameter(name, reason));
        if !(self.damping_ratio > 0.0 && self.damping_ratio.is_finite()) {
            return bad("damping_ratio", "must be positive and finite");
        }
        if !(self.rotational_stiffness > 0.0 && self.rotational_stiffness.is_finite()) {
            return bad("rotational_stiffness", "must be positive and finite");
        }
        if !(self.posture_stiffness >= 0.0 && self.posture_stiffness.is_finite()) {
            return bad("posture_stiffness", "must be >= 0 and finite");
        }
        if self.inertia_every == 0 {
            return bad("inertia_every", "must be >= 1");
        }
        if !self.posture.iter().all(|v| v.is_finite()) {
            return bad("posture", "must be finite");
        }
        Ok(())
    }
}

/// Sweeps of the 3×3 eigensolver: it converges in a handful; NaN input never would
/// (nalgebra's `SymmetricEigen::new` has no cap).
const EIGEN_MAX_SWEEPS: usize = 200;

/// $(A^{1/2}, A^{-1/2})$ of a symmetric 3×3 matrix, eigenvalues floored at 1e-12; NaN
/// matrices for a non-finite $A$ (the NaN torque they give ends the execution as a failure).
fn sym_sqrt(a: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    let nan = Matrix3::from_element(f64::NAN);
    if !a.iter().all(|v| v.is_finite()) {
        return (nan, nan);
    }
    let Some(e) = SymmetricEigen::try_new(*a, f64::EPSILON, EIGEN_MAX_SWEEPS) else {
        return (nan, nan);
    };
    let v = e.eigenvectors;
    let w = e.eigenvalues.map(|x| x.max(SQRT_FLOOR).sqrt());
    let mut s = Matrix3::zeros();
    let mut si = Matrix3::zeros();
    for k in 0..3 {
        let col = v.column(k);
        let outer = col * col.transpose();
        s += outer * w[k];
        si += outer / w[k];
    }
    (s, si)
}

/// $D = 2\zeta\,\Lambda^{1/2}(\Lambda^{-1/2}K\Lambda^{-1/2})^{1/2}\Lambda^{1/2}$, symmetrised.
pub fn damping_from_inertia(
    stiffness: &Matrix3<f64>,
    inertia: &Matrix3<f64>,
    ratio: f64,
) -> Matrix3<f64> {
    let (s, si) = sym_sqrt(inertia);
    let (inner, _) = sym_sqrt(&(si * stiffness * si));
    let d = (s * inner * s) * (2.0 * ratio);
    (d + d.transpose()) * 0.5
}

/// The controller's state between steps.
#[derive(Debug, Clone)]
pub struct ImpedanceController {
    params: ControllerParams,
    rot_d: f64,
    null_d: f64,
    target_quat: [f64; 4],
    lambda_p: Matrix3<f64>,
    null: Matrix7,
    damping: Matrix3<f64>,
    steps: usize,
    jacp: Vec<f64>,
    jacr: Vec<f64>,
    jt6: Vec<f64>,
    minv_jt: Vec<f64>,
    /// Last commanded translational force F (N).
    pub force: [f64; 3],
}

impl ImpedanceController {
    /// Holds the current tcp orientation and `params.posture` from now on.
    pub fn new(
        params: ControllerParams,
        lib: &Library,
        sim: &SimHandle,
        layout: &PandaLayout,
    ) -> Result<Self> {
        params.validate()?;
        let nv = sim.nv;
        Ok(Self {
            params,
            rot_d: 2.0 * params.rotational_stiffness.sqrt(),
            null_d: 2.0 * params.posture_stiffness.sqrt(),
            target_quat: lib.mat2quat(&sim.site_xmat(layout.tcp_site)),
            lambda_p: Matrix3::identity(),
            null: Matrix7::identity(),
            damping: Matrix3::identity(),
            steps: 0,
            jacp: vec![0.0; 3 * nv],
            jacr: vec![0.0; 3 * nv],
            jt6: vec![0.0; 6 * nv],
            minv_jt: vec![0.0; 6 * nv],
            force: [0.0; 3],
        })
    }

    /// The arm's 6×7 Jacobian block from the full 3×nv translational/rotational rows.
    fn arm_jacobian(&self, nv: usize, dof: usize) -> Matrix6x7 {
        Matrix6x7::from_fn(|r, c| {
            if r < 3 {
                self.jacp[r * nv + dof + c]
            } else {
                self.jacr[(r - 3) * nv + dof + c]
            }
        })
    }

    fn refresh_inertia(&mut self, lib: &Library, sim: &mut SimHandle, dof: usize, j: &Matrix6x7) {
        let nv = sim.nv;
        self.jt6[..3 * nv].copy_from_slice(&self.jacp);
        self.jt6[3 * nv..].copy_from_slice(&self.jacr);
        sim.solve_m(lib, &mut self.minv_jt, &self.jt6, 6); // rows: M⁻¹ Jᵀ, transposed
        let minv_jt = Matrix7x6::from_fn(|c, r| self.minv_jt[r * nv + dof + c]);
        let mut lam6_inv: Matrix6 = j * minv_jt;
        for i in 0..6 {
            lam6_inv[(i, i)] += INERTIA_JITTER;
        }
        // Λ6⁻¹ = J M⁻¹ Jᵀ + εI is SPD for any model with positive inertia; keep the last good
        // values if a degenerate state makes it singular.
        let Some(lam6) = lam6_inv.try_inverse() else {
            return;
        };
        let Some(lambda_p) = lam6_inv.fixed_view::<3, 3>(0, 0).into_owned().try_inverse() else {
            return;
        };
        self.lambda_p = lambda_p;
        let jbar: Matrix7x6 = minv_jt * lam6; // dynamically consistent inverse
        self.null = Matrix7::identity() - j.transpose() * jbar.transpose();
    }

    /// Joint torques for the current state; call between `mj_step1` and `mj_step2`.
    pub fn compute(
        &mut self,
        lib: &Library,
        sim: &mut SimHandle,
        layout: &PandaLayout,
        p_d: &[f64; 3],
        v_d: &[f64; 3],
        stiffness: &Matrix3<f64>,
    ) -> [f64; 7] {
        let (nv, dof) = (sim.nv, layout.dofadr);
        sim.jac_site(lib, &mut self.jacp, &mut self.jacr, layout.tcp_site);
        let j = self.arm_jacobian(nv, dof);
        if self.steps % self.params.inertia_every == 0 {
            // K(t) varies smoothly along the skill: D follows it at the same rate as Λ.
            self.refresh_inertia(lib, sim, dof, &j);
            self.damping =
                damping_from_inertia(stiffness, &self.lambda_p, self.params.damping_ratio);
        }
        self.steps += 1;

        let qvel = SMatrix::<f64, 7, 1>::from(sim.qvel7(dof));
        let twist = j * qvel;
        let p = Vector3::from(sim.site_xpos(layout.tcp_site));
        let v = Vector3::new(twist[0], twist[1], twist[2]);
        let force =
            -(stiffness * (p - Vector3::from(*p_d))) - self.damping * (v - Vector3::from(*v_d));
        self.force = [force[0], force[1], force[2]];

        let quat = lib.mat2quat(&sim.site_xmat(layout.tcp_site));
        let rot_err = lib.orientation_error(&self.target_quat, &quat);
        let mut wrench = SMatrix::<f64, 6, 1>::zeros();
        for k in 0..3 {
            wrench[k] = force[k];
            wrench[3 + k] =
                self.params.rotational_stiffness * rot_err[k] - self.rot_d * twist[3 + k];
        }

        let q = sim.qpos7(layout.qadr);
        let posture = SMatrix::<f64, 7, 1>::from_fn(|i, _| {
            self.params.posture_stiffness * (self.params.posture[i] - q[i]) - self.null_d * qvel[i]
        });
        let bias = sim.qfrc_bias7(dof);
        let tau = j.transpose() * wrench + self.null * posture;
        let mut out = [0.0; 7];
        for i in 0..7 {
            let lim = layout.torque_limit[i];
            let t = tau[i] + bias[i];
            // Written out (not f64::clamp/min): a NaN torque stays NaN, as in NumPy, so that an
            // exploding state is caught by the same check in both runners.
            out[i] = if t > lim {
                lim
            } else if t < -lim {
                -lim
            } else {
                t
            };
        }
        out
    }
}
