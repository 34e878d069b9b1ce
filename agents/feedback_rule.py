"""A hand-written feedback rule: the non-RL peer of the closed-loop agents.

    python -m agents.feedback_rule [--env kmpgym/PushButtonTiltedReplanSPD-v1]
                                   [--family JSON] [--train-contexts 60] [--contexts 400]
                                   [--rule feedback|constant|spring|zero|told|told-axis]
                                   [--out runs/feedback_rule]

Each decision the rule sets a target stiffness K* = R_d diag(across, across, along) R_dᵀ,
stiff along a direction d and compliant across it, and takes the env's action that moves
the executed stiffness K₀ towards it (the decode inverted: S = logm(K₀^-½ K* K₀^-½) in the
action's frame, over ``tangent_scale``, clipped to the action box; the via-point at the
nearest offset). What it reads is what the robot senses: the contact onset and the depth
since it, the measured force vector, the perceived axis, the executed stiffness.

* before the sensed contact: ``along = approach``; after it ``along = press`` until the
  spring is sensed: k̂ = ΔF / Δs between two decisions that both sense more than 3 N (s: the
  tcp's progress along the axis); from then on ``along`` aims at the force that holds the
  cap at ``depth_target`` (k̂ (depth_target + preload) + ``force_margin``) over the
  commanded penetration still ahead (force regulation: no bottoming out);
* d is the perceived axis; with ``follow_force`` it turns, once the sensed force exceeds
  ``FOLLOW_FORCE`` N, onto the direction of the sensed force (the cap pushes back along its
  true axis): the adaptive-compliance idea, which cancels a side load the perception caused.

``--rule spring`` (:class:`SpringRule`: the controller of ``kmpgym.envs.spring_press``, for
envs with the segment's sensed samples in the observation, ``kmpgym/PushButtonTiltedReplanSPD-
v2`` by default) estimates the spring from those samples, regulates the axial stiffness
towards the force that holds the cap at a target depth, and turns the stiff direction onto
the direction the tcp moves while the cap gives way (the button's true axis, which no force
direction shows: at equilibrium the sensed force is the arm's own push).

``--rule zero`` evaluates the env's own zero action (on ``kmpgym/PushButtonTiltedReplanSPD-v3``
and ``-v4`` that controller, in the structure and frame of the env's ``action``; v4's bounded
by the family: ``StiffnessAction.press``). ``SpringRule(**params)`` takes the same fields, so
``SpringRule(approach=550, across=80, **env.action.press)`` is v4's controller as a rule.

``--rule told`` / ``told-axis`` (:class:`ToldTruth`) are no peers: v4's zero action with its
controller told the true spring in place of every estimate (and the true axis as its stiff
direction), which measures what the estimates cost.

``--rule constant`` is the closed loop's blind peer instead (:class:`ConstantTarget`): one
constant target on the perceived axis, tracked the same way at every decision, from the fine
grid's 39 task-frame values. Its parameters, like the rule's, are chosen by a grid on
training contexts (seed ``EVAL_SEED``, never the held-out seed) and then evaluated once on
the held-out contexts. Writes ``feedback_rule.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import EVAL_SEED, HELD_OUT_SEED, env_kwargs_json, evaluation_contexts
from agents.evaluate import failure_counts, run_method
from agents.grid_oracle import ACROSS_GRID, AXIAL_GRID
from kmpgym import spd
from kmpgym.envs.spring_press import SpringPress
from kmpgym.sim.scene import TaskContext, rotation_from_z

FOLLOW_FORCE = 4.0
"""N: from this sensed force on, ``follow_force`` aligns the stiff direction with it."""
ESTIMATE_FORCE = 3.0
"""N: the spring is estimated from two decisions that both sense at least this force."""


@dataclass
class FeedbackRule:
    """The rule's parameters (N/m, m, N); it keeps the last sensed (force, position) of the
    episode it acts in."""

    approach: float = 600.0
    press: float = 1300.0
    across: float = 150.0
    depth_target: float = 0.010
    force_margin: float = 2.0
    follow_force: bool = False

    def __post_init__(self) -> None:
        self._last: tuple[float, float] | None = None
        self._spring: float | None = None

    def sense(self, env: Any, obs: np.ndarray) -> None:
        """Updates the spring estimate from this decision's sensed force and tcp position."""
        axis = np.asarray(env.perception.axis, float)
        if env.time <= env.first_decision + 1e-9:  # a new episode
            self._last, self._spring = None, None
        force = float(obs[10]) * 40.0
        position = float(-env.tcp_position @ axis)  # progress along the (perceived) axis
        if force > ESTIMATE_FORCE and self._last is not None and self._last[0] > ESTIMATE_FORCE:
            moved = position - self._last[1]
            if moved > 5e-4:  # k̂ = ΔF / Δs over the last decision, while pressing
                self._spring = max((force - self._last[0]) / moved, 50.0)
        self._last = (force, position)

    def target(self, env: Any, obs: np.ndarray) -> np.ndarray:
        """K* for the current decision (world axes), from what :meth:`sense` estimated."""
        axis = np.asarray(env.perception.axis, float)
        d = axis
        if self.follow_force and env.observes_axis:
            r = env.action_rotation()
            force_vector = r @ (np.asarray(obs[22:25], float) * 40.0)  # action frame → world
            if np.linalg.norm(force_vector) > FOLLOW_FORCE:
                d = force_vector / np.linalg.norm(force_vector)
                d = d if d @ axis > 0 else -d
        if env.contact_onset is None:
            along = self.approach
        elif self._spring is None:
            along = self.press
        else:
            # Aim at the force that holds the cap at depth_target, plus a margin, over the
            # commanded penetration still ahead along the axis (no bottoming out).
            wanted = self._spring * (self.depth_target + TaskContext().preload)
            wanted += self.force_margin
            ahead = max(float(-(np.asarray(obs[4:7], float) * 0.03) @ axis), 0.003)
            along = float(np.clip(wanted / ahead, self.across, self.press))
        r_d = rotation_from_z(d)
        return np.asarray(r_d @ np.diag([self.across, self.across, along]) @ r_d.T)

    def act(self, env: Any, obs: np.ndarray) -> np.ndarray:
        """The action whose via-point is K* as closely as the action's bounds allow."""
        e = env.unwrapped
        self.sense(e, obs)
        return action_towards(e, self.target(e, obs))


