"""The edges of an adversarial pass over the native runner, the envs and the commands: every
case that hung, crashed or lost data now gives a typed error, a failed outcome or a clean
exit. Cases that could hang or take the interpreter with them run in a subprocess with a
timeout."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import kmpgym
from kmpgym import Gmm
from kmpgym.sim.episode import HOME_TUPLE, PushButtonSim, mujoco_library
from kmpgym.sim.scene import TaskContext

ROOT = Path(__file__).resolve().parents[1]
PRELUDE = """
import numpy as np, mujoco, kmpgym
from kmpgym._spdkmp import solve_ik_native, NativeEpisode
from kmpgym.sim.episode import HOME_TUPLE, PushButtonSim, mujoco_library
from kmpgym.sim.scene import TaskContext, scene_xml
"""


def run_python(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``python ARGS`` in a fresh interpreter; a hang fails the test (timeout), a crash shows
    as a negative return code."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT
    )


def run_isolated(body: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return run_python("-c", PRELUDE + textwrap.dedent(body), timeout=timeout)


def expect_line(out: subprocess.CompletedProcess[str], text: str) -> None:
    assert out.returncode == 0, f"rc={out.returncode}\n{out.stderr[-3000:]}"
    assert text in out.stdout, out.stdout + out.stderr[-2000:]


# -- 1, 2: native loops are bounded ---------------------------------------------------------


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
    outcome = execution.outcome()
    assert steps == 0 and not outcome.pressed
    assert outcome.failure is not None and "non-finite control torque" in outcome.failure


def test_the_ik_iteration_count_is_bounded() -> None:
    sim = PushButtonSim(TaskContext())
    from kmpgym._spdkmp import solve_ik_native

    with pytest.raises(kmpgym.InvalidParameterError, match="iterations"):
        solve_ik_native(
            sim.model, sim.data, mujoco_library(), (0.5, 0, 0.3), HOME_TUPLE, iterations=10**9
        )


# -- 4: a native call never dereferences a foreign object or a mismatched pair ---------------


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


# -- 5: MuJoCo's errors are exceptions, not exit() ---------------------------------------------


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
        print("alive")
        """
    )
    expect_line(out, "typed: True")
    assert "alive" in out.stdout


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


# -- 6: one env, several threads: a clean error, never a crash ---------------------------------


@pytest.mark.parametrize("env_id", ["kmpgym/PushButtonViaSPD-v0", "kmpgym/PushButtonReplanSPD-v0"])
def test_an_env_stepped_from_four_threads_refuses_the_extra_callers(env_id: str) -> None:
    out = run_isolated(
        f"""
        import threading, gymnasium as gym
        env = gym.make({env_id!r}).unwrapped
        env.reset(seed=0)
        errors, others = [], []
        def work():
            for _ in range(6):
                try:
                    _, _, term, trunc, _ = env.step(env.action_space.sample())
                    if term or trunc:
                        env.reset()
                except kmpgym.ConcurrentUseError:
                    errors.append(1)
                except Exception as e:  # the episode-ended ResetNeeded of a lost race
                    others.append(type(e).__name__)
        threads = [threading.Thread(target=work) for _ in range(4)]
        [t.start() for t in threads]; [t.join() for t in threads]
        print("survived", len(errors) > 0, set(others) <= {{"ResetNeeded"}})
        """,
        timeout=300,
    )
    expect_line(out, "survived True True")


def test_a_vector_env_stepped_from_three_threads_survives() -> None:
    out = run_isolated(
        """
        import threading, gymnasium as gym
        venv = gym.make_vec("kmpgym/PushButtonViaSPD-v0", num_envs=2,
                            vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        refused = []
        def work():
            for _ in range(4):
                try:
                    venv.step(venv.action_space.sample())
                except kmpgym.ConcurrentUseError:
                    refused.append(1)
        threads = [threading.Thread(target=work) for _ in range(3)]
        [t.start() for t in threads]; [t.join() for t in threads]
        print("survived", len(refused) > 0)
        """,
        timeout=300,
    )
    expect_line(out, "survived True")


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


# -- 9, 11, 13: the envs report failures and refuse bad calls ----------------------------------


def test_replan_overflow_in_box_is_a_failed_decision_not_an_escape() -> None:
    env = gym.make(
        "kmpgym/PushButtonReplanSPD-v0", action={"max_log_ratio": 1e6, "tangent_scale": 1e6}
    )
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.ones(7, np.float32))
    assert terminated and info["failure"].startswith("replan:") and np.isfinite(reward)


def test_one_shot_unbuildable_profile_is_a_failed_attempt() -> None:
    env = gym.make("kmpgym/PushButtonViaSPD-v0", action={"via_covariance": 1e-300})
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert terminated and info["failure"] is not None and np.isfinite(reward)
    assert not info["is_success"]


