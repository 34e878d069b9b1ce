//! A handle on a model and its data owned by the Python package, and the push-button layout
//! (ids and addresses) resolved from the model by name.

use std::ffi::{c_int, CString};
use std::sync::Mutex;

use crate::bindings::{mjContact, mjData, mjModel, mjtObj, mjtWarning};
use crate::error::{Result, SimError};
use crate::library::Library;

/// MuJoCo's `mjJNT_SLIDE` and `mjJNT_HINGE` (mjtJoint).
const JOINT_SLIDE: c_int = 2;
const JOINT_HINGE: c_int = 3;
/// The arm's degrees of freedom.
pub const ARM_DOFS: usize = 7;

/// `mjModel*` and `mjData*` of one simulation, with the model's sizes read once.
#[derive(Debug)]
pub struct SimHandle {
    m: *const mjModel,
    d: *mut mjData,
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    pub njnt: usize,
    pub ngeom: usize,
    pub nsite: usize,
    pub timestep: f64,
}

// SAFETY: MuJoCo structs have no thread affinity. A handle is neither Copy nor Clone, every
// method that writes the data takes `&mut self`, and `batch::run_parallel` refuses two handles
// on the same `mjData`; the model is only read.
unsafe impl Send for SimHandle {}
// SAFETY: through `&SimHandle` the data is only read (see above).
unsafe impl Sync for SimHandle {}

/// The `mjData` addresses a native call is running on right now (see [`SimHandle::claim`]).
static IN_USE: Mutex<Vec<usize>> = Mutex::new(Vec::new());

/// Marks an `mjData` as busy for as long as it lives.
#[derive(Debug)]
pub struct DataClaim(usize);

impl Drop for DataClaim {
    fn drop(&mut self) {
        let mut busy = IN_USE.lock().unwrap_or_else(|e| e.into_inner());
        busy.retain(|&d| d != self.0);
    }
}

/// MuJoCo warnings that mean the state is no longer physical, with the names the failure
/// reason gives them (`mjWARN_BADQACC` is reported as an unstable simulation).
const BAD_STATE_WARNINGS: [(mjtWarning, &str); 3] = [
    (mjtWarning::mjWARN_BADQPOS, "bad qpos"),
    (mjtWarning::mjWARN_BADQVEL, "bad qvel"),
    (mjtWarning::mjWARN_BADCTRL, "bad ctrl"),
];

fn size(v: i64, what: &str) -> Result<usize> {
    usize::try_from(v).map_err(|_| SimError::Model(format!("negative {what} = {v}")))
}

impl SimHandle {
    /// Wraps raw addresses (`MjModel._address`, `MjData._address`).
    ///
    /// # Safety
    /// `model` and `data` must point to a live `mjModel` and an `mjData` made for it by the
    /// same library (`mj_makeData`), stay alive while the handle is used, and not be touched
    /// by anyone else while an episode runs on them.
    pub unsafe fn from_raw(model: usize, data: usize) -> Result<Self> {
        if model == 0 || data == 0 {
            return Err(SimError::Model("null model or data address".into()));
        }
        let m = model as *const mjModel;
        // SAFETY: the caller guarantees a live mjModel at `model`.
        let mr = unsafe { &*m };
        // SAFETY: the caller guarantees a live mjData at `data`; `narena` is its first field.
        let arena = unsafe { (*(data as *const mjData)).narena };
        if arena != mr.narena {
            return Err(SimError::Model(format!(
                "the data was not made for this model (arena of {arena} bytes, the model \
                 asks for {}): pass mujoco.MjData(model)",
                mr.narena
            )));
        }
        Ok(Self {
            m,
            d: data as *mut mjData,
            nq: size(mr.nq, "nq")?,
            nv: size(mr.nv, "nv")?,
            nu: size(mr.nu, "nu")?,
            njnt: size(mr.njnt, "njnt")?,
            ngeom: size(mr.ngeom, "ngeom")?,
            nsite: size(mr.nsite, "nsite")?,
            timestep: mr.opt.timestep,
        })
    }

    pub(crate) fn data_ptr(&self) -> *mut mjData {
        self.d
    }

