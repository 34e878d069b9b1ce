"""Gymnasium environments of kmpgym (registered on ``import kmpgym``)."""

from gymnasium.envs.registration import register

ENV_IDS = (
    "kmpgym/PushButtonViaSPD-v0",
    "kmpgym/PushButtonFragileViaSPD-v0",
    "kmpgym/PushButtonReplanSPD-v0",
)
FRAGILE_KWARGS = {"force_margin": 8.0, "position_noise": 0.01, "observe_force": False}
"""The uncertain, fragile family: the peak force must stay within the required force + 8 N,
the button position is perceived with 1 cm noise, the spring is not observed. On 400
held-out contexts (``agents.optimize``): a per-context open-loop oracle presses 100 %, the
best single open-loop action 52 %; the closed-loop agent of ``kmpgym/PushButtonReplanSPD-v0``
98 % (README, "Optimiser baselines")."""


def register_envs() -> None:
    from gymnasium.envs.registration import registry

    if "kmpgym/PushButtonViaSPD-v0" not in registry:
        register(
            id="kmpgym/PushButtonViaSPD-v0",
            entry_point="kmpgym.envs.push_button:PushButtonViaSPDEnv",
            vector_entry_point="kmpgym.envs.push_button_vector:make_vector_env",
        )
    if "kmpgym/PushButtonFragileViaSPD-v0" not in registry:
        register(
            id="kmpgym/PushButtonFragileViaSPD-v0",
            entry_point="kmpgym.envs.push_button:PushButtonViaSPDEnv",
            vector_entry_point="kmpgym.envs.push_button_vector:make_vector_env",
            kwargs=dict(FRAGILE_KWARGS),
        )
    if "kmpgym/PushButtonReplanSPD-v0" not in registry:
        register(
            id="kmpgym/PushButtonReplanSPD-v0",
            entry_point="kmpgym.envs.push_button_replan:PushButtonReplanSPDEnv",
            vector_entry_point="kmpgym.envs.push_button_vector:make_replan_vector_env",
        )