def test_execution_run_checks_spd_like_the_whole_profile_run() -> None:
    sim = PushButtonSim(TaskContext())
    execution = sim.begin(np.array([0.5, 0.0, 0.3]))
    n = 20
    p = np.tile([0.5, 0.0, 0.3], (n, 1))
    with pytest.raises(kmpgym.NotSpdError):
        execution.run(p, np.zeros((n, 3)), np.tile(-1000.0 * np.eye(3), (n, 1, 1)))
    with pytest.raises(kmpgym.NonFiniteError):
        execution.run(p, np.full((n, 3), np.nan), np.tile(np.eye(3), (n, 1, 1)))


@pytest.mark.parametrize("env_id", ["kmpgym/PushButtonViaSPD-v0", "kmpgym/PushButtonReplanSPD-v0"])
def test_wrong_size_and_complex_actions_raise_nan_actions_fail(env_id: str) -> None:
    env = gym.make(env_id, disable_env_checker=True)
    env.reset(seed=0)
    shape = env.action_space.shape
    with pytest.raises(kmpgym.ShapeError):
        env.step(np.zeros(shape[0] + 3, np.float32))
    with pytest.raises(kmpgym.InvalidParameterError, match="complex"):
        env.step(np.zeros(shape, complex))
    _, _, terminated, _, info = env.step(np.full(shape, np.nan, np.float32))
    assert terminated and info["failure"].startswith("action:")


@pytest.mark.parametrize("env_id", ["kmpgym/PushButtonViaSPD-v0", "kmpgym/PushButtonReplanSPD-v0"])
def test_reset_options_are_checked(env_id: str) -> None:
    env = gym.make(env_id, disable_env_checker=True)
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(options="context")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="accepted: context"):
        env.reset(options={"contxt": TaskContext()})
    env.reset(options={"context": TaskContext()})


def test_gmm_far_from_the_data_is_typed_not_nan() -> None:
    gmm = Gmm(2, seed=0)
    gmm.fit(np.random.default_rng(0).normal(size=(100, 2)))
    assert np.all(np.isfinite(gmm.predict_proba(np.array([[1e10, 0.0]]))))
    with pytest.raises(kmpgym.NumericalOverflowError):
        gmm.predict_proba(np.array([[1e200, 0.0]]))


# -- 10: every float argument is finite and in its range ---------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {"decision_period": 1e-9},
        {"decision_period": 10.0},
        {"offset_range": (0.25, float("inf"))},
        {"offset_range": (0.0, 0.5)},
        {"first_decision": 3.999},
        {"first_decision": 1e-5},
        {"first_decision": float("nan")},
        {"progress_weight": float("nan")},
        {"success_bonus": float("inf")},
        {"effort_weight": -1.0},
        {"action": {"stiffness_range": (1e307, 1.7e308)}},
        {"family": {"safety_force_limit": float("nan")}},
    ],
)
def test_replan_constructor_refuses_out_of_range_floats(kwargs: dict) -> None:
    name, value = next(iter(kwargs.items()))
    if isinstance(value, dict):  # a field of the family or the action: named itself
        name = next(iter(value))
    with pytest.raises(ValueError, match=name):
        gym.make("kmpgym/PushButtonReplanSPD-v0", **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"force_penalty_weight": float("nan")},
        {"action": {"stiffness_range": (1e307, 1.7e308)}},
        {"n_via": 0},
        {"n_via": 2.5},
        {"family": {"position_range": (0.1,)}},
        {"family": {"force_range": 3.0}},
        {"prior": object()},
    ],
)
def test_one_shot_constructor_refuses_out_of_range_values(kwargs: dict) -> None:
    name, value = next(iter(kwargs.items()))
    if isinstance(value, dict):  # a field of the family or the action: named itself
        name = next(iter(value))
    with pytest.raises(ValueError, match=name):
        gym.make("kmpgym/PushButtonViaSPD-v0", **kwargs)


# -- 12: the vector env is all or nothing ------------------------------------------------------


def test_vector_env_step_is_all_or_nothing() -> None:
    venv = gym.make_vec(
        "kmpgym/PushButtonReplanSPD-v0", num_envs=2, vectorization_mode="vector_entry_point"
    )
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 7), np.float32))  # never reset: refused before any env steps
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="complex"):
        venv.step(np.zeros((2, 7), complex))
    env0 = venv.unwrapped.envs[0]  # type: ignore[attr-defined]
    before = env0.time
    bad = np.zeros((2, 7), np.float32)
    original = venv.unwrapped.envs[1].step  # type: ignore[attr-defined]

    def explode(action: object) -> object:
        raise RuntimeError("boom")

    venv.unwrapped.envs[1].step = explode  # type: ignore[attr-defined]
    with pytest.raises(RuntimeError, match="env 1 raised RuntimeError"):
        venv.step(bad)
    venv.unwrapped.envs[1].step = original  # type: ignore[attr-defined]
    assert env0.time > before  # env 0 did step: its result is declared lost ...
    with pytest.raises(gym.error.ResetNeeded):  # ... and the vector env says so
        venv.step(bad)
    venv.reset(seed=1)
    venv.step(bad)
    venv.close()


