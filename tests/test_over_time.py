"""The stiffness skill over time (``ButtonFamily(stiffness_input="time")``), the closed loop's
fixed via-point offset and the sensed segment history: what ``-v2`` of the tilted closed
loop is made of."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from agents.feedback_rule import ConstantTarget
from kmpgym.envs.families import FAMILIES, ButtonFamily
from kmpgym.envs.push_button_replan import SEGMENT_SAMPLE_WIDTH, PushButtonReplanSPDEnv
from kmpgym.sim.scene import rotation_from_z
from kmpgym.task.attempts import PushButtonTask
from kmpgym.task.prior import PushButtonPrior

V1 = "kmpgym/PushButtonTiltedReplanSPD-v1"


@pytest.fixture(scope="module")
def prior() -> PushButtonPrior:
    return PushButtonPrior()


def executed_along_axis(env_kwargs: dict, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """One episode that tracks a constant target R diag(80, 80, 790) Rᵀ on the perceived axis:
    the executed K along that axis at every control step from the first decision, and the
    via-points' K along it."""
    env = gym.make(V1, **env_kwargs)
    e = env.unwrapped
    obs, _ = env.reset(seed=seed)
    axis = np.asarray(e.perception.axis)
    rule = ConstantTarget(across=80.0, along=790.0)
    vias, done = [], False
    while not done:
        action = rule.act(env, obs)
        vias.append(float(axis @ e.via_point(action)[1] @ axis))
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    k = e.attempt().traces.stiffness[e.first_step :]
    env.close()
    return np.einsum("i,sij,j->s", axis, k, axis), np.asarray(vias)


def test_over_time_the_executed_stiffness_follows_the_via_points_through_the_hold():
    # Once the target is reached (third decision on), the time-indexed skill holds it within
    # 15 % at every step, the hold included; the position-indexed one swings by tens of
    # percent between a pin and a via-point of the same value and relaxes towards the prior
    # (200 N/m) where the path stands still.
    fixed = {"offset_range": (0.25, 0.25)}
    over_time, vias = executed_along_axis({"family": "tilted-over-time", **fixed})
    assert np.allclose(vias[3:], 790.0, rtol=0.01)
    settled = over_time[3 * 125 :]
    assert np.all(np.abs(settled / 790.0 - 1.0) < 0.15), (settled.min(), settled.max())
    by_position, _ = executed_along_axis(fixed)
    swing = np.abs(by_position[3 * 125 :] / 790.0 - 1.0).max()
    assert swing > 0.3


def test_the_time_indexed_task_queries_time_and_transports_its_stiffness(prior):
    family = FAMILIES["tilted-over-time"]
    task = PushButtonTask(prior, **family.task_kwargs())
    assert task.stiffness_skill is prior.stiffness_over_time
    assert task.stiffness_queries.shape == (prior.steps, 1)
    np.testing.assert_array_equal(task.stiffness_queries[:, 0], prior.time)
    # The prior over time is the demonstrated constant, turned with the planned axis.
    axis = np.array([np.sin(0.3), 0.0, np.cos(0.3)])
    task.set_context(task.context.replace(axis=tuple(axis)))
    r = rotation_from_z(axis)
    k = task.stiffness_profile()[[0, 1000, -1]]
    raw = prior.stiffness_over_time.predict(task.stiffness_queries[[0, 1000, -1]])
    np.testing.assert_allclose(k, r @ raw @ r.T, rtol=1e-12, atol=1e-9)
    assert prior.stiffness_skill("time") is prior.stiffness_over_time
    assert prior.stiffness_skill("position") is prior.stiffness


