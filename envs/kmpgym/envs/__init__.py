"""Gymnasium environments of kmpgym (registered on ``import kmpgym``)."""

from typing import Any

from gymnasium.envs.registration import register

VIA_SPD_ID = "kmpgym/PushButtonViaSPD-v0"
"""The paper's push-button task, one shot: an agent places the via-SPD points once."""
FRAGILE_VIA_SPD_ID = "kmpgym/PushButtonFragileViaSPD-v0"
"""One shot on the uncertain, fragile family."""
REPLAN_SPD_ID = "kmpgym/PushButtonReplanSPD-v0"
"""Closed-loop replanning on the fragile family: one via-SPD point per decision."""
TILTED_VIA_SPD_V0_ID = "kmpgym/PushButtonTiltedViaSPD-v0"
TILTED_REPLAN_SPD_V0_ID = "kmpgym/PushButtonTiltedReplanSPD-v0"
"""The tilted family with the prior in world axes (v0)."""
TILTED_VIA_SPD_ID = "kmpgym/PushButtonTiltedViaSPD-v1"
TILTED_REPLAN_SPD_ID = "kmpgym/PushButtonTiltedReplanSPD-v1"
"""The tilted family with the prior transported into the perceived button frame (v1)."""
TILTED_REPLAN_SPD_V2_ID = "kmpgym/PushButtonTiltedReplanSPD-v2"
"""The tilted closed loop with the stiffness skill over time, the via-point at the next
decision and the last segment's sensed history in the observation (v2)."""
TILTED_REPLAN_SPD_V3_ID = "kmpgym/PushButtonTiltedReplanSPD-v3"
"""v2 with the action a residual about the sensed-spring press controller (v3)."""
TILTED_REPLAN_SPD_V4_ID = "kmpgym/PushButtonTiltedReplanSPD-v4"
"""v3 with the press controller bounded by the family: its springs and its force budget (v4)."""
TILTED_REPLAN_SPD_V5_ID = "kmpgym/PushButtonTiltedReplanSPD-v5"
"""v4 with the press controller's state in the observation, learned by DAgger from the
controller told the truth (v5)."""
NOISY_AXIS_VIA_SPD_ID = "kmpgym/PushButtonNoisyAxisViaSPD-v1"
NOISY_AXIS_REPLAN_SPD_ID = "kmpgym/PushButtonNoisyAxisReplanSPD-v1"
"""The tilted family with an axis perceived with 10° of noise."""
ENV_IDS = (
    VIA_SPD_ID,
    FRAGILE_VIA_SPD_ID,
    REPLAN_SPD_ID,
    TILTED_VIA_SPD_V0_ID,
    TILTED_REPLAN_SPD_V0_ID,
    TILTED_VIA_SPD_ID,
    TILTED_REPLAN_SPD_ID,
    NOISY_AXIS_VIA_SPD_ID,
    NOISY_AXIS_REPLAN_SPD_ID,
    TILTED_REPLAN_SPD_V2_ID,
    TILTED_REPLAN_SPD_V3_ID,
    TILTED_REPLAN_SPD_V4_ID,
    TILTED_REPLAN_SPD_V5_ID,
)
"""The registered ids (in ``_REGISTRY``'s order)."""
FRAGILE_KWARGS: dict[str, Any] = {"family": "fragile", "observe_force": False}
"""The uncertain, fragile family (:data:`~kmpgym.envs.families.FRAGILE`) with the spring not
observed."""
TILTED_KWARGS: dict[str, Any] = {"family": "tilted", "side_load_weight": 0.2}
"""The tilted, perceived family (:data:`~kmpgym.envs.families.TILTED`); the side-load penalty
weighs 0.2, below the progress term's 0.3 (with 1.0 the closed-loop agent learned never to
press: every press it found side-loaded the cap)."""

TILTED_V1_KWARGS: dict[str, Any] = {
    "family": "tilted-task-prior",
    "action": {"frame": "task"},
    "side_load_weight": 0.2,
}
"""The tilted family, v1: the stiffness prior queried in the perceived button frame and
transported back (R K Rᵀ), the via-points written in that frame."""
TILTED_REPLAN_V1_KWARGS: dict[str, Any] = {
    **TILTED_V1_KWARGS,
    "action": {"frame": "task", "tangent_scale": 0.5},
}
"""The closed loop on the v1 tilted family: a step of at most e^0.5 per tangent coordinate."""

TILTED_REPLAN_V2_KWARGS: dict[str, Any] = {
    **TILTED_REPLAN_V1_KWARGS,
    "family": "tilted-over-time",
    "offset_range": (0.25, 0.25),
    "segment_samples": 5,
    "action": {
        "frame": "task",
        "anchor": "nominal",
        "nominal_stiffness": (80.0, 958.0),
        "tangent_scale": 0.5,
    },
}
"""The closed loop on the tilted family, v2: v1 with the stiffness skill over time (the
executed K follows the via-points and can be set through the hold), each via-point at the
next decision (the action is the tangent alone), the last segment's force vector and
progress at 5 instants in the observation, and the action a residual about the blind constant
target R diag(80, 80, 958) Rᵀ (``agents.feedback_rule --rule constant`` on this env's
training contexts: a zero action is that constant)."""