    /// Marks this handle's data busy until the claim is dropped; [`SimError::InUse`] if a
    /// native call on another thread holds it (two steppers of one `mjData` would corrupt it).
    pub fn claim(&self) -> Result<DataClaim> {
        let address = self.d as usize;
        let mut busy = IN_USE.lock().unwrap_or_else(|e| e.into_inner());
        if busy.contains(&address) {
            return Err(SimError::InUse);
        }
        busy.push(address);
        Ok(DataClaim(address))
    }

    /// The first of qpos/qvel/ctrl warnings MuJoCo raised since the last reset, by name.
    pub fn bad_state_warning(&self) -> Option<&'static str> {
        let w = &self.data().warning;
        BAD_STATE_WARNINGS
            .iter()
            .find(|(kind, _)| w[*kind as usize].number != 0)
            .map(|(_, name)| *name)
    }

    fn model(&self) -> &mjModel {
        // SAFETY: `from_raw`'s contract: the model is alive and only read.
        unsafe { &*self.m }
    }

    /// Copies `n` values of a model or data array from `start`.
    fn read<const N: usize>(ptr: *const f64, len: usize, start: usize) -> [f64; N] {
        assert!(start + N <= len, "read past an array of the model");
        let mut out = [0.0; N];
        // SAFETY: `ptr` is an array of `len` doubles of the live model/data (the caller
        // passes the size the model declares) and the range was checked above.
        unsafe { std::ptr::copy_nonoverlapping(ptr.add(start), out.as_mut_ptr(), N) };
        out
    }

    fn data(&self) -> &mjData {
        // SAFETY: `from_raw`'s contract; the pointers inside are read, never kept.
        unsafe { &*self.d }
    }

    /// `qpos[i]`.
    pub fn qpos(&self, i: usize) -> f64 {
        Self::read::<1>(self.data().qpos, self.nq, i)[0]
    }
    /// The whole `qpos`, appended to `out`.
    pub fn extend_qpos(&self, out: &mut Vec<f64>) {
        // SAFETY: qpos has nq doubles in the live data.
        let s = unsafe { std::slice::from_raw_parts(self.data().qpos, self.nq) };
        out.extend_from_slice(s);
    }
    pub fn qpos7(&self, adr: usize) -> [f64; 7] {
        Self::read(self.data().qpos, self.nq, adr)
    }
    pub fn qvel7(&self, adr: usize) -> [f64; 7] {
        Self::read(self.data().qvel, self.nv, adr)
    }
    pub fn qfrc_bias7(&self, adr: usize) -> [f64; 7] {
        Self::read(self.data().qfrc_bias, self.nv, adr)
    }
    pub fn site_xpos(&self, site: usize) -> [f64; 3] {
        Self::read(self.data().site_xpos, 3 * self.nsite, 3 * site)
    }
    pub fn site_xmat(&self, site: usize) -> [f64; 9] {
        Self::read(self.data().site_xmat, 9 * self.nsite, 9 * site)
    }
    /// Writes `ctrl[0..7]`.
    pub fn set_ctrl7(&mut self, tau: &[f64; 7]) {
        assert!(ARM_DOFS <= self.nu, "the model has fewer than 7 actuators");
        // SAFETY: ctrl has nu >= 7 doubles; nothing else reads it during the write.
        unsafe { std::ptr::copy_nonoverlapping(tau.as_ptr(), self.data().ctrl, ARM_DOFS) };
    }
    /// Number of contacts found by the last collision pass.
    pub fn ncon(&self) -> usize {
        usize::try_from(self.data().ncon).unwrap_or(0)
    }
    fn contact(&self, i: usize) -> &mjContact {
        assert!(i < self.ncon(), "contact index out of range");
        // SAFETY: d->contact holds ncon contacts after mj_step1/mj_step2.
        unsafe { &*self.data().contact.add(i) }
    }
    /// How often `mjWARN_BADQACC` was raised (MuJoCo resets the state when it is).
    pub fn bad_qacc_warnings(&self) -> i32 {
        self.data().warning[mjtWarning::mjWARN_BADQACC as usize].number
    }

    /// Writes `qpos[adr..adr + 7]`.
    pub fn set_qpos7(&mut self, adr: usize, q: &[f64; 7]) {
        assert!(adr + 7 <= self.nq, "write past qpos");
        // SAFETY: qpos has nq doubles and the range was checked.
        unsafe { std::ptr::copy_nonoverlapping(q.as_ptr(), self.data().qpos.add(adr), 7) };
    }
    pub fn forward(&mut self, lib: &Library) {
        // SAFETY: live model/data from the same library (from_raw's contract).
        unsafe { (lib.forward)(self.m, self.d) }
    }
    pub fn step1(&mut self, lib: &Library) {
        // SAFETY: live model/data from the same library (from_raw's contract).
        unsafe { (lib.step1)(self.m, self.d) }
    }
    pub fn step2(&mut self, lib: &Library) {
        // SAFETY: as for step1.
        unsafe { (lib.step2)(self.m, self.d) }
    }
    /// `mj_jacSite` into row-major `3 × nv` buffers.
    pub fn jac_site(&self, lib: &Library, jacp: &mut [f64], jacr: &mut [f64], site: usize) {
        assert!(jacp.len() == 3 * self.nv && jacr.len() == 3 * self.nv && site < self.nsite);
        // SAFETY: both buffers have 3·nv doubles (checked) and the site id is in range.
        unsafe {
            (lib.jac_site)(
                self.m,
                self.d,
                jacp.as_mut_ptr(),
                jacr.as_mut_ptr(),
                site as c_int,
            )
        }
    }
    /// `x = M⁻¹ y` for `n` row vectors of length nv (`mj_solveM`).
    pub fn solve_m(&mut self, lib: &Library, x: &mut [f64], y: &[f64], n: usize) {
        assert!(x.len() == n * self.nv && y.len() == n * self.nv);
        // SAFETY: x and y have n·nv doubles (checked) and do not overlap (&mut vs &).
        unsafe { (lib.solve_m)(self.m, self.d, x.as_mut_ptr(), y.as_ptr(), n as c_int) }
    }

    /// Total contact force (world frame, N) that geom `a` exerts on geom `b`; the same sum as
    /// `kmpgym.sim.episode.contact_force_on`.
    /// Total contact force (world frame, N) that geom `a` exerts on the geoms of body `b`
    /// (the cap and, on guided buttons, the guide around it).
    pub fn contact_force_on_body(&self, lib: &Library, a: usize, b: usize) -> [f64; 3] {
        let mut total = [0.0; 3];
        let mut f6 = [0.0; 6];
        let body_of = |g: i64| {
            usize::try_from(g)
                .ok()
                .filter(|&g| g < self.ngeom)
                .map(|g| SimHandle::int_at(self.model().geom_bodyid, self.ngeom, g))
        };
        for i in 0..self.ncon() {
            let c = self.contact(i);
            let (g1, g2) = (c.geom[0] as i64, c.geom[1] as i64);
            let (a, b) = (a as i64, b as i64);
            let (on1, on2) = (body_of(g1) == Some(b), body_of(g2) == Some(b));
            if !((g1 == a && on2) || (on1 && g2 == a)) {
                continue;
            }
            // SAFETY: i < ncon and f6 has the 6 doubles mj_contactForce writes.
            unsafe { (lib.contact_force)(self.m, self.d, i as c_int, f6.as_mut_ptr()) };
            // The contact frame's rows are its axes: world force = frameᵀ f_local.
            let fr = &c.frame;
            let sign = if on2 { 1.0 } else { -1.0 };
            for (k, t) in total.iter_mut().enumerate() {
                let f = fr[k] * f6[0] + fr[3 + k] * f6[1] + fr[6 + k] * f6[2];
                *t += sign * f;
            }
        }
        total
    }

    fn id(&self, lib: &Library, kind: mjtObj, name: &str) -> Result<usize> {
        let c = CString::new(name).map_err(|_| SimError::Model(format!("bad name {name:?}")))?;
        // SAFETY: a live model and a NUL-terminated name.
        let id = unsafe { (lib.name2id)(self.m, kind as c_int, c.as_ptr()) };
        usize::try_from(id).map_err(|_| {
            SimError::Model(format!(
                "it has no {} named {name:?} (the runner needs the Panda's joint1..joint7 and \
                 actuator1..actuator7, the site \"tcp\", the geoms \"peg\" and \"cap\" and the \
                 slide joint \"button\")",
                match kind {
                    mjtObj::mjOBJ_JOINT => "joint",
                    mjtObj::mjOBJ_ACTUATOR => "actuator",
                    mjtObj::mjOBJ_SITE => "site",
                    _ => "geom",
                }
            ))
        })
    }

    fn int_at(ptr: *const c_int, len: usize, i: usize) -> i64 {
        assert!(i < len);
        // SAFETY: `ptr` is an int array of `len` entries of the live model, i checked.
        i64::from(unsafe { *ptr.add(i) })
    }
}