def action_towards(env: Any, target: np.ndarray, offset: float = -1.0) -> np.ndarray:
    """The closed-loop action whose via-point moves the executed stiffness K₀ towards
    ``target`` (3×3, world axes) as far as the action's bounds allow: the decode inverted,
    S = logm(K₀^-½ K* K₀^-½) in the action's frame over ``tangent_scale``, clipped to the box
    (K₀: the decode's own base where ``anchor`` is ``nominal`` or ``spring``);
    ``offset`` is the action's first entry (-1: the nearest via-point) where the env's
    action chooses one (``chooses_offset``)."""
    e = env.unwrapped
    # The base the decode takes the tangent at (``decode_base``) where it does not depend on
    # the via-point; for ``prior`` the executed K, near the prior at the via-point.
    if e.action.anchor in ("nominal", "spring"):
        base = e.decode_base()
    else:
        base = e.executed_stiffness
    inv = np.linalg.inv(spd.sqrtm(base))
    s_world = spd.logm(inv @ target @ inv)
    r = e.action_rotation()
    s = r.T @ s_world @ r
    coords = np.asarray(spd.mandel(0.5 * (s + s.T)))
    if e.action.diagonal:
        coords = coords[:3]
    first = [offset] if e.chooses_offset else []
    a = np.concatenate([first, coords / e.action.tangent_scale])
    return np.clip(a, -1.0, 1.0).astype(np.float32)


@dataclass
class ConstantTarget:
    """No feedback: every decision moves the executed stiffness towards one constant
    K* = R diag(across, across, along) Rᵀ, R onto the perceived axis. Tuned on training
    contexts, it is what a closed loop does without using what it senses (the closed loop's
    blind peer, as ``agents.optimize``'s blind CMA-ES is the one-shot's)."""

    across: float = 80.0
    along: float = 650.0

    def act(self, env: Any, obs: np.ndarray) -> np.ndarray:
        e = env.unwrapped
        r = rotation_from_z(np.asarray(e.perception.axis, float))
        return action_towards(e, r @ np.diag([self.across, self.across, self.along]) @ r.T)


