//! `kmpgym._spdkmp.NativeEpisode` and `run_native_batch`: the native push-button runner.

use std::path::Path;

use mjsim::batch::Segment;
use mjsim::{
    read_contact, ControllerParams, Episode, Library, PressRule, SideLoadRule, SimError, SimHandle,
};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array, shape_err};
use crate::errors::sim_to_py;

/// Rows of `[S, N]` (or `[S, 3, 3]` flattened) as fixed-size arrays.
fn rows<const N: usize>(
    obj: &Bound<'_, PyAny>,
    what: &str,
    shape: &[usize],
) -> PyResult<Vec<[f64; N]>> {
    let a = array(obj, what)?;
    let s = a.shape();
    if s.len() != shape.len() + 1 || s[1..] != *shape {
        let exp = format!(
            "(S, {})",
            shape
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        return Err(shape_err(what, &exp, s));
    }
    let flat: Vec<f64> = a.data.iter().copied().collect(); // logical (C) order
    Ok(flat
        .chunks_exact(N)
        .map(|c| {
            let mut r = [0.0; N];
            r.copy_from_slice(c);
            r
        })
        .collect())
}

struct SegmentInput {
    p_d: Vec<[f64; 3]>,
    v_d: Vec<[f64; 3]>,
    stiffness: Vec<[f64; 9]>,
}

impl SegmentInput {
    fn read(
        p_d: &Bound<'_, PyAny>,
        v_d: &Bound<'_, PyAny>,
        k: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        Ok(Self {
            p_d: rows(p_d, "p_d", &[3])?,
            v_d: rows(v_d, "v_d", &[3])?,
            stiffness: rows(k, "stiffness", &[3, 3])?,
        })
    }
    fn segment(&self) -> Segment<'_> {
        Segment {
            p_d: &self.p_d,
            v_d: &self.v_d,
            stiffness: &self.stiffness,
        }
    }
}

/// Gains of the Cartesian impedance controller, shared by the native runner and the NumPy
/// reference (`kmpgym.sim.reference`): the defaults live here only.
#[pyclass(name = "ControllerGains", module = "kmpgym._spdkmp", frozen)]
#[derive(Clone, Copy)]
pub struct PyControllerGains {
    /// Modal damping ratio ζ of the translational impedance.
    #[pyo3(get)]
    damping_ratio: f64,
    /// Orientation stiffness (N·m/rad), critically damped with unit inertia.
    #[pyo3(get)]
    rotational_stiffness: f64,
    /// Nullspace joint stiffness towards the posture (N·m/rad).
    #[pyo3(get)]
    posture_stiffness: f64,
    /// Control steps between refreshes of the task-space inertia, nullspace and damping.
    #[pyo3(get)]
    inertia_every: usize,
}

#[pymethods]
impl PyControllerGains {
    #[new]
    #[pyo3(signature = (damping_ratio = 1.0, rotational_stiffness = 40.0, posture_stiffness = 5.0,
        inertia_every = 10))]
    fn new(
        damping_ratio: f64,
        rotational_stiffness: f64,
        posture_stiffness: f64,
        inertia_every: usize,
    ) -> PyResult<Self> {
        let gains = Self {
            damping_ratio,
            rotational_stiffness,
            posture_stiffness,
            inertia_every,
        };
        gains.params([0.0; 7]).validate().map_err(sim_to_py)?;
        Ok(gains)
    }

    fn __repr__(&self) -> String {
        format!(
            "ControllerGains(damping_ratio={}, rotational_stiffness={}, posture_stiffness={}, \
             inertia_every={})",
            self.damping_ratio,
            self.rotational_stiffness,
            self.posture_stiffness,
            self.inertia_every
        )
    }
}

impl PyControllerGains {
    fn params(&self, posture: [f64; 7]) -> ControllerParams {
        ControllerParams {
            damping_ratio: self.damping_ratio,
            rotational_stiffness: self.rotational_stiffness,
            posture_stiffness: self.posture_stiffness,
            inertia_every: self.inertia_every,
            posture,
        }
    }
}

