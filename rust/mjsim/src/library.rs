//! Opening the wheel's `libmujoco` and resolving the few functions the runner calls.

use std::ffi::{c_char, c_int, CStr};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::Mutex;

use crate::bindings::{mjData, mjModel, mjVERSION_HEADER};
use crate::error::{Result, SimError};

// "C-unwind": a MuJoCo error unwinds out of these calls (see `on_mujoco_message`); with
// plain "C" the compiler would assume they cannot and drop the handler's landing pad.
type StepFn = unsafe extern "C-unwind" fn(*const mjModel, *mut mjData);
type JacSiteFn =
    unsafe extern "C-unwind" fn(*const mjModel, *const mjData, *mut f64, *mut f64, c_int);
type SolveMFn =
    unsafe extern "C-unwind" fn(*const mjModel, *mut mjData, *mut f64, *const f64, c_int);
type ContactForceFn = unsafe extern "C-unwind" fn(*const mjModel, *const mjData, c_int, *mut f64);
type Name2IdFn = unsafe extern "C-unwind" fn(*const mjModel, c_int, *const c_char) -> c_int;
type Mat2QuatFn = unsafe extern "C-unwind" fn(*mut f64, *const f64);
type QuatUnaryFn = unsafe extern "C-unwind" fn(*mut f64, *const f64);
type MulQuatFn = unsafe extern "C-unwind" fn(*mut f64, *const f64, *const f64);
type Quat2VelFn = unsafe extern "C-unwind" fn(*mut f64, *const f64, f64);
type LogHandlerFn = unsafe extern "C-unwind" fn(*const LogMessageHead);
type SetTlsLogHandlerFn = unsafe extern "C" fn(Option<LogHandlerFn>) -> Option<LogHandlerFn>;
/// `mjfTime`: the profiling timer MuJoCo calls at each of its stages when set.
type TimeFn = unsafe extern "C" fn() -> f64;

/// The leading fields of MuJoCo's `mjLogMessage` (mjtype.h): all the handler reads.
#[repr(C)]
struct LogMessageHead {
    level: c_int,
    topic: c_int,
    subject: [c_char; 1024],
    body: *const c_char,
}

/// `mjLOG_ERROR` (mjtLogLevel).
const LOG_ERROR: c_int = 3;

/// The payload that carries a MuJoCo error from the log handler to [`Library::guarded`].
struct MujocoFatal(String);

/// MuJoCo's thread-local log handler while a native call runs. An error must not return to
/// MuJoCo (its default handler calls `exit`): it unwinds to [`Library::guarded`], as the
/// `mujoco` package's handler throws a C++ exception. Other messages are dropped: the
/// warnings that matter are counted in `mjData.warning`, which the step loop reads.
unsafe extern "C-unwind" fn on_mujoco_message(msg: *const LogMessageHead) {
    if msg.is_null() {
        return;
    }
    // SAFETY: MuJoCo passes a live mjLogMessage whose subject is NUL-terminated (vsnprintf).
    let (level, text) = unsafe {
        let m = &*msg;
        let mut text = CStr::from_ptr(m.subject.as_ptr())
            .to_string_lossy()
            .into_owned();
        if !m.body.is_null() {
            let body = CStr::from_ptr(m.body).to_string_lossy();
            if let Some(first) = body.lines().map(str::trim).find(|l| !l.is_empty()) {
                text = format!("{text} ({first})");
            }
        }
        (m.level, text)
    };
    if level == LOG_ERROR {
        resume_unwind(Box::new(MujocoFatal(text)));
    }
}

/// The MuJoCo C functions the runner uses, resolved once.
pub struct Library {
    // Kept open for as long as the function pointers below are used (the process).
    _lib: libloading::Library,
    /// The path it was opened from (canonical where it exists).
    path: std::path::PathBuf,
    pub(crate) forward: StepFn,
    pub(crate) step1: StepFn,
    pub(crate) step2: StepFn,
    pub(crate) jac_site: JacSiteFn,
    pub(crate) solve_m: SolveMFn,
    pub(crate) contact_force: ContactForceFn,
    pub(crate) name2id: Name2IdFn,
    pub(crate) mat2quat: Mat2QuatFn,
    pub(crate) neg_quat: QuatUnaryFn,
    pub(crate) mul_quat: MulQuatFn,
    pub(crate) quat2vel: Quat2VelFn,
    set_tls_log_handler: SetTlsLogHandlerFn,
    /// The address of MuJoCo's global `mjcb_time` (see [`TimerPause`]).
    time_callback: TimeCallbackSlot,
    version: i32,
}

