"""The native (Rust) episode runner against the NumPy reference, and its edges: bounded loops,
MuJoCo errors, foreign objects, one caller per simulation (cases that could hang or take the
interpreter with them run in a fresh interpreter)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time

import mujoco
import numpy as np
import pytest
from isolated import expect_line, run_isolated

import kmpgym
from kmpgym._spdkmp import (
    MUJOCO_HEADER_VERSION,
    ControllerGains,
    ExecutionState,
    NativeEpisode,
    PressRule,
)
from kmpgym.envs.push_button import PushButtonViaSPDEnv
from kmpgym.errors import InvalidModelError, NonFiniteError, ShapeError
from kmpgym.sim.episode import (
    HOME_TUPLE,
    MAX_JOINT_SPEED,
    TRAVEL_LIMIT,
    PushButtonSim,
    desired_velocity,
    mujoco_library,
    run_batch,
)
from kmpgym.sim.scene import TaskContext
from kmpgym.task import BASELINE_VIA_POINTS

RELATIVE = 1e-9


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= RELATIVE * max(abs(a), abs(b), 1e-12)


def test_native_and_python_runners_agree_on_20_contexts() -> None:
    """20 contexts × {reproduction, baseline, 3 random actions}: the same outcome."""
    native = PushButtonViaSPDEnv(runner="native")
    python = PushButtonViaSPDEnv(runner="python")
    rng = np.random.default_rng(0)
    compared = 0
    for seed in range(20):
        native.reset(seed=seed)
        python.reset(seed=seed)
        actions = [rng.uniform(-1, 1, native.action_space.shape) for _ in range(3)]
        for points in [[], list(BASELINE_VIA_POINTS)] + [native.via_points(a) for a in actions]:
            on = native.task.attempt(points).state
            op = python.task.attempt(points).state
            assert on.pressed == op.pressed, (seed, on, op)
            assert on.failure == op.failure
            for field in ("max_travel", "peak_force", "hold_time"):
                assert _close(getattr(on, field), getattr(op, field)), (seed, field, on, op)
            compared += 1
    assert compared == 100


def test_segments_equal_one_run_and_traces_match() -> None:
    sim_a = PushButtonSim(TaskContext(), runner="native")
    sim_b = PushButtonSim(TaskContext(), runner="python")
    env = PushButtonViaSPDEnv()
    p_d = env.task.desired_path
    k = env.task.stiffness_profile(BASELINE_VIA_POINTS)
    v_d = desired_velocity(p_d, sim_a.dt)
    whole, whole_traces = sim_b.run(p_d, k, record=True)
    execution = sim_a.begin(p_d[0], record=True)
    for lo in range(0, len(p_d), 125):  # 16 segments of 0.25 s
        execution.run(p_d[lo : lo + 125], v_d[lo : lo + 125], k[lo : lo + 125])
    seg, seg_traces = execution.state(), execution.traces()
    assert seg.steps == len(p_d)
    assert seg.pressed == whole.pressed
    assert _close(seg.peak_force, whole.peak_force)
    assert seg_traces is not None and whole_traces is not None
    np.testing.assert_allclose(seg_traces.qpos, whole_traces.qpos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(seg_traces.travel, whole_traces.travel, rtol=0, atol=1e-9)
    np.testing.assert_allclose(seg_traces.force, whole_traces.force, rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize("runner", ["native", "python"])
def test_recorded_since_is_the_tail_of_the_traces(runner: str) -> None:
    sim = PushButtonSim(TaskContext(), runner=runner)
    env = PushButtonViaSPDEnv()
    p_d = env.task.desired_path[:300]
    k = env.task.stiffness_profile()[:300]
    execution = sim.begin(p_d[0], record=True)
    execution.run(p_d, desired_velocity(p_d, sim.dt), k)
    whole = execution.recorded_since(0)
    tail = execution.recorded_since(250)
    assert set(tail) == set(whole)
    for key, rows in whole.items():
        # One run read twice: the same numbers, not merely close ones.
        np.testing.assert_array_equal(tail[key], rows[250:])
    assert all(len(v) == 0 for v in execution.recorded_since(10_000).values())
    # Both runners describe the state with the one native type.
    state = execution._impl.state()
    assert type(state) is ExecutionState and state.steps == 300
    assert repr(state).startswith("ExecutionState(pressed=")


def test_batch_equals_serial_runs() -> None:
    contexts = [TaskContext(button_pos=(0.5 + 0.01 * i, 0.0, 0.2)) for i in range(3)]
    env = PushButtonViaSPDEnv()
    sims, paths, profiles = [], [], []
    for c in contexts:
        env.task.set_context(c)
        sims.append(PushButtonSim(c))
        paths.append(env.task.desired_path)
        profiles.append(env.task.stiffness_profile(BASELINE_VIA_POINTS))
    batch = run_batch(sims, paths, profiles, threads=2)
    serial = [s.run(p, k) for s, p, k in zip(sims, paths, profiles, strict=True)]
    for (a, _), (b, _) in zip(batch, serial, strict=True):
        assert a == b  # same machine, same code path: identical


def _native(sim: PushButtonSim, **kw: object) -> NativeEpisode:
    return _episode(sim.model, sim.data, **kw)


def _episode(model: object, data: object, **kw: object) -> NativeEpisode:
    rule = dict(threshold=0.008, hold_time=0.2, travel_limit=TRAVEL_LIMIT,
                max_joint_speed=MAX_JOINT_SPEED)  # fmt: skip
    gains: dict[str, object] = {}
    record = bool(kw.pop("record", False))
    for k, v in kw.items():
        (rule if k in rule else gains)[k] = v  # type: ignore[index]
    return NativeEpisode(
        model,
        data,
        mujoco_library(),
        ControllerGains(**gains),  # type: ignore[arg-type]
        PressRule(**rule),  # type: ignore[arg-type]
        (0.0,) * 7,
        record,
    )


def test_struct_layout_matches_the_python_binding() -> None:
    """Fields read through the generated bindings equal those of the mujoco package."""
    assert mujoco.mj_version() == MUJOCO_HEADER_VERSION
    sim = PushButtonSim(TaskContext())
    ep = _native(sim)
    assert ep.mujoco_version == mujoco.mj_version()
    env = PushButtonViaSPDEnv()
    p_d = env.task.desired_path[:1500]
    k = env.task.stiffness_profile(BASELINE_VIA_POINTS)[:1500]
    sim.reset(p_d[0])
    ep = _native(sim, record=True)
    ep.run(p_d, desired_velocity(p_d, sim.dt), k)
    tr = ep.traces()
    assert tr is not None
    # qpos (nq), the tcp site position (site_xpos), the contact (ncon, geom ids, frame):
    np.testing.assert_array_equal(tr["qpos"][-1], sim.data.qpos)  # same memory, bitwise
    np.testing.assert_array_equal(tr["p"][-1], sim.data.site_xpos[sim.model.site("tcp").id])
    assert sim.data.ncon > 0  # pressing: the contact force is read through mjContact
    from kmpgym.sim.reference import contact_force_on

    fc = contact_force_on(sim.model, sim.data, sim.peg, sim.cap_body)
    np.testing.assert_allclose(tr["contact_force"][-1], fc, rtol=1e-12, atol=1e-12)


def test_bad_models_and_inputs_are_typed_errors() -> None:
    bare = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    with pytest.raises(InvalidModelError, match="joint1"):
        _episode(bare, mujoco.MjData(bare))
    with pytest.raises(kmpgym.InvalidParameterError, match="MjModel"):
        _episode(object(), object())  # a type error, checked before any address is read
    sim = PushButtonSim(TaskContext())
    sim.reset(np.array([0.4, 0.0, 0.4]))
    ep = _native(sim)
    with pytest.raises(ShapeError):
        ep.run(np.zeros((5, 3)), np.zeros((4, 3)), np.zeros((5, 3, 3)))
    k = np.tile(np.eye(3) * 200, (5, 1, 1))
    k[2, 0, 0] = np.nan
    with pytest.raises(NonFiniteError):
        ep.run(np.zeros((5, 3)), np.zeros((5, 3)), k)


def test_exploding_simulation_is_a_failed_execution() -> None:
    """An absurd stiffness blows the simulation up: a failure with a reason, both runners."""
    for runner in ("native", "python"):
        sim = PushButtonSim(TaskContext(), runner=runner)
        env = PushButtonViaSPDEnv()
        p_d = env.task.desired_path
        k = np.tile(np.eye(3) * 1e9, (len(p_d), 1, 1))
        out, _ = sim.run(p_d, k)
        assert not out.pressed and out.failure is not None and "unstable" in out.failure


def test_random_and_extreme_actions_never_crash_the_process() -> None:
    """500 random and extreme actions (±1 corners, NaN) in a subprocess: no crash, finite
    rewards."""
    code = textwrap.dedent(
        """
        import numpy as np
        from kmpgym.envs.push_button import PushButtonViaSPDEnv
        env = PushButtonViaSPDEnv()
        rng = np.random.default_rng(1)
        n = env.action_space.shape[0]
        rewards = []
        for i in range(500):
            env.reset(seed=i)
            kind = i % 4
            if kind == 0:
                a = rng.uniform(-1, 1, n)
            elif kind == 1:
                a = rng.choice([-1.0, 1.0], n)
            elif kind == 2:
                a = np.full(n, np.nan)
            else:
                a = rng.uniform(-1e6, 1e6, n)
            _, r, *_ = env.step(a.astype(np.float32))
            rewards.append(r)
        assert np.all(np.isfinite(rewards)), rewards
        print("ok", len(rewards))
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "ok 500" in out.stdout


