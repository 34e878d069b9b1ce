//! Inverse kinematics of the `tcp` site: the damped least squares of
//! `kmpgym.sim.episode.solve_ik`, step for step,
//!
//! $$\Delta q = J^\top (J J^\top + 10^{-6} I)^{-1} e + 0.05\,(I - J^+ J)(q_{home} - q),$$
//!
//! with $e$ the position and orientation error, from the home posture, clipped to the joint
//! limits, until $\|e\| < 10^{-9}$.

use nalgebra::{SMatrix, SVector};

use crate::error::{Result, SimError};
use crate::library::Library;
use crate::sim::{PandaLayout, SimHandle};

const DAMPING: f64 = 1e-6;
const NULLSPACE_GAIN: f64 = 0.05;
const TOLERANCE: f64 = 1e-9;
/// NumPy's `pinv` cut-off: singular values below `1e-15 · σ_max` count as zero.
const PINV_RCOND: f64 = 1e-15;
/// Most iterations a caller may ask for (200 is the default; more never helped).
pub const MAX_ITERATIONS: usize = 10_000;
/// Sweeps of the 6×7 SVD: tens suffice; NaN input would spin forever without a cap.
const SVD_MAX_SWEEPS: usize = 1000;

/// Joint angles that put the tcp at `target` with orientation `quat` (the home orientation
/// when `None`). Uses `sim`'s data as scratch: its state is overwritten. Every loop is
/// bounded: a state that leaves the finite numbers (a target of 1e306 m) is a
/// [`SimError::Convergence`], MuJoCo's own errors a [`SimError::Simulation`].
pub fn solve_ik(
    lib: &Library,
    sim: &mut SimHandle,
    layout: &PandaLayout,
    target: [f64; 3],
    quat: Option<[f64; 4]>,
    home: [f64; 7],
    iterations: usize,
) -> Result<[f64; 7]> {
    if !target.iter().chain(home.iter()).all(|v| v.is_finite()) {
        return Err(SimError::non_finite("IK target or home posture", 0));
    }
    if let Some(q) = quat {
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm.is_finite() && norm > 1e-9) {
            return Err(SimError::parameter(
                "quat",
                format!("must be a finite, non-zero quaternion, got {q:?}"),
            ));
        }
    }
    if iterations == 0 || iterations > MAX_ITERATIONS {
        return Err(SimError::parameter(
            "iterations",
            format!("must be in 1..={MAX_ITERATIONS}, got {iterations}"),
        ));
    }
    let _claim = sim.claim()?;
    let request = Request {
        target,
        quat,
        home,
        iterations,
    };
    lib.guarded(|| iterate(lib, sim, layout, &request))?
}

/// A checked IK request.
#[derive(Clone, Copy)]
struct Request {
    target: [f64; 3],
    quat: Option<[f64; 4]>,
    home: [f64; 7],
    iterations: usize,
}

fn diverged(iteration: usize, what: &str) -> SimError {
    SimError::convergence(
        "inverse kinematics",
        format!(
            "{what} became non-finite at iteration {iteration}; is the target within reach \
             (metres, near the robot)?"
        ),
    )
}

fn iterate(
    lib: &Library,
    sim: &mut SimHandle,
    layout: &PandaLayout,
    request: &Request,
) -> Result<[f64; 7]> {
    let Request {
        target,
        quat,
        home,
        iterations,
    } = *request;
    let nv = sim.nv;
    let (mut jacp, mut jacr) = (vec![0.0; 3 * nv], vec![0.0; 3 * nv]);
    let home_v = SVector::<f64, 7>::from(home);
    let mut q = home;
    sim.set_qpos7(layout.qadr, &q);
    sim.forward(lib);
    let quat = quat.unwrap_or_else(|| lib.mat2quat(&sim.site_xmat(layout.tcp_site)));
    for it in 0..iterations {
        sim.forward(lib);
        let p = sim.site_xpos(layout.tcp_site);
        let cur = lib.mat2quat(&sim.site_xmat(layout.tcp_site));
        let err_r = lib.orientation_error(&quat, &cur);
        let err = SVector::<f64, 6>::from_fn(|i, _| {
            if i < 3 {
                target[i] - p[i]
            } else {
                err_r[i - 3]
            }
        });
        let norm = err.norm();
        if !norm.is_finite() {
            return Err(diverged(it, "the pose error"));
        }
        if norm < TOLERANCE {
            break;
        }
        sim.jac_site(lib, &mut jacp, &mut jacr, layout.tcp_site);
        let dof = layout.dofadr;
        let j = SMatrix::<f64, 6, 7>::from_fn(|r, c| {
            if r < 3 {
                jacp[r * nv + dof + c]
            } else {
                jacr[(r - 3) * nv + dof + c]
            }
        });
        let mut jjt = j * j.transpose();
        for i in 0..6 {
            jjt[(i, i)] += DAMPING;
        }
        let Some(step) = jjt.lu().solve(&err) else {
            break;
        };
        let mut dq = j.transpose() * step;
        let jd = nalgebra::DMatrix::from_fn(6, 7, |r, c| j[(r, c)]);
        let svd = jd
            .try_svd(true, true, f64::EPSILON, SVD_MAX_SWEEPS)
            .ok_or_else(|| diverged(it, "the Jacobian"))?;
        let smax = svd.singular_values.max();
        let pinv = svd
            .pseudo_inverse(PINV_RCOND * smax)
            .map_err(|e| SimError::Model(format!("IK pseudo-inverse: {e}")))?;
        let pj =
            SMatrix::<f64, 7, 7>::from_fn(|r, c| (0..6).map(|k| pinv[(r, k)] * j[(k, c)]).sum());
        let qv = SVector::<f64, 7>::from(q);
        dq += (SMatrix::<f64, 7, 7>::identity() - pj) * (home_v - qv) * NULLSPACE_GAIN;
        for i in 0..7 {
            let [lo, hi] = layout.joint_range[i];
            q[i] = (q[i] + dq[i]).clamp(lo, hi);
        }
        if !q.iter().all(|v| v.is_finite()) {
            return Err(diverged(it, "the joint angles"));
        }
        sim.set_qpos7(layout.qadr, &q);
    }
    Ok(q)
}