/// The address of `mjcb_time` in the loaded library.
struct TimeCallbackSlot(*mut Option<TimeFn>);

// SAFETY: the slot is only read and written under `TIMER_PAUSE`'s lock (and by MuJoCo, which
// only reads it); the address itself is immutable.
unsafe impl Send for TimeCallbackSlot {}
// SAFETY: as above.
unsafe impl Sync for TimeCallbackSlot {}

/// How many native calls run with MuJoCo's profiling timer paused, and the timer they paused.
///
/// The `mujoco` Python package installs a timer in `mjcb_time` when it is imported (its
/// `data.timer` statistics); MuJoCo then calls it twice per stage of every step (~20 calls of
/// `clock_gettime` a step), 5–6 % of a closed-loop decision's samples in `perf` on the AMD
/// EPYC VM. The runner reads no timer, so it pauses the callback while any of its calls runs
/// and puts it back when the last one ends: the Python package's timer statistics do not
/// count the runner's steps (nor, meanwhile, steps another thread makes through `mujoco`).
struct TimerPause {
    active: usize,
    paused: Option<TimeFn>,
}

static TIMER_PAUSE: Mutex<TimerPause> = Mutex::new(TimerPause {
    active: 0,
    paused: None,
});

static LOADED: Mutex<Option<&'static Library>> = Mutex::new(None);

/// `4000001` → `"4.0.1"` (MuJoCo encodes major·10⁶ + minor·10³ + patch).
pub fn version_string(v: i64) -> String {
    format!("{}.{}.{}", v / 1_000_000, (v / 1000) % 1000, v % 1000)
}