/// What counts as a press, and as an exploded simulation (both runners read it).
#[pyclass(name = "PressRule", module = "kmpgym._spdkmp", frozen)]
#[derive(Clone, Copy)]
pub struct PyPressRule {
    rule: PressRule,
}

#[pymethods]
impl PyPressRule {
    #[new]
    #[pyo3(signature = (threshold, hold_time, travel_limit, max_joint_speed))]
    fn new(
        threshold: f64,
        hold_time: f64,
        travel_limit: f64,
        max_joint_speed: f64,
    ) -> PyResult<Self> {
        let rule = PressRule {
            threshold,
            hold_time,
            travel_limit,
            max_joint_speed,
        };
        rule.validate().map_err(sim_to_py)?;
        Ok(Self { rule })
    }
    /// Travel (m) past which the button counts as pressed.
    #[getter]
    fn threshold(&self) -> f64 {
        self.rule.threshold
    }
    /// Seconds the travel must stay past the threshold.
    #[getter]
    fn hold_time(&self) -> f64 {
        self.rule.hold_time
    }
    /// |travel| (m) beyond which the state is not physical.
    #[getter]
    fn travel_limit(&self) -> f64 {
        self.rule.travel_limit
    }
    /// Joint speed (rad/s) beyond which the simulation counts as exploded.
    #[getter]
    fn max_joint_speed(&self) -> f64 {
        self.rule.max_joint_speed
    }
}

/// The state of an execution so far: named fields, the same for both runners.
#[pyclass(name = "ExecutionState", module = "kmpgym._spdkmp", frozen, get_all)]
#[derive(Clone, PartialEq)]
pub struct PyExecutionState {
    /// Whether the travel stayed past the threshold for the hold time (and nothing failed).
    pressed: bool,
    /// Largest button travel (m).
    max_travel: f64,
    /// Longest continuous time (s) past the threshold.
    hold_time: f64,
    /// Largest contact force (N) between peg and cap.
    peak_force: f64,
    /// Why the execution was cut short, if it was.
    failure: Option<String>,
    /// Control steps executed.
    steps: usize,
}

#[pymethods]
impl PyExecutionState {
    /// The native runner makes these; the NumPy reference runner
    /// (`kmpgym.sim.reference`) makes the same type, so both runners return one type.
    #[new]
    #[pyo3(signature = (pressed, max_travel, hold_time, peak_force, failure = None, steps = 0))]
    fn new(
        pressed: bool,
        max_travel: f64,
        hold_time: f64,
        peak_force: f64,
        failure: Option<String>,
        steps: usize,
    ) -> Self {
        Self {
            pressed,
            max_travel,
            hold_time,
            peak_force,
            failure,
            steps,
        }
    }

    /// An execution that could not run at all (`reason` in `failure`, nothing pressed).
    #[staticmethod]
    fn failed(reason: String) -> Self {
        Self::new(false, 0.0, 0.0, 0.0, Some(reason), 0)
    }

    /// This state with the execution failed for `reason` (not pressed; travel, hold time,
    /// peak force and steps as they were): what a caller reports when it has to stop one.
    fn with_failure(&self, reason: String) -> Self {
        Self {
            pressed: false,
            failure: Some(reason),
            ..self.clone()
        }
    }

    /// The fields without `steps` (the `info` entries and the JSON rows of the agents).
    fn as_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("pressed", self.pressed)?;
        d.set_item("max_travel", self.max_travel)?;
        d.set_item("hold_time", self.hold_time)?;
        d.set_item("peak_force", self.peak_force)?;
        d.set_item("failure", self.failure.clone())?;
        Ok(d)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self == other
    }

    fn __repr__(&self) -> String {
        format!(
            "ExecutionState(pressed={}, max_travel={}, hold_time={}, peak_force={}, failure={:?}, \
             steps={})",
            if self.pressed { "True" } else { "False" },
            self.max_travel,
            self.hold_time,
            self.peak_force,
            self.failure,
            self.steps
        )
    }
}

