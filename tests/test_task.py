"""The MuJoCo push-button task: scene, controller, demonstrations, reproduction, baseline."""

from __future__ import annotations

import numpy as np
import pytest

import kmpgym
from kmpgym.sim.episode import PushButtonSim
from kmpgym.sim.scene import TaskContext, build_model
from kmpgym.task import (
    SAFETY_FORCE_LIMIT,
    PushButtonTask,
    ViaPoint,
    generate_demos,
    load_demos,
    run_baseline,
    run_reproduction,
    sample_context,
    save_demos,
)


@pytest.fixture(scope="module")
def task() -> PushButtonTask:
    return PushButtonTask()


def hold(sim: PushButtonSim, target, k: float, seconds: float):
    steps = int(seconds / sim.dt)
    p = np.repeat(np.asarray(target, float)[None], steps, axis=0)
    stiffness = np.repeat(np.eye(3)[None] * k, steps, axis=0)
    return sim.run(p, stiffness, record=True)  # (state, traces)


def test_scene_compiles_with_the_documented_parts():
    m = build_model()
    assert m.nu == 7 and m.nv == 8
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], [87, 87, 87, 87, 12, 12, 12])
    assert m.opt.timestep == pytest.approx(0.002)
    assert m.body("peg").mass[0] == pytest.approx(0.1)


def test_idle_scene_is_stable_and_the_controller_holds_a_pose():
    sim = PushButtonSim(TaskContext())
    target = [0.40, 0.0, 0.40]
    out, tr = hold(sim, target, k=500.0, seconds=2.0)
    assert out.failure is None and tr is not None
    assert np.all(np.isfinite(tr.qpos))
    # Under gravity, with compensation, the tcp stays within 2 mm of the target...
    assert np.linalg.norm(tr.p[-1] - target) < 2e-3
    # ...and does not drift: the last half second moves less than 0.2 mm.
    assert np.ptp(tr.p[-250:], axis=0).max() < 2e-4
    # The untouched button rests at its top stop.
    assert np.abs(tr.travel).max() < 5e-4


def test_reproduction_fails_and_baseline_succeeds_on_the_nominal_context(task):
    task.set_context(TaskContext())
    repro = run_reproduction(task).state
    base = run_baseline(task).state
    ctx = task.context
    assert not repro.pressed and repro.failure is None
    assert repro.max_travel < 0.5 * ctx.press_threshold
    assert base.pressed and base.failure is None
    assert base.hold_time >= 2 * ctx.hold_time
    assert base.peak_force <= SAFETY_FORCE_LIMIT
    assert base.peak_force >= ctx.required_force


def test_executions_are_deterministic(task):
    task.set_context(TaskContext())
    a = run_baseline(task).state.as_dict()
    task.set_context(sample_context(np.random.default_rng(3)))
    run_baseline(task)
    task.set_context(TaskContext())
    assert run_baseline(task).state.as_dict() == a


def test_the_path_follows_a_moved_button(task):
    ctx = TaskContext(button_pos=(0.53, -0.02, 0.22))
    task.set_context(ctx)
    p_d = task.desired_path
    # From the approach on, the path is over the button and ends 30 mm below its cap.
    np.testing.assert_allclose(p_d[-1], [0.53, -0.02, 0.19], atol=2e-3)
    assert np.abs(p_d[900:, :2] - [0.53, -0.02]).max() < 4e-3
    task.set_context(TaskContext())


def test_sampled_contexts_span_the_documented_range():
    rng = np.random.default_rng(0)
    ctxs = [sample_context(rng) for _ in range(200)]
    forces = np.array([c.required_force for c in ctxs])
    pos = np.array([c.button_pos for c in ctxs])
    assert 6.0 <= forces.min() < 8.0 and 28.0 < forces.max() <= 30.0
    assert np.abs(pos - [0.5, 0.0, 0.2]).max() <= 0.03