def test_native_ik_equals_the_numpy_reference() -> None:
    from kmpgym._spdkmp import solve_ik_native
    from kmpgym.sim.episode import HOME_TUPLE
    from kmpgym.sim.reference import solve_ik

    sim = PushButtonSim(TaskContext())
    for target in ([0.4, 0.0, 0.4], [0.45, 0.05, 0.3], [0.55, -0.08, 0.25]):
        q_ref = solve_ik(sim.model, np.array(target))
        q = solve_ik_native(sim.model, sim.data, mujoco_library(), target, HOME_TUPLE)
        np.testing.assert_allclose(q, q_ref, rtol=0, atol=1e-9)


def test_ik_with_a_nan_quaternion_is_refused_not_a_hang() -> None:
    out = run_isolated(
        """
        s = PushButtonSim(TaskContext())
        try:
            solve_ik_native(s.model, s.data, mujoco_library(), (0.5, 0, 0.3), HOME_TUPLE,
                            quat=(float("nan"),) * 4)
        except kmpgym.InvalidParameterError as e:
            print("refused:", e.name)
        """
    )
    expect_line(out, "refused: quat")


@pytest.mark.parametrize("runner", ["native", "python"])
def test_an_unreachable_start_is_a_convergence_error_in_both_runners(runner: str) -> None:
    out = run_isolated(
        f"""
        s = PushButtonSim(TaskContext(), runner={runner!r})
        try:
            s.begin(np.array([1e306, 0.0, 0.0]))
        except kmpgym.ConvergenceError as e:
            print("typed:", e.what)
        """
    )
    expect_line(out, "typed: inverse kinematics")