/// An execution on a `(MjModel, MjData)` pair of the `mujoco` package.
#[pyclass(name = "NativeEpisode", module = "kmpgym._spdkmp")]
pub struct PyNativeEpisode {
    // Held so that the raw pointers inside `episode` stay valid.
    _model: Py<PyAny>,
    _data: Py<PyAny>,
    lib: &'static Library,
    episode: Option<Episode>,
}

/// `MjModel._address` of a `mujoco.MjModel` (anything else is refused before it could be
/// dereferenced).
fn address(obj: &Bound<'_, PyAny>, what: &str, class: &str) -> PyResult<usize> {
    let expected = obj.py().import("mujoco")?.getattr(class)?;
    if !obj.is_instance(&expected)? {
        let got = obj.get_type().name()?;
        return Err(sim_to_py(SimError::parameter(
            what,
            format!("must be a mujoco.{class}, got {got}"),
        )));
    }
    obj.getattr("_address")?.extract::<usize>()
}

/// The native handle on a `(MjModel, MjData)` pair, after checking that the data was made
/// for that model (`MjData.model`): a data of another model would be read out of bounds.
fn handle(model: &Bound<'_, PyAny>, data: &Bound<'_, PyAny>) -> PyResult<SimHandle> {
    let m = address(model, "model", "MjModel")?;
    let d = address(data, "data", "MjData")?;
    let owner = address(&data.getattr("model")?, "data.model", "MjModel")?;
    if owner != m {
        return Err(sim_to_py(SimError::parameter(
            "data",
            "belongs to another model: pass mujoco.MjData(model) of this model",
        )));
    }
    // SAFETY: `m` and `d` are the addresses of a live MjModel and of an MjData made for it
    // (the mujoco package's own objects, checked above); the caller keeps both Python
    // objects alive for as long as the handle is used, and native calls claim the data
    // (`SimHandle::claim`) so that no two of them step it at once.
    unsafe { SimHandle::from_raw(m, d) }.map_err(sim_to_py)
}

impl PyNativeEpisode {
    fn episode(&self) -> &Episode {
        self.episode
            .as_ref()
            .expect("episode is only taken during a batch")
    }
}

#[pymethods]
impl PyNativeEpisode {
    /// Starts an execution from the current state of ``data`` (reset and ``mj_forward``
    /// done by the caller) with the controller ``gains``, the press ``rule`` and the
    /// nullspace ``posture`` (rad); ``record`` keeps the traces.
    #[new]
    #[pyo3(signature = (model, data, library, gains, rule, posture, record = false))]
    fn new(
        model: &Bound<'_, PyAny>,
        data: &Bound<'_, PyAny>,
        library: &str,
        gains: PyRef<'_, PyControllerGains>,
        rule: PyRef<'_, PyPressRule>,
        posture: [f64; 7],
        record: bool,
    ) -> PyResult<Self> {
        let lib = Library::load(Path::new(library)).map_err(sim_to_py)?;
        // This object holds both Python objects for as long as the episode lives.
        let sim = handle(model, data)?;
        let episode = Episode::start(lib, sim, gains.params(posture), rule.rule, record)
            .map_err(sim_to_py)?;
        Ok(Self {
            _model: model.clone().unbind(),
            _data: data.clone().unbind(),
            lib,
            episode: Some(episode),
        })
    }

    /// Runs one segment (``p_d``, ``v_d`` [S, 3], ``stiffness`` [S, 3, 3]); returns the steps
    /// executed (fewer than S when the simulation became unstable).
    fn run(
        &mut self,
        py: Python<'_>,
        p_d: &Bound<'_, PyAny>,
        v_d: &Bound<'_, PyAny>,
        stiffness: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let input = SegmentInput::read(p_d, v_d, stiffness)?;
        let lib = self.lib;
        let episode = self
            .episode
            .as_mut()
            .expect("episode is only taken during a batch");
        py.detach(|| {
            let s = input.segment();
            episode.run(lib, s.p_d, s.v_d, s.stiffness)
        })
        .map_err(sim_to_py)
    }

