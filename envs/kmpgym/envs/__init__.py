"""Gymnasium environments of kmpgym (registered on ``import kmpgym``)."""

from typing import Any

from gymnasium.envs.registration import register

ENV_IDS = (
    "kmpgym/PushButtonViaSPD-v0",
    "kmpgym/PushButtonFragileViaSPD-v0",
    "kmpgym/PushButtonReplanSPD-v0",
    "kmpgym/PushButtonTiltedViaSPD-v0",
    "kmpgym/PushButtonTiltedReplanSPD-v0",
)
"""The registered ids (in ``_REGISTRY``'s order)."""
FRAGILE_KWARGS: dict[str, Any] = {
    "force_margin": 8.0,
    "position_noise": 0.01,
    "observe_force": False,
}
"""The uncertain, fragile family: the peak force must stay within the required force + 8 N,
the button position is perceived with 1 cm noise, the spring is not observed. On 400
held-out contexts (``agents.optimize``): a per-context open-loop oracle presses 100 %, the
best single open-loop action 52 %; the closed-loop agent of ``kmpgym/PushButtonReplanSPD-v0``
98 % (README, "Optimiser baselines")."""


TILTED_KWARGS: dict[str, Any] = {
    "tilt_range": (10.0, 25.0),
    "axis_noise": 3.0,
    "position_noise": 0.005,
    "guide": {},
    "lateral_force_limit": 3.0,
    "plan_to_perceived": True,
    "force_margin": 8.0,
    "force_range": (10.0, 30.0),
    "side_load_weight": 0.2,
}
"""The tilted, perceived family: the axis tilted 10–25 deg about a random horizontal
direction, perceived with σ = 5 mm (seat, per axis) and 3 deg (axis); the path is planned to
the perceived pose; the cap has the default :class:`~kmpgym.sim.scene.ConeGuide`; a success
keeps the peak force within required + 8 N and the side load within 3 N; required forces
10–30 N; the side-load penalty weighs 0.2, below the progress term's 0.3 (with 1.0 the
closed-loop agent learned never to press: every press it found side-loaded the cap).
README, "Where the geometry of the stiffness matters"."""


_ONE_SHOT = ("kmpgym.envs.push_button:PushButtonViaSPDEnv", "make_vector_env")
_CLOSED_LOOP = ("kmpgym.envs.push_button_replan:PushButtonReplanSPDEnv", "make_replan_vector_env")
_REGISTRY: dict[str, tuple[tuple[str, str], dict[str, Any]]] = {
    "kmpgym/PushButtonViaSPD-v0": (_ONE_SHOT, {}),
    "kmpgym/PushButtonFragileViaSPD-v0": (_ONE_SHOT, FRAGILE_KWARGS),
    "kmpgym/PushButtonReplanSPD-v0": (_CLOSED_LOOP, {}),
    "kmpgym/PushButtonTiltedViaSPD-v0": (_ONE_SHOT, {**TILTED_KWARGS, "observe_force": False}),
    "kmpgym/PushButtonTiltedReplanSPD-v0": (_CLOSED_LOOP, TILTED_KWARGS),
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