def test_demonstrations_round_trip_and_the_shipped_file_is_the_generated_set(tmp_path):
    demos = generate_demos(seed=0)
    shipped = load_demos()
    # Regenerating runs the simulation and KMP again: on another CPU (NumPy's AVX-512
    # kernels) or after a change of the core's summation order the positions move by ulps.
    # The shipped file is the generated set to well below a micrometre.
    np.testing.assert_allclose(shipped.position, demos.position, rtol=0, atol=1e-9)
    assert demos.position.shape == (5, 200, 3) and demos.stiffness.shape == (5, 200, 3, 3)
    np.testing.assert_array_equal(demos.stiffness[0, 0], [[200, 0, 50], [0, 200, 0], [50, 0, 200]])
    save_demos(demos, tmp_path / "d.npz")
    back = load_demos(tmp_path / "d.npz")
    # A file round trip is lossless on any machine: exact.
    np.testing.assert_array_equal(back.time, demos.time)
    np.testing.assert_array_equal(back.stiffness, demos.stiffness)
    np.savez(tmp_path / "bad.npz", format="something", version=1)
    with pytest.raises(kmpgym.SkillFormatError):
        load_demos(tmp_path / "bad.npz")


@pytest.mark.parametrize(
    "change",
    [
        {"button_pos": (0.9, 0.0, 0.2)},
        {"button_pos": (0.5, 0.0, np.nan)},
        {"spring_stiffness": -5.0},
        {"press_threshold": 0.02},
        {"hold_time": -1.0},
        {"preload": np.inf},
    ],
)
def test_bad_contexts_raise_invalid_context_error(change):
    with pytest.raises(kmpgym.InvalidContextError):
        TaskContext(**change)


def test_bad_stiffness_profiles(task):
    task.set_context(TaskContext())
    steps = len(task.desired_path)
    bad = np.repeat(np.diag([200.0, 200.0, -5.0])[None], steps, axis=0)
    with pytest.raises(kmpgym.NotSpdError) as e:
        task.sim.run(task.desired_path, bad)
    assert e.value.min_eigenvalue == pytest.approx(-5.0)
    asym = np.repeat(np.array([[200.0, 10.0, 0], [0, 200, 0], [0, 0, 200]])[None], steps, axis=0)
    with pytest.raises(kmpgym.NotSymmetricError):
        task.sim.run(task.desired_path, asym)
    nan = np.repeat(np.eye(3)[None] * 200, steps, axis=0)
    nan[100, 2, 2] = np.nan
    out, traces = task.sim.run(task.desired_path, nan)
    assert traces is None
    assert not out.pressed and "non-finite" in out.failure
    with pytest.raises(kmpgym.NotSpdError):
        task.prior.stiffness_profile(task.desired_path, [ViaPoint(0.5, -np.eye(3))])
    failed = task.attempt([ViaPoint(0.5, -np.eye(3))]).state
    assert not failed.pressed and "stiffness profile" in failed.failure


def test_an_unstable_simulation_ends_as_failed():
    sim = PushButtonSim(TaskContext())
    # A 50 ms step with a huge stiffness towards a far target makes the integrator diverge.
    sim.model.opt.timestep = sim.dt = 0.05
    out, _ = hold(sim, [0.6, 0.2, 0.2], k=1e5, seconds=5.0)
    assert not out.pressed
    assert out.failure is not None and "unstable" in out.failure
    assert np.isfinite(out.max_travel) and out.max_travel < 0.024


def test_old_package_name_still_imports_with_a_deprecation_warning():
    import importlib
    import sys

    import kmpgym.task.attempts
    import kmpgym.task.hand_set

    sys.modules.pop("kmpgym.pushbutton", None)
    with pytest.warns(DeprecationWarning, match="renamed kmpgym.task"):
        old = importlib.import_module("kmpgym.pushbutton")
    assert importlib.import_module("kmpgym.pushbutton.task") is kmpgym.task.attempts
    assert importlib.import_module("kmpgym.pushbutton.baseline") is kmpgym.task.hand_set
    assert old.PushButtonTask is kmpgym.task.attempts.PushButtonTask