    /// The state of the execution so far.
    fn state(&self) -> PyExecutionState {
        let o = self.episode().outcome();
        PyExecutionState {
            pressed: o.pressed,
            max_travel: o.max_travel,
            hold_time: o.hold_time,
            peak_force: o.peak_force,
            failure: o.failure,
            steps: o.steps,
        }
    }

    /// The contact as a closed-loop robot senses it after a segment, from the recorded rows
    /// (no copy of them; ``None`` unless ``record``): ``(force, force_vector, segment_peak,
    /// first_contact, side_load)`` — the mean force norm and vector over the last
    /// ``filter_steps`` rows from step ``since`` on, the largest norm of those rows (``None``
    /// if there are none), the tcp position of the first of them above ``threshold`` N, and
    /// with ``side = (axis, press_threshold, window)`` the side load of the whole execution
    /// (see ``kmpgym.sim.sensing``).
    #[pyo3(signature = (since, filter_steps, threshold, side = None))]
    #[allow(clippy::type_complexity)]
    fn read_contact(
        &self,
        since: usize,
        filter_steps: usize,
        threshold: f64,
        side: Option<([f64; 3], f64, usize)>,
    ) -> PyResult<Option<(f64, [f64; 3], Option<f64>, Option<[f64; 3]>, Option<f64>)>> {
        if filter_steps == 0 {
            return Err(sim_to_py(SimError::parameter(
                "filter_steps",
                "must be >= 1 (the rows the force sensor averages)",
            )));
        }
        if let Some((axis, press_threshold, window)) = side {
            let norm = axis.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !((norm - 1.0).abs() < 1e-6 && press_threshold.is_finite() && window >= 1) {
                return Err(sim_to_py(SimError::parameter(
                    "side",
                    "must be (a unit axis, a finite press threshold, a window >= 1 row)",
                )));
            }
        }
        let Some(tr) = self.episode().traces() else {
            return Ok(None);
        };
        let rule = side.map(|(axis, press_threshold, window)| SideLoadRule {
            axis,
            press_threshold,
            window,
        });
        let r = read_contact(tr, since, filter_steps, threshold, rule.as_ref());
        Ok(Some((
            r.force,
            r.force_vector,
            r.segment_peak,
            r.first_contact,
            r.side_load,
        )))
    }

    /// Recorded traces as a dict of arrays (``None`` unless ``record``), from control step
    /// ``since`` on (0: all; past the end: empty): a closed-loop caller reads one segment
    /// without copying the whole episode again.
    #[pyo3(signature = (since = 0))]
    fn traces<'py>(&self, py: Python<'py>, since: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        let e = self.episode();
        let Some(tr) = e.traces() else {
            return Ok(None);
        };
        let s = since.min(tr.travel.len());
        let n = tr.travel.len() - s;
        let three = |v: &[[f64; 3]]| -> PyResult<Bound<'py, PyArray2<f64>>> {
            let flat: Vec<f64> = v.iter().flatten().copied().collect();
            Ok(numpy::ndarray::Array2::from_shape_vec((v.len(), 3), flat)
                .expect("rows of 3")
                .into_pyarray(py))
        };
        let d = PyDict::new(py);
        d.set_item("p", three(&tr.p[s..])?)?;
        d.set_item("force", three(&tr.force[s..])?)?;
        d.set_item("contact_force", three(&tr.contact_force[s..])?)?;
        d.set_item("travel", PyArray1::from_slice(py, &tr.travel[s..]))?;
        let flat: Vec<f64> = tr.torque[s..].iter().flatten().copied().collect();
        let torque = numpy::ndarray::Array2::from_shape_vec((n, 7), flat).expect("rows of 7");
        d.set_item("torque", torque.into_pyarray(py))?;
        let nq = e.sim().nq;
        let q = numpy::ndarray::Array2::from_shape_vec((n, nq), tr.qpos[s * nq..].to_vec())
            .expect("rows of nq");
        d.set_item("qpos", q.into_pyarray(py))?;
        Ok(Some(d))
    }

    /// ``mj_version()`` of the library the runner uses.
    #[getter]
    fn mujoco_version(&self) -> i32 {
        self.lib.version()
    }
}