class SpringRule:
    """The sensed-spring press controller (:class:`kmpgym.envs.spring_press.SpringPress`) as
    a hand-written rule: each decision it updates the controller with what the last segment
    sensed (``env.sensed_segment``: the observation's samples, unscaled and unclipped), the
    tcp's position (kinematics) and the plan's end, and takes the action whose via-point is
    the controller's target. On ``kmpgym/PushButtonTiltedReplanSPD-v3`` (``anchor="spring"``)
    that is the zero action; on v2 the action's box (c = 0.5 about the blind constant) clips
    it. ``params`` are :class:`SpringPress`'s."""

    def __init__(self, **params: Any) -> None:
        self.press = SpringPress(**params)

    def params(self) -> dict[str, Any]:
        """The controller's parameters (what the tuning grid and the report name)."""
        return {f.name: getattr(self.press, f.name) for f in fields(SpringPress) if f.init}

    def sense(self, env: Any) -> None:
        """Updates the controller from this decision's sensed segment."""
        if not (env.observes_axis and env.segment_samples):
            raise ValueError(
                "SpringRule needs the segment's sensed samples and the perceived axis "
                "(segment_samples > 0 on a tilted family: kmpgym/PushButtonTiltedReplanSPD-v2)"
            )
        if env.time <= env.first_decision + 1e-9:  # a new episode
            self.press.reset()
        axis = np.asarray(env.perception.axis, float)
        vectors, progress = env.sensed_segment
        self.press.update(
            progress,
            vectors @ axis,
            env.tcp_position,
            axis,
            env.task.desired_path[-1],
            env.segment_samples,
        )

    def act(self, env: Any, obs: np.ndarray) -> np.ndarray:
        e = env.unwrapped
        self.sense(e)
        return action_towards(e, self.press.target(np.asarray(e.perception.axis, float)))


@dataclass
class ZeroAction:
    """The env's own zero action: its anchor's base, whatever is sensed (on
    ``kmpgym/PushButtonTiltedReplanSPD-v3`` the sensed-spring controller, on v2 the blind
    constant); nothing to tune."""

    def act(self, env: Any, obs: np.ndarray) -> np.ndarray:
        return np.zeros(env.action_space.shape, np.float32)


@dataclass
class ToldTruth:
    """The env's zero action with its sensed-spring controller told what no robot senses
    (:attr:`~kmpgym.envs.spring_press.SpringPress.told_spring`, ``told_axis``): the true
    spring in place of every estimate, and with ``axis`` the true axis as the stiff
    direction. Not a peer: it measures what the controller's estimates cost (its
    regulation's ceiling). Needs ``anchor="spring"`` (v3, v4)."""

    axis: bool = False

    def act(self, env: Any, obs: np.ndarray) -> np.ndarray:
        e = env.unwrapped
        press = e.press_controller
        if press is None:
            raise ValueError(
                f"--rule told needs an env whose action is anchored at the sensed-spring "
                f'controller (action anchor "spring": {TOLD_ENV}), not anchor '
                f"{e.action.anchor!r}"
            )
        press.told_spring = float(e.context.spring_stiffness)
        if self.axis:
            press.told_axis = np.asarray(e.context.axis, float)
        return np.zeros(env.action_space.shape, np.float32)


TOLD_ENV = "kmpgym/PushButtonTiltedReplanSPD-v4"
"""The default env of ``--rule told`` / ``told-axis``."""


def require_spring_anchor(env_id: str, env_kwargs: dict[str, Any], why: str) -> None:
    """A one-line exit unless ``env_id`` with ``env_kwargs`` anchors its action at the
    sensed-spring controller (``why``: what needs it)."""
    probe: Any = gym.make(env_id, **env_kwargs)
    anchor = probe.unwrapped.action.anchor
    probe.close()
    if anchor != "spring":
        raise SystemExit(
            f"the sensed-spring controller: {why}, but {env_id} anchors its action at "
            f'{anchor!r}, not "spring" (use {TOLD_ENV})'
        )


Rule = FeedbackRule | ConstantTarget | SpringRule | ZeroAction | ToldTruth


def rule_params(rule: Rule) -> dict[str, Any]:
    """A rule's parameters, as the report writes them."""
    return rule.params() if isinstance(rule, SpringRule) else asdict(rule)


def evaluate_rule(
    rule: Rule,
    env_id: str,
    contexts: list[Any],
    seed: int,
    env_kwargs: dict[str, Any],
) -> dict[str, Any]:
    env: Any = gym.make(env_id, **env_kwargs)
    result = run_method(env, contexts, lambda e, obs: e.step(rule.act(e, obs)), seed)
    result["failures"] = failure_counts(result["episodes"], env.unwrapped.task)
    env.close()
    return result


GRID = {
    "press": (900.0, 1500.0, 2500.0),
    "across": (80.0, 150.0, 300.0),
    "depth_target": (0.009, 0.011),
    "force_margin": (2.0,),
    "follow_force": (False, True),
}
"""The parameters tuned on training contexts (the rest keep their defaults)."""
CONSTANT_GRID = {"along": AXIAL_GRID, "across": ACROSS_GRID}
""":class:`ConstantTarget`'s candidates: the fine grid oracle's (13 axial × 3 across)."""
SPRING_GRID = {"approach": (550.0, 650.0, 750.0), "depth_target": (0.0095, 0.010)}
""":class:`SpringRule`'s candidates (the rest keep their defaults)."""
RULES: dict[str, tuple[Any, dict[str, tuple[Any, ...]]]] = {
    "feedback": (FeedbackRule, GRID),
    "constant": (ConstantTarget, CONSTANT_GRID),
    "spring": (SpringRule, SPRING_GRID),
    "zero": (ZeroAction, {}),
    "told": (ToldTruth, {"axis": (False,)}),
    "told-axis": (ToldTruth, {"axis": (True,)}),
}