# -- 7, 8, 15: the commands ---------------------------------------------------------------------


def run_command(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return run_python("-m", *args, timeout=timeout)


def one_line_refusal(out: subprocess.CompletedProcess[str], text: str) -> None:
    assert out.returncode != 0, out.stdout[-2000:]
    assert "Traceback" not in out.stderr, out.stderr[-3000:]
    assert text in out.stderr, out.stderr[-3000:]


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["agents.train", "--n-timesteps", "-5"], "--n-timesteps must be > 0"),
        (["agents.train", "--eval-freq", "-5"], "--eval-freq must be > 0"),
        (["agents.train", "--eval-episodes", "0"], "--eval-episodes must be > 0"),
        (["agents.train", "--env", "CartPole-v1"], "unknown env id 'CartPole-v1'"),
        (["agents.evaluate", "--episodes", "0"], "--episodes must be > 0"),
        (["agents.evaluate", "--episodes", "-3"], "--episodes must be > 0"),
        (["agents.optimize", "--env-kwargs", "[1]"], "must be a JSON object"),
        (["agents.optimize", "--env-kwargs", "null"], "must be a JSON object"),
        (["agents.sweep", "--env-kwargs", "[1]"], "must be a JSON object"),
        (["agents.sweep", "--env-kwargs", '{"n_via": [2, 2]}'], "lists 2 twice"),
        (["agents.sweep", "--algos", "sac", "sac"], "--algos lists 'sac' twice"),
        (["agents.sweep", "--n-timesteps", "100", "100"], "lists 100 twice"),
        (["agents.sweep", "--n-timesteps", "-5"], "--n-timesteps must be >= 1"),
        (["agents.sweep", "--cpus-per-trial", "64"], "exceeds the"),
        (["agents.sweep", "--cpus-per-trial", "nan"], "--cpus-per-trial must be > 0"),
        (
            ["agents.sweep", "--algos", "ppo", "--env-ids", "kmpgym/PushButtonTiltedReplanSPD-v1"],
            "has no entry for kmpgym/PushButtonTiltedReplanSPD-v1",
        ),
        (["agents.sweep", "--name", "../elsewhere"], "give a plain folder name"),
        (["agents.optimize", "--env", "kmpgym/PushButtonReplanSPD-v0"], "closed-loop id"),
        (["agents.optimize", "--env-kwargs", '{"n_via": 99}'], "n_via must be an integer"),
        (["agents.tilted", "--runs", "/nonexistent/run"], "not a finished agents.train run"),
        (["agents.train", "--env-kwargs", '{"action": "upper"}'], "action must be one of"),
        (["agents.train", "--env-kwargs", '{"family": {"tilt": 3}}'], "unknown field"),
        (["agents.grid_oracle", "--env", "kmpgym/PushButtonTiltedReplanSPD-v1"], "closed-loop"),
        (
            ["agents.structured_oracle", "--env", "kmpgym/PushButtonTiltedReplanSPD-v1"],
            "closed-loop",
        ),
        (["agents.structured_oracle", "--budget", "0"], "--budget must be >= 1"),
        (["agents.oracle_rollouts", "--env", "kmpgym/PushButtonTiltedViaSPD-v1"], "one-shot"),
        (["agents.oracle_rollouts", "--max-tries", "0"], "--max-tries must be >= 1"),
        (["agents.train", "--demos", "/nonexistent.npz"], "CrossQ's overlapped updates"),
        (
            ["agents.train", "--env", "kmpgym/PushButtonTiltedReplanSPD-v1", "--demos", "/no.npz"],
            "no such file",
        ),
        (["agents.feedback_rule", "--env", "kmpgym/PushButtonTiltedViaSPD-v1"], "one-shot"),
    ],
)
def test_bad_command_arguments_are_one_line_refusals(args: list[str], text: str) -> None:
    one_line_refusal(run_command(*args), text)


@pytest.mark.parametrize(
    "data", ["[1, 2]", '"a string"', None], ids=["list", "string", "no-policy"]
)
def test_evaluate_refuses_bad_model_zips_before_evaluating(tmp_path: Path, data: str | None):
    import zipfile

    path = tmp_path / "model.zip"
    with zipfile.ZipFile(path, "w") as z:
        if data is not None:
            z.writestr("data", data)
        else:  # a real SAC data block but no (or a truncated) policy.pth
            z.writestr(
                "data",
                json.dumps(
                    {
                        "policy_class": {"__module__": "x"},
                        "ent_coef": 1,
                        "target_entropy": 1,
                        "tau": 0.005,
                    }
                ),
            )
            z.writestr("policy.pth", b"\x80\x02truncated")
    out = run_command("agents.evaluate", "--model", str(path), "--out", str(tmp_path / "e"))
    one_line_refusal(out, str(path))
    assert not (tmp_path / "e" / "evaluate.json").exists()


