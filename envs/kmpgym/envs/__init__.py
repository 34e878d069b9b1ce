"""Gymnasium environments of kmpgym (registered on ``import kmpgym``)."""

from typing import Any

from gymnasium.envs.registration import register

ENV_IDS = (
    "kmpgym/PushButtonViaSPD-v0",
    "kmpgym/PushButtonFragileViaSPD-v0",
    "kmpgym/PushButtonReplanSPD-v0",
    "kmpgym/PushButtonTiltedViaSPD-v0",
    "kmpgym/PushButtonTiltedReplanSPD-v0",
    "kmpgym/PushButtonTiltedViaSPD-v1",
    "kmpgym/PushButtonTiltedReplanSPD-v1",
    "kmpgym/PushButtonNoisyAxisViaSPD-v1",
    "kmpgym/PushButtonNoisyAxisReplanSPD-v1",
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

_ONE_SHOT = ("kmpgym.envs.push_button:PushButtonViaSPDEnv", "make_vector_env")
_CLOSED_LOOP = ("kmpgym.envs.push_button_replan:PushButtonReplanSPDEnv", "make_replan_vector_env")
_REGISTRY: dict[str, tuple[tuple[str, str], dict[str, Any]]] = {
    "kmpgym/PushButtonViaSPD-v0": (_ONE_SHOT, {}),
    "kmpgym/PushButtonFragileViaSPD-v0": (_ONE_SHOT, FRAGILE_KWARGS),
    "kmpgym/PushButtonReplanSPD-v0": (_CLOSED_LOOP, {}),
    "kmpgym/PushButtonTiltedViaSPD-v0": (_ONE_SHOT, {**TILTED_KWARGS, "observe_force": False}),
    "kmpgym/PushButtonTiltedReplanSPD-v0": (_CLOSED_LOOP, TILTED_KWARGS),
    "kmpgym/PushButtonTiltedViaSPD-v1": (_ONE_SHOT, {**TILTED_V1_KWARGS, "observe_force": False}),
    "kmpgym/PushButtonTiltedReplanSPD-v1": (_CLOSED_LOOP, TILTED_REPLAN_V1_KWARGS),
    "kmpgym/PushButtonNoisyAxisViaSPD-v1": (
        _ONE_SHOT,
        {**TILTED_V1_KWARGS, "family": "tilted-noisy-axis", "observe_force": False},
    ),
    "kmpgym/PushButtonNoisyAxisReplanSPD-v1": (
        _CLOSED_LOOP,
        {**TILTED_REPLAN_V1_KWARGS, "family": "tilted-noisy-axis"},
    ),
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
