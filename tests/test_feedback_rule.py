"""The hand-written closed-loop rules (agents.feedback_rule): the spring estimate against
synthetic presses, the decode inverted at the nominal anchor, and the spring rule on the v2
closed loop (the spring and the true axis sensed, more buttons pressed than its zero action)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kmpgym  # noqa: F401
from agents.common import EVAL_SEED, evaluation_contexts
from agents.feedback_rule import SpringRule, ZeroAction, action_towards, evaluate_rule
from kmpgym.envs.actions import StiffnessAction
from kmpgym.envs.spring_press import SpringPress, spring_estimate
from kmpgym.sim.scene import BUTTON_TRAVEL, TaskContext, rotation_from_z

V2 = "kmpgym/PushButtonTiltedReplanSPD-v2"


def synthetic_press(spring: float, noise: float, rng: np.random.Generator) -> tuple:
    """(progress, force) of a press as the sensor sees it: the tip slides 3 mm down the guide
    (no force), the force rises to the preload without progress, the cap travels to its
    hard stop (F = s (preload + x)), then the force rises on the stop."""
    preload = TaskContext().preload
    slide = np.linspace(0.0, 0.003, 6)
    rest = np.full(4, 0.003)
    travel = 0.003 + np.linspace(0.0, BUTTON_TRAVEL, 12)[1:]
    stop = np.full(4, 0.003 + BUTTON_TRAVEL)
    progress = np.concatenate([slide, rest, travel, stop])
    force = np.concatenate(
        [
            np.full(6, 0.5),
            np.linspace(1.0, spring * preload, 4),
            spring * (preload + travel - 0.003),
            spring * (preload + BUTTON_TRAVEL) + np.linspace(3.0, 12.0, 4),
        ]
    )
    return progress, force + rng.normal(0.0, noise, force.shape)


@settings(max_examples=40, deadline=None)
@given(st.floats(800.0, 2500.0), st.floats(0.0, 0.5), st.integers(0, 2**32 - 1))
def test_the_spring_estimate_fits_the_cap_travel_only(spring, noise, seed):
    # The tilted families' springs: 10–30 N at 12 mm of compression, 833–2500 N/m.
    progress, force = synthetic_press(spring, noise, np.random.default_rng(seed))
    naive = np.polyfit(progress[force > 4.0], force[force > 4.0], 1)[0]
    estimate = spring_estimate(progress, force)
    assert estimate is not None
    # ~9 samples over ~8 mm of travel: the slope's σ is ~140 N/m per N of sensor noise (the
    # env's σ = 0.5 N), so 5 % + ~3.5σ; a plain fit of every sample above 4 N is pulled up by
    # the hard stop.
    assert abs(estimate - spring) <= 0.05 * spring + 500.0 * noise
    assert naive > 1.2 * spring


def test_no_estimate_without_travel():
    progress = np.full(10, 0.002) + np.linspace(0.0, 5e-4, 10)  # force rising, no travel
    assert spring_estimate(progress, np.linspace(5.0, 20.0, 10)) is None
    assert spring_estimate(np.linspace(0.0, 0.01, 10), np.full(10, 1.0)) is None  # no force


def test_at_the_nominal_anchor_the_action_decodes_to_its_target():
    env = gym.make(V2)
    e = env.unwrapped
    env.reset(seed=3)
    r = rotation_from_z(np.asarray(e.perception.axis, float))
    target = r @ np.diag([70.0, 90.0, 1200.0]) @ r.T  # inside the box of c = 0.5
    action = action_towards(env, target)
    assert env.action_space.contains(action) and np.abs(action).max() < 1.0
    _, k = e.via_point(action)
    np.testing.assert_allclose(k, target, rtol=1e-6)  # the action is float32


def test_the_spring_rule_senses_the_spring_and_the_true_axis_and_presses_more():
    env = gym.make(V2)
    e = env.unwrapped
    contexts = evaluation_contexts(12, EVAL_SEED, e.contexts)
    rule = SpringRule()
    spring_errors, axis_errors, perceived_errors = [], [], []
    for i, ctx in enumerate(contexts):
        obs, _ = env.reset(seed=EVAL_SEED + i, options={"context": ctx})
        done = False
        while not done:
            action = rule.act(env, obs)
            assert env.action_space.contains(action)
            obs, _, done, _, _ = env.step(action)
        true_axis = np.asarray(ctx.axis, float)
        if rule.press.spring is not None:
            spring_errors.append(abs(rule.press.spring / ctx.spring_stiffness - 1.0))
        if rule.press.direction is not None:
            axis_errors.append(np.degrees(np.arccos(min(1.0, rule.press.direction @ true_axis))))
            perceived = np.asarray(e.perception.axis, float)
            perceived_errors.append(np.degrees(np.arccos(min(1.0, perceived @ true_axis))))
    # Measured (AMD EPYC): 12 of 12 estimates, median 5.7 % off (worst 22 %); every
    # direction within 0.3° of the true axis where the perception was 1.7–9° off.
    assert len(spring_errors) >= 9 and np.median(spring_errors) < 0.1
    assert len(axis_errors) >= 9 and max(axis_errors) < 1.0 < np.median(perceived_errors)
    with_rule = evaluate_rule(SpringRule(), V2, contexts, EVAL_SEED, {})["success_rate"]

    blind = evaluate_rule(ZeroAction(), V2, contexts, EVAL_SEED, {})["success_rate"]  # constant
    # Measured: 12 of 12 against 7 of 12.
    assert with_rule >= blind + 2 / 12


def test_the_spring_rule_needs_the_segment_samples():
    env = gym.make("kmpgym/PushButtonTiltedReplanSPD-v1")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="segment_samples"):
        SpringRule().act(env, obs)


@pytest.mark.parametrize("version", ["v3", "v4"])
def test_the_spring_anchor_decodes_a_zero_action_to_the_rules_target(version):
    """kmpgym/PushButtonTiltedReplanSPD-v3/-v4: the env's own controller and the rule's, fed
    the same sensed segments, ask for the same stiffness; a zero action is that target."""
    env = gym.make(f"kmpgym/PushButtonTiltedReplanSPD-{version}")
    e = env.unwrapped
    rule = SpringRule(approach=550.0, across=80.0, **(e.action.press or {}))
    assert (e.action.press is None) == (version == "v3")
    obs, _ = env.reset(seed=EVAL_SEED)
    zero = np.zeros(env.action_space.shape, np.float32)
    done, turned = False, False
    while not done:
        action = rule.act(env, obs)  # the rule's controller, updated from the sensed segment
        target = rule.press.target(np.asarray(e.perception.axis, float))
        _, k = e.via_point(zero)
        np.testing.assert_allclose(k, target, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(action, zero, atol=1e-6)  # the rule is v3's zero action
        turned |= rule.press.direction is not None
        obs, _, done, _, _ = env.step(zero)
    assert rule.press.spring is not None and turned
    with pytest.raises(ValueError, match="segment_samples"):
        gym.make("kmpgym/PushButtonTiltedReplanSPD-v3", segment_samples=0)
    with pytest.raises(ValueError, match="anchor"):
        gym.make("kmpgym/PushButtonViaSPD-v0", action={"anchor": "spring"})


def press_step(press: SpringPress, progress, force, tcp=(0.0, 0.0, 0.0), plan_end_depth=0.03):
    """One decision of a controller on a vertical button (axis +z, the press along -z)."""
    axis = np.array([0.0, 0.0, 1.0])
    press.update(
        np.asarray(progress, float),
        np.asarray(force, float),
        np.asarray(tcp, float),
        axis,
        np.asarray(tcp, float) - plan_end_depth * axis,
        len(progress),
    )


def test_v4s_press_caps_the_force_until_the_spring_is_sensed_and_pushes_a_stall():
    capped = SpringPress(approach=550.0, force_cap=18.0)
    press_step(capped, [0.0] * 5, [0.2] * 5, plan_end_depth=0.06)  # free space, 6 cm to go
    assert capped.spring is None and capped.axial == pytest.approx(18.0 / 0.06)
    press_step(capped, [0.0] * 5, [0.2] * 5, plan_end_depth=0.02)
    assert capped.axial == pytest.approx(550.0)  # 18 N / 2 cm = 900 N/m: approach is the cap
    stalled = SpringPress(approach=550.0, stall_gain=1.5)
    for expected in (825.0, 1237.5):  # the force sensed, no progress: stiffer each decision
        press_step(stalled, [0.002] * 5, [9.0] * 5)
        assert stalled.spring is None and stalled.axial == pytest.approx(expected)
    moving = SpringPress(approach=550.0, stall_gain=1.5)
    press_step(moving, np.linspace(0.0, 0.002, 5), [9.0] * 5)  # it progressed 2 mm
    assert moving.axial == pytest.approx(550.0)
    default = SpringPress(approach=550.0)  # v3: neither
    press_step(default, [0.002] * 5, [9.0] * 5, plan_end_depth=0.06)
    assert default.axial == pytest.approx(550.0)


def test_the_spring_range_bounds_the_estimate():
    progress, force = synthetic_press(700.0, 0.0, np.random.default_rng(0))
    assert spring_estimate(progress, force) == pytest.approx(700.0, rel=0.05)
    candidates = np.geomspace(800.0, 3500.0, 80)  # a range that excludes it: no estimate
    assert spring_estimate(progress, force, candidates=candidates) is None


@pytest.mark.parametrize(
    ("press", "match"),
    [
        ({"force_cap": -1.0}, "force_cap"),
        ({"stall_gain": 0.5}, "stall_gain"),
        ({"spring_range": [3000.0, 500.0]}, "spring_range"),
        ({"approach": 900.0}, "nominal_stiffness"),
        ({"gains": 1.0}, "unknown"),
    ],
)
def test_the_press_configuration_is_checked(press, match):
    with pytest.raises(ValueError, match=match):
        StiffnessAction(anchor="spring", press=press)


def test_press_is_only_for_the_spring_anchor_and_json_lists_are_accepted():
    with pytest.raises(ValueError, match="anchor"):
        StiffnessAction(anchor="nominal", press={"force_cap": 18.0})
    action = StiffnessAction(anchor="spring", press={"spring_range": [580, 3500]})
    assert action.spring_press().spring_range == (580.0, 3500.0)


def test_a_told_spring_replaces_every_estimate_from_the_first_and_reset_forgets_it():
    progress, force = synthetic_press(700.0, 0.0, np.random.default_rng(0))
    told = SpringPress(approach=550.0)
    told.told_spring, told.told_axis = 1800.0, np.array([0.0, 0.1, 1.0]) / np.sqrt(1.01)
    press_step(told, np.zeros(5), np.full(5, 0.2))  # nothing sensed: no estimate to replace
    assert told.spring is None
    np.testing.assert_allclose(told.direction, told.told_axis)  # the axis from the first on
    press_step(told, progress, force)
    assert told.spring == 1800.0  # the samples show ~700 N/m
    sensed = SpringPress(approach=550.0)
    press_step(sensed, progress, force)
    assert sensed.spring == pytest.approx(700.0, rel=0.05)
    told.reset()
    assert told.told_spring is None and told.told_axis is None and told.direction is None


def test_the_told_rule_tells_v4s_controller_the_context_and_refuses_other_anchors():
    from agents.feedback_rule import ToldTruth, main

    env = gym.make("kmpgym/PushButtonTiltedReplanSPD-v4")
    ctx = evaluation_contexts(1, EVAL_SEED, env.unwrapped.contexts)[0]
    env.reset(seed=EVAL_SEED, options={"context": ctx})
    rule, done = ToldTruth(axis=True), False
    while not done:
        _, _, terminated, truncated, _ = env.step(rule.act(env, None))
        done = terminated or truncated
    press = env.unwrapped.press_controller
    assert press.spring == ctx.spring_stiffness  # the press sensed a spring: the true one
    np.testing.assert_allclose(press.direction, ctx.axis)
    env.close()
    v2 = gym.make(V2)
    v2.reset(seed=0)
    with pytest.raises(ValueError, match="anchor"):
        ToldTruth().act(v2, None)
    v2.close()
    with pytest.raises(SystemExit, match='not "spring"'):
        main(["--rule", "told", "--env", V2, "--contexts", "1", "--train-contexts", "1"])


def test_observe_anchor_appends_the_controllers_state_and_changes_nothing_else():
    from kmpgym.envs import TILTED_REPLAN_SPD_V4_ID, TILTED_REPLAN_V4_KWARGS
    from kmpgym.envs.spring_press import ANCHOR_STATE_WIDTH

    action = {**TILTED_REPLAN_V4_KWARGS["action"], "observe_anchor": True}
    plain = gym.make(TILTED_REPLAN_SPD_V4_ID)
    observed = gym.make(TILTED_REPLAN_SPD_V4_ID, action=action)
    width = plain.observation_space.shape[0] + ANCHOR_STATE_WIDTH
    assert observed.observation_space.shape == (width,)
    ctx = evaluation_contexts(1, EVAL_SEED, plain.unwrapped.contexts)[0]
    a, _ = plain.reset(seed=EVAL_SEED, options={"context": ctx})
    b, _ = observed.reset(seed=EVAL_SEED, options={"context": ctx})
    done, states = False, [b[-ANCHOR_STATE_WIDTH:]]
    zero = np.zeros(plain.action_space.shape, np.float32)
    while not done:
        np.testing.assert_array_equal(a, b[:-ANCHOR_STATE_WIDTH])  # the same episode
        a, reward_a, done, _, _ = plain.step(zero)
        b, reward_b, _, _, _ = observed.step(zero)
        assert reward_a == reward_b
        states.append(b[-ANCHOR_STATE_WIDTH:])
    press = observed.unwrapped.press_controller
    r = observed.unwrapped.action_rotation()
    expected = [1.0, np.log(press.spring / 1500.0) / np.log(3.0), np.log(press.axial / 900.0)]
    expected[2] /= np.log(3.0)
    np.testing.assert_allclose(states[-1][:3], expected, rtol=1e-6)  # float32 entries
    np.testing.assert_allclose(states[-1][3:], r.T @ press.direction, atol=1e-6)
    assert states[0][0] == -1.0 and states[0][1] == 0.0  # before the press: nothing sensed
    for env in (plain, observed):
        env.close()
    with pytest.raises(ValueError, match="observe_anchor"):
        StiffnessAction(anchor="nominal", observe_anchor=True)
    with pytest.raises(ValueError, match="true or false"):
        StiffnessAction(anchor="spring", observe_anchor="yes")