/// Runs one segment on each episode, in parallel native threads with the GIL released.
#[pyfunction]
#[pyo3(signature = (episodes, p_d, v_d, stiffness, threads = None))]
pub fn run_native_batch(
    py: Python<'_>,
    episodes: Vec<Bound<'_, PyNativeEpisode>>,
    p_d: Vec<Bound<'_, PyAny>>,
    v_d: Vec<Bound<'_, PyAny>>,
    stiffness: Vec<Bound<'_, PyAny>>,
    threads: Option<usize>,
) -> PyResult<Vec<usize>> {
    let n = episodes.len();
    if p_d.len() != n || v_d.len() != n || stiffness.len() != n {
        return Err(sim_to_py(SimError::shape(
            "run_native_batch",
            format!("one p_d, v_d and stiffness per episode ({n})"),
            format!("{}, {} and {}", p_d.len(), v_d.len(), stiffness.len()),
        )));
    }
    let inputs = p_d
        .iter()
        .zip(&v_d)
        .zip(&stiffness)
        .map(|((p, v), k)| SegmentInput::read(p, v, k))
        .collect::<PyResult<Vec<_>>>()?;
    let threads = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |v| v.get()))
        .max(1);
    // Move the episodes out of their Python objects for the duration of the call.
    let mut refs = episodes
        .iter()
        .map(|e| e.try_borrow_mut())
        .collect::<Result<Vec<_>, _>>()?;
    let Some(lib) = refs.first().map(|r| r.lib) else {
        return Ok(Vec::new());
    };
    let mut eps: Vec<Episode> = refs
        .iter_mut()
        .map(|r| r.episode.take().expect("episode present"))
        .collect();
    let result = py.detach(|| {
        let segs: Vec<Segment<'_>> = inputs.iter().map(SegmentInput::segment).collect();
        mjsim::run_parallel(lib, &mut eps, &segs, threads)
    });
    for (r, e) in refs.iter_mut().zip(eps) {
        r.episode = Some(e);
    }
    result.map_err(sim_to_py)
}

/// Joint angles (7) that put the tcp at ``target`` with orientation ``quat`` (the home
/// orientation when ``None``), from the ``home`` posture; ``data`` is used as scratch.
#[pyfunction]
#[pyo3(signature = (model, data, library, target, home, quat = None, iterations = 200))]
#[allow(clippy::too_many_arguments)]
pub fn solve_ik_native(
    py: Python<'_>,
    model: &Bound<'_, PyAny>,
    data: &Bound<'_, PyAny>,
    library: &str,
    target: [f64; 3],
    home: [f64; 7],
    quat: Option<[f64; 4]>,
    iterations: usize,
) -> PyResult<[f64; 7]> {
    let lib = Library::load(Path::new(library)).map_err(sim_to_py)?;
    // `model` and `data` are borrowed for this call.
    let mut sim = handle(model, data)?;
    let layout = mjsim::PandaLayout::resolve(lib, &sim).map_err(sim_to_py)?;
    py.detach(|| mjsim::ik::solve_ik(lib, &mut sim, &layout, target, quat, home, iterations))
        .map_err(sim_to_py)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyNativeEpisode>()?;
    m.add_class::<PyControllerGains>()?;
    m.add_class::<PyPressRule>()?;
    m.add_class::<PyExecutionState>()?;
    m.add_function(wrap_pyfunction!(solve_ik_native, m)?)?;
    m.add_function(wrap_pyfunction!(run_native_batch, m)?)?;
    m.add("MUJOCO_HEADER_VERSION", mjsim::bindings::mjVERSION_HEADER)?;
    Ok(())
}