@pytest.mark.parametrize(
    "content",
    [
        "not json",
        json.dumps([1]),
        json.dumps({"contexts_seed": 20241213, "contexts": 50, "oracle": "x", "blind": {}}),
    ],
)
def test_evaluate_refuses_a_bad_optimize_report_before_evaluating(tmp_path, content) -> None:
    path = tmp_path / "optimize.json"
    path.write_text(content)
    out = run_command("agents.evaluate", "--optimize", str(path), "--out", str(tmp_path / "e"))
    one_line_refusal(out, "--optimize")
    assert not (tmp_path / "e").exists()


def test_sweep_refuses_a_tcp_port_that_is_not_ray() -> None:
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    port = server.getsockname()[1]
    accepted: list[socket.socket] = []

    def accept() -> None:  # answer TCP, never speak Ray
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            accepted.append(conn)

    threading.Thread(target=accept, daemon=True).start()
    try:
        from agents.sweep import probe_cluster

        with pytest.raises(SystemExit, match=r"no Ray handshake|cannot join"):
            probe_cluster(f"127.0.0.1:{port}", timeout=20)
    finally:
        server.close()
        for conn in accepted:
            conn.close()


def test_evaluate_reads_the_runs_env_and_refuses_another(tmp_path: Path) -> None:
    """A model is evaluated with the env kwargs its run recorded (a per-axis or task-frame
    model on the env it acts in); a model of another env id is a one-line refusal."""
    from agents.evaluate import recorded_env_kwargs

    run = tmp_path / "run"
    (run / "best").mkdir(parents=True)
    record = {
        "env_id": "kmpgym/PushButtonTiltedReplanSPD-v1",
        "env_kwargs": {"action": "diagonal-task"},
    }
    (run / "run.json").write_text(json.dumps(record))
    (run / "model.zip").write_bytes(b"")
    kwargs = recorded_env_kwargs(run / "best" / "best_model.zip", record["env_id"])
    assert kwargs == {"action": "diagonal-task"}
    out = run_command("agents.evaluate", "--env", "kmpgym/PushButtonViaSPD-v0", "--model",
                      str(run / "model.zip"))  # fmt: skip
    one_line_refusal(out, "was trained on kmpgym/PushButtonTiltedReplanSPD-v1")


def test_low_severity_edges_are_named() -> None:
    """Huge reward weights, axes perceived below the horizon, NativeVecEnv without a prior
    import of kmpgym, closing a vector env that another thread steps (#26, low)."""
    with pytest.raises(ValueError, match="success_bonus must be in"):
        gym.make("kmpgym/PushButtonViaSPD-v0", success_bonus=1e300)
    with pytest.raises(ValueError, match="horizon"):
        gym.make(
            "kmpgym/PushButtonTiltedViaSPD-v1",
            family={"base": "tilted", "tilt_range": (50.0, 60.0), "axis_noise": 30.0},
        )
    out = run_isolated(
        """
        import threading, time
        import gymnasium as gym
        venv = gym.make_vec("kmpgym/PushButtonReplanSPD-v0", num_envs=2,
                            vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        seen = []
        def work():
            for _ in range(40):
                try:
                    venv.step(venv.action_space.sample())
                except (kmpgym.ConcurrentUseError, gym.error.ClosedEnvironmentError) as e:
                    seen.append(type(e).__name__)
                except Exception as e:
                    seen.append("raw " + type(e).__name__)
        t = threading.Thread(target=work); t.start()
        for _ in range(200):
            try:
                venv.close(); break
            except kmpgym.ConcurrentUseError:
                seen.append("close refused"); time.sleep(0.005)
        t.join()
        print("clean", not any(s.startswith("raw") for s in seen))
        """,
        timeout=300,
    )
    expect_line(out, "clean True")
    bare = run_python(  # no `import kmpgym` before the adapter
        "-c",
        "from agents.vec_env import NativeVecEnv\n"
        "env = NativeVecEnv('kmpgym/PushButtonViaSPD-v0', 1); env.close(); print('made')",
    )
    expect_line(bare, "made")


def test_envs_refuse_pickling_and_deep_copies_with_what_to_do() -> None:
    import copy
    import pickle

    env = gym.make("kmpgym/PushButtonReplanSPD-v0").unwrapped
    with pytest.raises(TypeError, match="cannot be pickled or deep-copied"):
        pickle.dumps(env)
    with pytest.raises(TypeError, match=r"gym\.make\(env\.spec\.id"):
        copy.deepcopy(env)