impl Library {
    /// Opens `path` (the wheel's `libmujoco.so.<version>`) once per process and checks its
    /// version against the headers of [`crate::bindings`]; later calls with the same file
    /// return the same instance, and a different file is an error (a process has one
    /// MuJoCo: the one the `mujoco` package loaded).
    pub fn load(path: &Path) -> Result<&'static Library> {
        let mut loaded = LOADED.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(lib) = *loaded {
            let asked = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
            if asked != lib.path {
                return Err(SimError::Library {
                    path: path.display().to_string(),
                    reason: format!(
                        "this process already uses MuJoCo from {}; pass that library \
                         (kmpgym.sim.episode.mujoco_library())",
                        lib.path.display()
                    ),
                });
            }
            return Ok(lib);
        }
        let lib: &'static Library = Box::leak(Box::new(Self::open(path)?));
        *loaded = Some(lib);
        Ok(lib)
    }

    fn open(path: &Path) -> Result<Library> {
        let fail = |reason: String| SimError::Library {
            path: path.display().to_string(),
            reason,
        };
        // SAFETY: loading libmujoco runs no initialisers with preconditions; the Python
        // package has normally loaded the same file already, and dlopen then returns it.
        let lib = unsafe { libloading::Library::new(path) }.map_err(|e| fail(e.to_string()))?;
        macro_rules! sym {
            ($name:literal) => {
                // SAFETY: the type of each symbol is its declaration in the wheel's mujoco.h
                // (the version is checked below before any of them is used).
                *unsafe { lib.get(concat!($name, "\0").as_bytes()) }
                    .map_err(|e| fail(format!("missing {}: {e}", $name)))?
            };
        }
        let version_fn: unsafe extern "C" fn() -> c_int = sym!("mj_version");
        // SAFETY: mj_version takes no arguments and only returns a constant.
        let version = unsafe { version_fn() };
        let expected = mjVERSION_HEADER as i64;
        if i64::from(version) != expected {
            return Err(SimError::Version {
                expected: version_string(expected),
                found: version_string(i64::from(version)),
            });
        }
        Ok(Library {
            forward: sym!("mj_forward"),
            step1: sym!("mj_step1"),
            step2: sym!("mj_step2"),
            jac_site: sym!("mj_jacSite"),
            solve_m: sym!("mj_solveM"),
            contact_force: sym!("mj_contactForce"),
            name2id: sym!("mj_name2id"),
            mat2quat: sym!("mju_mat2Quat"),
            neg_quat: sym!("mju_negQuat"),
            mul_quat: sym!("mju_mulQuat"),
            quat2vel: sym!("mju_quat2Vel"),
            set_tls_log_handler: sym!("_mjPRIVATE_setTlsLogHandler"),
            // SAFETY: `mjcb_time` is declared `MJAPI extern mjfTime mjcb_time;` (mujoco.h): the
            // symbol's address is that of a nullable function pointer.
            time_callback: TimeCallbackSlot(
                *unsafe { lib.get::<*mut Option<TimeFn>>(b"mjcb_time\0") }
                    .map_err(|e| fail(format!("missing mjcb_time: {e}")))?,
            ),
            version,
            _lib: lib,
            path: path.canonicalize().unwrap_or_else(|_| path.to_path_buf()),
        })
    }

    /// `mj_version()` of the loaded library.
    pub fn version(&self) -> i32 {
        self.version
    }

    /// Runs `f` (MuJoCo calls on this thread) with MuJoCo's errors turned into
    /// [`SimError::Simulation`] instead of `exit()`, and its console messages silenced.
    /// MuJoCo's profiling timer is paused meanwhile (see [`TimerPause`]).
    pub fn guarded<T>(&self, f: impl FnOnce() -> T) -> Result<T> {
        // SAFETY: the handler matches mjfLogHandler's signature; the previous handler of this
        // thread is restored below whatever `f` does.
        let previous = unsafe { (self.set_tls_log_handler)(Some(on_mujoco_message)) };
        self.pause_timer();
        let result = catch_unwind(AssertUnwindSafe(f));
        self.resume_timer();
        // SAFETY: as above.
        unsafe { (self.set_tls_log_handler)(previous) };
        match result {
            Ok(v) => Ok(v),
            Err(payload) => match payload.downcast::<MujocoFatal>() {
                Ok(fatal) => Err(SimError::Simulation(fatal.0)),
                Err(other) => resume_unwind(other),
            },
        }
    }

    fn pause_timer(&self) {
        let mut pause = TIMER_PAUSE.lock().unwrap_or_else(|e| e.into_inner());
        if pause.active == 0 {
            // SAFETY: the slot addresses MuJoCo's `mjcb_time`; writes happen under this lock.
            unsafe {
                pause.paused = self.time_callback.0.replace(None);
            }
        }
        pause.active += 1;
    }

    fn resume_timer(&self) {
        let mut pause = TIMER_PAUSE.lock().unwrap_or_else(|e| e.into_inner());
        pause.active -= 1;
        if pause.active == 0 {
            // SAFETY: as in `pause_timer`.
            unsafe { self.time_callback.0.write(pause.paused.take()) };
        }
    }

    /// `R → q` (`mju_mat2Quat`).
    pub fn mat2quat(&self, mat: &[f64; 9]) -> [f64; 4] {
        let mut q = [0.0; 4];
        // SAFETY: both pointers address arrays of the sizes the C function reads/writes.
        unsafe { (self.mat2quat)(q.as_mut_ptr(), mat.as_ptr()) };
        q
    }

    /// The rotation vector of `target · q⁻¹` (`mju_mulQuat`, `mju_negQuat`, `mju_quat2Vel`
    /// with dt = 1): the orientation error that the rotational stiffness acts on.
    pub fn orientation_error(&self, target: &[f64; 4], q: &[f64; 4]) -> [f64; 3] {
        let (mut neg, mut err, mut vel) = ([0.0; 4], [0.0; 4], [0.0; 3]);
        // SAFETY: fixed-size arrays of the sizes declared in mujoco.h; no aliasing.
        unsafe {
            (self.neg_quat)(neg.as_mut_ptr(), q.as_ptr());
            (self.mul_quat)(err.as_mut_ptr(), target.as_ptr(), neg.as_ptr());
            (self.quat2vel)(vel.as_mut_ptr(), err.as_ptr(), 1.0);
        }
        vel
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_read_like_mujoco_writes_them() {
        assert_eq!(version_string(4_000_001), "4.0.1");
        assert_eq!(version_string(3_002_007), "3.2.7");
    }

    #[test]
    fn a_version_mismatch_names_both_versions() {
        let e = SimError::Version {
            expected: version_string(4_000_001),
            found: version_string(4_001_000),
        };
        let text = e.to_string();
        assert!(text.contains("4.0.1") && text.contains("4.1.0") && text.contains("mujoco==4.0.1"));
    }

    #[test]
    fn a_missing_library_is_a_typed_error() {
        let err = Library::open(Path::new("/nonexistent/libmujoco.so.4.0.1")).err();
        assert!(matches!(err, Some(SimError::Library { .. })), "{err:?}");
    }
}