TILTED_REPLAN_V3_KWARGS: dict[str, Any] = {
    **TILTED_REPLAN_V2_KWARGS,
    "action": {
        "frame": "task",
        "anchor": "spring",
        "nominal_stiffness": (80.0, 550.0),
        "tangent_scale": 0.5,
    },
}
"""The closed loop on the tilted family, v3: v2 with the action a residual about the
sensed-spring press controller (:class:`~kmpgym.envs.spring_press.SpringPress`: the spring
estimated from the segment's samples, the press force regulated towards the cap's target
depth, the stiff direction on the tcp's motion; 80 N/m across, 550 N/m along until the spring
is sensed, chosen on training contexts): a zero action is that rule, c = 0.5 about it."""

TILTED_REPLAN_V4_KWARGS: dict[str, Any] = {
    **TILTED_REPLAN_V3_KWARGS,
    "action": {
        **TILTED_REPLAN_V3_KWARGS["action"],
        "press": {"spring_range": (580.0, 3500.0), "force_cap": 18.0, "stall_gain": 1.5},
    },
}
"""The closed loop on the tilted family, v4: v3 with its press controller told what the
family allows. The springs it may estimate: the family's (10–30 N at the threshold over
preload + threshold = 12 mm: 833–2500 N/m) widened to 580–3500 N/m (v3: 300–4000, where a
guide's slide fitted as a soft spring softened the press of a stiff one); until the spring is
sensed, at most 18 N over the commanded penetration (the smallest budget of the family: 10 N
required + 8 N margin; v3 reached the hard stop of soft springs before sensing them); and a
press that senses force but stalls is stiffened by 1.5 per decision (v3 stopped on stiff
springs it could not yet sense). Chosen on training contexts (``EVAL_SEED``)."""

TILTED_REPLAN_V5_KWARGS: dict[str, Any] = {
    **TILTED_REPLAN_V4_KWARGS,
    "action": {**TILTED_REPLAN_V4_KWARGS["action"], "observe_anchor": True},
}
"""The closed loop on the tilted family, v5: v4 with the press controller's state (whether
the spring is sensed, its estimate, the axial stiffness asked for, the stiff direction) in the
observation, which is what a policy needs
to imitate that controller told the true spring and axis (``agents.distill``: a DAgger
student, the id's default learner ``dagger``). The same physics, controller and action as v4;
only the observation is wider."""

_ONE_SHOT = ("kmpgym.envs.push_button:PushButtonViaSPDEnv", "make_vector_env")
_CLOSED_LOOP = ("kmpgym.envs.push_button_replan:PushButtonReplanSPDEnv", "make_replan_vector_env")
_REGISTRY: dict[str, tuple[tuple[str, str], dict[str, Any]]] = {
    VIA_SPD_ID: (_ONE_SHOT, {}),
    FRAGILE_VIA_SPD_ID: (_ONE_SHOT, FRAGILE_KWARGS),
    REPLAN_SPD_ID: (_CLOSED_LOOP, {}),
    TILTED_VIA_SPD_V0_ID: (_ONE_SHOT, {**TILTED_KWARGS, "observe_force": False}),
    TILTED_REPLAN_SPD_V0_ID: (_CLOSED_LOOP, TILTED_KWARGS),
    TILTED_VIA_SPD_ID: (_ONE_SHOT, {**TILTED_V1_KWARGS, "observe_force": False}),
    TILTED_REPLAN_SPD_ID: (_CLOSED_LOOP, TILTED_REPLAN_V1_KWARGS),
    NOISY_AXIS_VIA_SPD_ID: (
        _ONE_SHOT,
        {**TILTED_V1_KWARGS, "family": "tilted-noisy-axis", "observe_force": False},
    ),
    NOISY_AXIS_REPLAN_SPD_ID: (
        _CLOSED_LOOP,
        {**TILTED_REPLAN_V1_KWARGS, "family": "tilted-noisy-axis"},
    ),
    TILTED_REPLAN_SPD_V2_ID: (_CLOSED_LOOP, TILTED_REPLAN_V2_KWARGS),
    TILTED_REPLAN_SPD_V3_ID: (_CLOSED_LOOP, TILTED_REPLAN_V3_KWARGS),
    TILTED_REPLAN_SPD_V4_ID: (_CLOSED_LOOP, TILTED_REPLAN_V4_KWARGS),
    TILTED_REPLAN_SPD_V5_ID: (_CLOSED_LOOP, TILTED_REPLAN_V5_KWARGS),
}
"""id → ((entry point, vector entry point in ``push_button_vector``), default kwargs)."""


def register_envs() -> None:
    from gymnasium.envs.registration import registry

    for env_id, ((entry_point, vector_entry_point), kwargs) in _REGISTRY.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point=entry_point,
                vector_entry_point=f"kmpgym.envs.push_button_vector:{vector_entry_point}",
                kwargs=dict(kwargs),
            )
