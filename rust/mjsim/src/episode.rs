//! One push-button execution: the step loop, press bookkeeping and instability checks of
//! `kmpgym/sim/episode.py`, run in segments so that a closed-loop caller can change the
//! profile between them.

use nalgebra::Matrix3;

use crate::controller::{ControllerParams, ImpedanceController};
use crate::error::{Result, SimError};
use crate::library::Library;
use crate::sim::{PandaLayout, SimHandle};

/// Steps between the joint-speed / bad-acceleration checks.
const CHECK_EVERY: usize = 10;

/// What counts as a press, and as an exploded simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressRule {
    /// Travel (m) past which the button counts as pressed.
    pub threshold: f64,
    /// Seconds the travel must stay past the threshold.
    pub hold_time: f64,
    /// |travel| (m) beyond which the state is not physical (twice the stroke).
    pub travel_limit: f64,
    /// Joint speed (rad/s) beyond which the simulation counts as exploded.
    pub max_joint_speed: f64,
}

impl PressRule {
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("threshold", self.threshold),
            ("hold_time", self.hold_time),
            ("travel_limit", self.travel_limit),
            ("max_joint_speed", self.max_joint_speed),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::parameter(
                    name,
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// Time series of an execution, one row per control step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Traces {
    pub p: Vec<[f64; 3]>,
    pub force: Vec<[f64; 3]>,
    pub contact_force: Vec<[f64; 3]>,
    /// Joint torques sent to the actuators (N·m).
    pub torque: Vec<[f64; 7]>,
    pub travel: Vec<f64>,
    /// Full `qpos` per step, flattened (`nq` per row).
    pub qpos: Vec<f64>,
}

/// Result so far (or at the end) of an execution.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub pressed: bool,
    pub max_travel: f64,
    /// Longest continuous time (s) past the threshold.
    pub hold_time: f64,
    /// Largest contact force (N) between peg and cap.
    pub peak_force: f64,
    /// Why the execution was cut short, if it was.
    pub failure: Option<String>,
    /// Control steps executed.
    pub steps: usize,
}

/// An execution in progress on one simulation.
#[derive(Debug)]
pub struct Episode {
    sim: SimHandle,
    layout: PandaLayout,
    rule: PressRule,
    controller: ImpedanceController,
    step: usize,
    travel_max: f64,
    hold: f64,
    hold_best: f64,
    peak: f64,
    failure: Option<String>,
    traces: Option<Traces>,
}

impl Episode {
    /// Starts an execution from the current state of `sim` (reset and `mj_forward` done by
    /// the caller); the controller holds the current tcp orientation.
    pub fn start(
        lib: &Library,
        sim: SimHandle,
        params: ControllerParams,
        rule: PressRule,
        record: bool,
    ) -> Result<Self> {
        rule.validate()?;
        let layout = PandaLayout::resolve(lib, &sim)?;
        let controller = ImpedanceController::new(params, lib, &sim, &layout)?;
        Ok(Self {
            sim,
            layout,
            rule,
            controller,
            step: 0,
            travel_max: 0.0,
            hold: 0.0,
            hold_best: 0.0,
            peak: 0.0,
            failure: None,
            traces: record.then(Traces::default),
        })
    }

    pub fn sim(&self) -> &SimHandle {
        &self.sim
    }

    pub fn traces(&self) -> Option<&Traces> {
        self.traces.as_ref()
    }

    /// Checks a segment's inputs: equal lengths, finite values.
    pub fn check_segment(p_d: &[[f64; 3]], v_d: &[[f64; 3]], stiffness: &[[f64; 9]]) -> Result<()> {
        let n = p_d.len();
        if v_d.len() != n || stiffness.len() != n {
            return Err(SimError::shape(
                "segment",
                format!("p_d [S, 3], v_d [S, 3] and stiffness [S, 3, 3] with the same S = {n}"),
                format!("S = {}, {} and {}", n, v_d.len(), stiffness.len()),
            ));
        }
        for (what, rows) in [("p_d", p_d as &[[f64; 3]]), ("v_d", v_d)] {
            if let Some(i) = rows.iter().position(|r| !r.iter().all(|v| v.is_finite())) {
                return Err(SimError::non_finite(what, i));
            }
        }
        if let Some(i) = stiffness
            .iter()
            .position(|r| !r.iter().all(|v| v.is_finite()))
        {
            return Err(SimError::non_finite("stiffness", i));
        }
        Ok(())
    }