@pytest.mark.parametrize("runner", ["native", "python"])
def test_a_path_beyond_double_precision_is_a_failed_outcome(runner: str) -> None:
    sim = PushButtonSim(TaskContext(), runner=runner)
    execution = sim.begin(np.array([0.5, 0.0, 0.3]))
    n = 50
    steps = execution.run(
        np.full((n, 3), 1e308), np.zeros((n, 3)), np.tile(np.eye(3) * 500.0, (n, 1, 1))
    )
    state = execution.state()
    assert steps == 0 and not state.pressed
    assert state.failure is not None and "non-finite control torque" in state.failure


def test_the_ik_iteration_count_is_bounded() -> None:
    sim = PushButtonSim(TaskContext())
    from kmpgym._spdkmp import solve_ik_native

    with pytest.raises(kmpgym.InvalidParameterError, match="iterations"):
        solve_ik_native(
            sim.model, sim.data, mujoco_library(), (0.5, 0, 0.3), HOME_TUPLE, iterations=10**9
        )


def test_data_of_another_model_and_foreign_objects_are_refused_not_a_segfault() -> None:
    out = run_isolated(
        """
        s = PushButtonSim(TaskContext())
        other = mujoco.MjModel.from_xml_string(
            '<mujoco><worldbody><body><freejoint/><geom size=".1"/></body></worldbody></mujoco>')
        class Fake:
            _address = 12345
        for model, data in [(s.model, mujoco.MjData(other)), (Fake(), s.data), (s.model, Fake())]:
            try:
                solve_ik_native(model, data, mujoco_library(), (0.5, 0, 0.3), HOME_TUPLE)
            except kmpgym.InvalidParameterError as e:
                print("refused:", e.name)
        s.data = mujoco.MjData(other)  # reassigned behind the simulation's back
        try:
            s.begin(np.array([0.5, 0.0, 0.3]))
        except kmpgym.KmpgymError as e:
            print("refused begin:", type(e).__name__)
        """
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.count("refused: data") == 2 and "refused: model" in out.stdout
    assert "refused begin:" in out.stdout


def test_a_second_library_path_is_refused() -> None:
    sim = PushButtonSim(TaskContext())
    from kmpgym._spdkmp import solve_ik_native

    solve_ik_native(sim.model, sim.data, mujoco_library(), (0.5, 0, 0.3), HOME_TUPLE)
    with pytest.raises(kmpgym.MujocoLibraryError, match="already uses MuJoCo"):
        solve_ik_native(sim.model, sim.data, "/bin/ls", (0.5, 0, 0.3), HOME_TUPLE)


@pytest.mark.parametrize("runner", ["native", "python"])
def test_a_mujoco_error_in_the_step_loop_is_a_simulation_error(runner: str) -> None:
    out = run_isolated(
        f"""
        ctx = TaskContext()
        xml = scene_xml(ctx)
        i = xml.index(">", xml.index("<mujoco")) + 1
        small = mujoco.MjModel.from_xml_string(xml[:i] + '<size memory="6K"/>' + xml[i:])
        sim = PushButtonSim(ctx, runner={runner!r})
        sim.model, sim.data = small, mujoco.MjData(small)
        b = np.asarray(ctx.button_pos)
        p = np.linspace(b + [0, 0, 0.08], b - [0, 0, 0.02], 400)
        try:
            sim.run(p, np.tile(np.eye(3) * 800.0, (400, 1, 1)))
        except kmpgym.SimulationError as e:
            print("typed:", "mj_stackAlloc" in str(e))
        d = mujoco.MjData(small)
        mujoco.mj_step(small, d)
        print("timer back:", d.timer[mujoco.mjtTimer.mjTIMER_STEP].duration > 0)
        print("alive")
        """
    )
    expect_line(out, "typed: True")
    expect_line(out, "timer back: True")
    assert "alive" in out.stdout


def test_the_native_runner_leaves_mujocos_timer_as_it_found_it() -> None:
    """The runner pauses the profiling timer the ``mujoco`` package installs (``mjcb_time``)
    while it steps, and puts it back: the package's ``data.timer`` still measures after."""
    sim = PushButtonSim(TaskContext(), runner="native")
    b = np.asarray(TaskContext().button_pos)
    p = np.linspace(b + np.array([0, 0, 0.08]), b + np.array([0, 0, 0.02]), 200)
    k = np.tile(np.eye(3) * 500.0, (200, 1, 1))
    done = threading.Event()

    def run_in_thread() -> None:
        PushButtonSim(TaskContext(), runner="native").run(p, k)
        done.set()

    worker = threading.Thread(target=run_in_thread)
    worker.start()
    sim.run(p, k)
    worker.join()
    assert done.is_set()
    d = mujoco.MjData(sim.model)
    mujoco.mj_step(sim.model, d)
    timer = d.timer[mujoco.mjtTimer.mjTIMER_STEP]
    assert timer.number == 1 and timer.duration > 0


def test_a_mujoco_error_in_a_native_batch_is_a_simulation_error() -> None:
    out = run_isolated(
        """
        from kmpgym.sim.episode import run_batch
        ctx = TaskContext()
        xml = scene_xml(ctx)
        i = xml.index(">", xml.index("<mujoco")) + 1
        small = mujoco.MjModel.from_xml_string(xml[:i] + '<size memory="6K"/>' + xml[i:])
        sims = [PushButtonSim(ctx), PushButtonSim(ctx)]
        sims[1].model, sims[1].data = small, mujoco.MjData(small)
        b = np.asarray(ctx.button_pos)
        p = np.linspace(b + [0, 0, 0.08], b - [0, 0, 0.02], 300)
        k = np.tile(np.eye(3) * 800.0, (300, 1, 1))
        try:
            run_batch(sims, [p, p], [k, k], threads=2)
        except kmpgym.SimulationError:
            print("typed")
        """
    )
    expect_line(out, "typed")


def test_one_sim_used_from_three_threads_refuses_the_extra_callers() -> None:
    """PushButtonSim and Execution are public: begin() (reset, IK, mj_forward) racing
    another thread's run segfaulted in 5 of 8 runs; now the extra callers are refused."""
    out = run_isolated(
        """
        import threading
        import numpy as np
        from kmpgym.sim.episode import PushButtonSim
        from kmpgym.sim.scene import TaskContext
        sim = PushButtonSim(TaskContext())
        start = np.array([0.5, 0.0, 0.3])
        p = np.tile(start, (400, 1))
        k = np.tile(np.eye(3) * 300.0, (400, 1, 1))
        refused, others = [], []
        def work():
            for _ in range(8):
                try:
                    sim.run(p, k)
                    execution = sim.begin(start)
                    execution.run(p[:50], np.zeros((50, 3)), k[:50])
                    sim.set_context(TaskContext())
                except kmpgym.ConcurrentUseError:
                    refused.append(1)
                except Exception as e:
                    others.append(type(e).__name__)
        threads = [threading.Thread(target=work) for _ in range(3)]
        [t.start() for t in threads]; [t.join() for t in threads]
        print("survived", len(refused) > 0, sorted(set(others)))
        """,
        timeout=300,
    )
    expect_line(out, "survived True []")


def test_two_native_calls_on_one_data_are_refused() -> None:
    """The runner's own guard, below the envs' locks: one MjData, one native stepper."""
    sim = PushButtonSim(TaskContext())
    first = sim.begin(np.array([0.5, 0.0, 0.3]))
    second = first.native
    assert second is not None
    from kmpgym._spdkmp import NativeEpisode

    other = NativeEpisode(
        sim.model, sim.data, mujoco_library(), sim.gains, sim.press_rule(), HOME_TUPLE
    )
    n = 150_000  # ~1 s of native stepping with the GIL released
    p = np.tile([0.5, 0.0, 0.3], (n, 1))
    k = np.tile(np.eye(3) * 300.0, (n, 1, 1))
    seen: list[str] = []
    t = threading.Thread(target=lambda: second.run(p, np.zeros((n, 3)), k))
    t.start()
    time.sleep(0.2)  # the long run holds the data now
    try:
        other.run(p[:2], np.zeros((2, 3)), k[:2])
    except kmpgym.ConcurrentUseError:
        seen.append("refused")
    t.join()
    assert seen == ["refused"]


def test_execution_run_checks_spd_like_the_whole_profile_run() -> None:
    sim = PushButtonSim(TaskContext())
    execution = sim.begin(np.array([0.5, 0.0, 0.3]))
    n = 20
    p = np.tile([0.5, 0.0, 0.3], (n, 1))
    with pytest.raises(kmpgym.NotSpdError):
        execution.run(p, np.zeros((n, 3)), np.tile(-1000.0 * np.eye(3), (n, 1, 1)))
    with pytest.raises(kmpgym.NonFiniteError):
        execution.run(p, np.full((n, 3), np.nan), np.tile(np.eye(3), (n, 1, 1)))


@pytest.mark.parametrize("runner", ["native", "python"])
def test_the_contact_reading_equals_its_numpy_reference(runner: str) -> None:
    """A tilted, side-loaded press read segment by segment: the runner's reading (native:
    from the recorded rows in Rust, no copy) against ``read_contact_rows`` of the same rows;
    the force filter bitwise (NumPy's summation order), the side load to rounding."""
    from kmpgym.sim.scene import ConeGuide, rotation_from_z
    from kmpgym.sim.sensing import read_contact_rows
    from kmpgym.task.attempts import PushButtonTask, side_load_rule, tilted_axis

    context = TaskContext(axis=tuple(tilted_axis(15.0, 0.5)))
    task = PushButtonTask(context=context, runner=runner, guide=ConeGuide())
    n = np.asarray(context.axis) / np.linalg.norm(context.axis)
    k = rotation_from_z(n) @ np.diag([300.0, 300.0, 1200.0]) @ rotation_from_z(n).T
    p_d = task.desired_path
    v_d = desired_velocity(p_d, task.sim.dt)
    rule = side_load_rule(n, context.press_threshold, task.sim.dt)
    execution = task.sim.begin(p_d[0], record=True)
    pressed = contacts = 0
    for lo in range(0, len(p_d), 125):
        execution.run(p_d[lo : lo + 125], v_d[lo : lo + 125], np.repeat(k[None], 125, 0))
        got = execution.read_contact(lo, 10, 1.0, rule)
        want = read_contact_rows(execution.recorded_since(0), lo, 10, 1.0, rule)
        assert got.force == want.force and got.segment_peak == want.segment_peak
        np.testing.assert_array_equal(got.force_vector, want.force_vector)
        assert (got.first_contact is None) == (want.first_contact is None)
        if want.first_contact is not None:
            np.testing.assert_array_equal(got.first_contact, want.first_contact)
            contacts += 1
        assert got.side_load == pytest.approx(want.side_load, rel=1e-12, abs=1e-12)
        pressed += want.side_load > 0
    assert contacts >= 1 and pressed >= 1  # the segments saw a contact and a press
    empty = execution.read_contact(len(p_d), 10, 1.0)
    assert empty.force == 0.0 and empty.segment_peak is None and empty.side_load is None
    with pytest.raises(ValueError, match="record=True"):
        task.sim.begin(p_d[0]).read_contact(0, 10, 1.0)