def tune(
    env_id: str, n: int, env_kwargs: dict[str, Any], kind: str = "feedback"
) -> tuple[Any, list[dict[str, Any]]]:
    """The best rule of the kind's grid (:data:`RULES`) on ``n`` training contexts (ties: the
    first)."""
    cls, grid = RULES[kind]
    env: Any = gym.make(env_id, **env_kwargs)
    contexts = evaluation_contexts(n, EVAL_SEED, env.unwrapped.contexts)
    env.close()
    tried = []
    best: tuple[float, Any] | None = None
    for values in itertools.product(*grid.values()):
        rule = cls(**dict(zip(grid, values, strict=True)))
        rate = evaluate_rule(rule, env_id, contexts, EVAL_SEED, env_kwargs)["success_rate"]
        tried.append({**rule_params(rule), "train_success": rate})
        if best is None or rate > best[0]:
            best = (rate, rule)
    assert best is not None
    return best[1], tried


def main(argv: list[str] | None = None) -> None:
    from agents.common import require_env_kwargs, require_kmpgym_env
    from kmpgym.envs import TILTED_REPLAN_SPD_ID, TILTED_REPLAN_SPD_V2_ID

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--env",
        default=None,
        help=f"default: {TILTED_REPLAN_SPD_V2_ID} for --rule spring, else {TILTED_REPLAN_SPD_ID}",
    )
    parser.add_argument("--env-kwargs", type=env_kwargs_json, default={})
    parser.add_argument("--train-contexts", type=int, default=60)
    parser.add_argument("--contexts", type=int, default=400)
    parser.add_argument(
        "--rule",
        choices=list(RULES),
        default="feedback",
        help="feedback: the rule above; constant: one target K*, no feedback (the blind peer); "
        "spring: the sensed spring, the press force regulated, the stiff direction on the motion; "
        "zero: the env's zero action (v3: that controller as the action's anchor); "
        "told / told-axis: that zero action told the true spring (and axis), not a peer: what "
        f"the controller's estimates cost (default env {TOLD_ENV})",
    )
    parser.add_argument("--out", type=Path, default=Path("runs/feedback_rule"))
    args = parser.parse_args(argv)
    if args.env is None:
        args.env = TILTED_REPLAN_SPD_V2_ID if args.rule == "spring" else TILTED_REPLAN_SPD_ID
        args.env = TOLD_ENV if args.rule.startswith("told") else args.env
    require_kmpgym_env(args.env)
    if "Replan" not in args.env:
        raise SystemExit(f"{args.env} is a one-shot id: the feedback rule needs a closed loop")
    if min(args.train_contexts, args.contexts) < 1:
        raise SystemExit("--train-contexts and --contexts must be >= 1")
    require_env_kwargs(args.env, args.env_kwargs)
    if args.rule.startswith("told"):
        require_spring_anchor(args.env, args.env_kwargs, f"--rule {args.rule} tells it the truth")
    t0 = time.perf_counter()
    rule, tried = tune(args.env, args.train_contexts, args.env_kwargs, args.rule)
    env: Any = gym.make(args.env, **args.env_kwargs)
    contexts = evaluation_contexts(args.contexts, HELD_OUT_SEED, env.unwrapped.contexts)
    env.close()
    held_out = evaluate_rule(rule, args.env, contexts, HELD_OUT_SEED, args.env_kwargs)
    k = sum(e["is_success"] for e in held_out["episodes"])
    lo, hi = held_out["success_ci95"]
    print(
        f"{args.rule} rule {rule_params(rule)}: {100 * k / args.contexts:.1f} % [{100 * lo:.1f}, "
        f"{100 * hi:.1f}] of {args.contexts} held-out contexts "
        f"({time.perf_counter() - t0:.0f} s with the tuning); failures: "
        + ", ".join(f"{n} {kind}" for kind, n in held_out["failures"].items())
    )
    args.out.mkdir(parents=True, exist_ok=True)
    report = {
        "env_id": args.env,
        "env_kwargs": args.env_kwargs,
        "kind": args.rule,
        "rule": rule_params(rule),
        "tuning": tried,
        "held_out": {k: v for k, v in held_out.items() if k != "episodes"},
        "solved": [bool(e["is_success"]) for e in held_out["episodes"]],
    }
    (args.out / "feedback_rule.json").write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