def test_bad_stiffness_inputs_and_segment_samples_are_refused():
    with pytest.raises(ValueError, match="stiffness_input must be one of"):
        ButtonFamily(stiffness_input="phase")
    with pytest.raises(ValueError, match="stiffness_input must be one of"):
        PushButtonTask(stiffness_input="space")
    with pytest.raises(ValueError, match="stiffness_time_scale must be positive"):
        PushButtonPrior(stiffness_time_scale=0.0)
    for bad in (-1, 26, 2.5, True, "5"):
        with pytest.raises(ValueError, match="segment_samples must be an integer"):
            PushButtonReplanSPDEnv(family="tilted-over-time", segment_samples=bad)


def test_a_fixed_offset_drops_the_offset_entry_and_decodes_the_same_via_point():
    free = gym.make(V1).unwrapped
    fixed = gym.make(V1, offset_range=(0.25, 0.25)).unwrapped
    assert free.chooses_offset and not fixed.chooses_offset
    assert free.action_space.shape == (7,) and fixed.action_space.shape == (6,)
    free.reset(seed=3)
    fixed.reset(seed=3)
    tangent = np.linspace(-0.8, 0.9, 6).astype(np.float32)
    step_free, k_free = free.via_point(np.concatenate([[-1.0], tangent]).astype(np.float32))
    step_fixed, k_fixed = fixed.via_point(tangent)
    assert step_free == step_fixed
    np.testing.assert_array_equal(k_free, k_fixed)


def test_the_segment_history_is_what_the_sensors_saw_during_the_last_segment():
    n = 5
    env = gym.make(V1, family="tilted-over-time", segment_samples=n, force_noise=0.0).unwrapped
    base = gym.make(V1, family="tilted-over-time", force_noise=0.0).unwrapped
    width = base.observation_space.shape[0]
    assert env.observation_space.shape == (width + SEGMENT_SAMPLE_WIDTH * n,)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=11)
    plain, _ = base.reset(seed=11)
    for _ in range(6):  # into the press: the contact has begun
        a = rng.uniform(-0.3, 0.3, 7).astype(np.float32)
        obs, *_ = env.step(a)
        plain, *_ = base.step(a)
    np.testing.assert_array_equal(obs[:width], plain)  # the history only appends
    history = obs[width:].reshape(n, SEGMENT_SAMPLE_WIDTH)
    assert env.contact_onset is not None
    # The last instant is the decision: the sensor's force vector (action frame) and the
    # depth of the observation, as the observation's own entries read them.
    np.testing.assert_allclose(history[-1, :3], obs[22:25], atol=1e-6)
    np.testing.assert_allclose(history[-1, 3], obs[12], atol=1e-6)
    # Earlier instants are earlier: the progress since the onset grows during the press.
    assert not np.allclose(history[0], history[-1])


def test_over_time_families_leave_the_position_indexed_ones_alone():
    assert FAMILIES["tilted-over-time"] == FAMILIES["tilted-task-prior"].replace(
        stiffness_input="time"
    )
    assert FAMILIES["tilted-noisy-axis-over-time"].axis_noise == 10.0
    for name in ("v0", "fragile", "tilted", "tilted-task-prior", "tilted-noisy-axis"):
        assert FAMILIES[name].stiffness_input == "position"


def test_v2_is_v1_over_time_with_the_next_decision_via_point_history_and_residual():
    env = gym.make("kmpgym/PushButtonTiltedReplanSPD-v2").unwrapped
    assert env.family == FAMILIES["tilted-over-time"]
    assert env.task.stiffness_input == "time"
    assert env.offset_range == (0.25, 0.25) and not env.chooses_offset
    assert env.segment_samples == 5
    assert env.action_space.shape == (6,) and env.observation_space.shape == (45,)
    assert env.action.anchor == "nominal" and env.action.nominal_stiffness == (80.0, 958.0)
    # A zero action is the constant target turned onto the perceived axis.
    env.reset(seed=2)
    axis = np.asarray(env.perception.axis)
    _, k = env.via_point(np.zeros(6, np.float32))
    r = rotation_from_z(axis)
    np.testing.assert_allclose(k, r @ np.diag([80.0, 80.0, 958.0]) @ r.T, rtol=1e-9)