    /// Executes the segment (one row per control step; stiffness row-major 3×3) from the
    /// current state; stops early when the simulation becomes unstable or a torque leaves
    /// the finite numbers (a failed outcome, with the reason). Returns the steps executed.
    /// Inputs are checked before any step ([`Self::check_segment`]); MuJoCo's own errors are
    /// a [`SimError::Simulation`] (and fail the episode), another thread on the same data
    /// [`SimError::InUse`].
    pub fn run(
        &mut self,
        lib: &Library,
        p_d: &[[f64; 3]],
        v_d: &[[f64; 3]],
        stiffness: &[[f64; 9]],
    ) -> Result<usize> {
        Self::check_segment(p_d, v_d, stiffness)?;
        if self.failure.is_some() {
            return Ok(0);
        }
        let _claim = self.sim.claim()?;
        match lib.guarded(|| self.steps(lib, p_d, v_d, stiffness)) {
            Ok(done) => Ok(done),
            Err(e) => {
                self.failure = Some(e.to_string());
                Err(e)
            }
        }
    }

    fn steps(
        &mut self,
        lib: &Library,
        p_d: &[[f64; 3]],
        v_d: &[[f64; 3]],
        stiffness: &[[f64; 9]],
    ) -> usize {
        let (layout, rule) = (self.layout, self.rule);
        let sim = &mut self.sim;
        let dt = sim.timestep;
        let mut done = 0;
        for ((pd, vd), k) in p_d.iter().zip(v_d).zip(stiffness) {
            let i = self.step;
            let k = Matrix3::from_row_slice(k);
            sim.step1(lib);
            let tau = self.controller.compute(lib, sim, &layout, pd, vd, &k);
            if !tau.iter().all(|v| v.is_finite()) {
                self.failure = Some(format!(
                    "non-finite control torque at t = {:.3} s (the desired path or stiffness \
                     is beyond double precision)",
                    (i + 1) as f64 * dt
                ));
                break;
            }
            sim.set_ctrl7(&tau);
            sim.step2(lib);
            self.step += 1;
            done += 1;
            let travel = -sim.qpos(layout.button_qadr);
            let mut warning = None;
            let unstable = !(travel.is_finite() && travel.abs() < rule.travel_limit)
                || (i % CHECK_EVERY == 0 && {
                    let qd = sim.qvel7(layout.dofadr);
                    warning = sim.bad_state_warning();
                    // NaN compares false: `!(max <= limit)` catches it as NumPy's check does.
                    let fast = !qd.iter().all(|v| v.abs() <= rule.max_joint_speed);
                    fast || sim.bad_qacc_warnings() != 0 || warning.is_some()
                });
            if unstable {
                let t = (i + 1) as f64 * dt;
                self.failure = Some(match warning {
                    Some(w) => format!("unstable simulation at t = {t:.3} s (MuJoCo: {w})"),
                    None => format!("unstable simulation at t = {t:.3} s"),
                });
                break;
            }
            self.travel_max = self.travel_max.max(travel);
            self.hold = if travel > rule.threshold {
                self.hold + dt
            } else {
                0.0
            };
            self.hold_best = self.hold_best.max(self.hold);
            let fc = if sim.ncon() > 0 {
                let f = sim.contact_force_on_body(lib, layout.peg_geom, layout.cap_body);
                self.peak = self
                    .peak
                    .max((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
                f
            } else {
                [0.0; 3]
            };
            if let Some(tr) = self.traces.as_mut() {
                tr.p.push(sim.site_xpos(layout.tcp_site));
                tr.force.push(self.controller.force);
                tr.contact_force.push(fc);
                tr.torque.push(tau);
                tr.travel.push(travel);
                sim.extend_qpos(&mut tr.qpos);
            }
        }
        done
    }

    /// The outcome so far.
    pub fn outcome(&self) -> Outcome {
        Outcome {
            pressed: self.failure.is_none() && self.hold_best >= self.rule.hold_time - 1e-9,
            max_travel: self.travel_max,
            hold_time: self.hold_best,
            peak_force: self.peak,
            failure: self.failure.clone(),
            steps: self.step,
        }
    }
}