/// Ids and addresses of the push-button scene, resolved by name and checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PandaLayout {
    /// `qpos` address of joint1 (the seven arm joints are consecutive).
    pub qadr: usize,
    /// `qvel` address of joint1.
    pub dofadr: usize,
    pub tcp_site: usize,
    pub peg_geom: usize,
    pub cap_geom: usize,
    /// The body of the cap: contacts of the peg with any of its geoms press the button.
    pub cap_body: usize,
    /// `qpos` address of the button's slide joint.
    pub button_qadr: usize,
    /// `actuator_ctrlrange[:, 1]` of actuator1..7 (N·m).
    pub torque_limit: [f64; 7],
    /// `jnt_range` of joint1..7 (rad).
    pub joint_range: [[f64; 2]; 7],
}

impl PandaLayout {
    /// Looks the scene's parts up by name; a typed error names whatever is missing.
    pub fn resolve(lib: &Library, sim: &SimHandle) -> Result<Self> {
        let m = sim.model();
        let mut qadr = [0i64; 7];
        let mut dofadr = [0i64; 7];
        let mut joint_range = [[0.0; 2]; 7];
        for (i, (q, v)) in qadr.iter_mut().zip(dofadr.iter_mut()).enumerate() {
            let name = format!("joint{}", i + 1);
            let j = sim.id(lib, mjtObj::mjOBJ_JOINT, &name)?;
            if SimHandle::int_at(m.jnt_type, sim.njnt, j) != i64::from(JOINT_HINGE) {
                return Err(SimError::Model(format!("{name} is not a hinge joint")));
            }
            *q = SimHandle::int_at(m.jnt_qposadr, sim.njnt, j);
            *v = SimHandle::int_at(m.jnt_dofadr, sim.njnt, j);
            joint_range[i] = SimHandle::read::<2>(m.jnt_range, 2 * sim.njnt, 2 * j);
            let [lo, hi] = joint_range[i];
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(SimError::Model(format!(
                    "{name} has no finite range (got [{lo}, {hi}])"
                )));
            }
        }
        let consecutive = |a: &[i64; 7]| a.windows(2).all(|w| w[1] == w[0] + 1);
        if !consecutive(&qadr) || !consecutive(&dofadr) {
            return Err(SimError::Model(
                "the Panda's joints must be consecutive in qpos and qvel".into(),
            ));
        }
        let mut torque_limit = [0.0; 7];
        for (i, lim) in torque_limit.iter_mut().enumerate() {
            let a = sim.id(lib, mjtObj::mjOBJ_ACTUATOR, &format!("actuator{}", i + 1))?;
            if a != i {
                return Err(SimError::Model(
                    "actuator1..7 must be the model's first actuators".into(),
                ));
            }
            *lim = SimHandle::read::<1>(m.actuator_ctrlrange, 2 * sim.nu, 2 * a + 1)[0];
            if !(lim.is_finite() && *lim > 0.0) {
                return Err(SimError::Model(format!(
                    "actuator{} has no positive control range",
                    i + 1
                )));
            }
        }
        let button = sim.id(lib, mjtObj::mjOBJ_JOINT, "button")?;
        if SimHandle::int_at(m.jnt_type, sim.njnt, button) != i64::from(JOINT_SLIDE) {
            return Err(SimError::Model("\"button\" is not a slide joint".into()));
        }
        let as_usize =
            |v: i64| usize::try_from(v).map_err(|_| SimError::Model("bad address".into()));
        let cap_geom = sim.id(lib, mjtObj::mjOBJ_GEOM, "cap")?;
        Ok(Self {
            qadr: as_usize(qadr[0])?,
            dofadr: as_usize(dofadr[0])?,
            tcp_site: sim.id(lib, mjtObj::mjOBJ_SITE, "tcp")?,
            peg_geom: sim.id(lib, mjtObj::mjOBJ_GEOM, "peg")?,
            cap_geom,
            cap_body: as_usize(SimHandle::int_at(m.geom_bodyid, sim.ngeom, cap_geom))?,
            button_qadr: as_usize(SimHandle::int_at(m.jnt_qposadr, sim.njnt, button))?,
            torque_limit,
            joint_range,
        })
    }
}
