"""Gymnasium environments of kmpgym (registered on ``import kmpgym``)."""

from gymnasium.envs.registration import register

ENV_IDS = (
    "kmpgym/PushButtonViaSPD-v0",
    "kmpgym/PushButtonFragileViaSPD-v0",
    "kmpgym/PushButtonReplanSPD-v0",
)
FRAGILE_KWARGS = {"force_margin": 8.0, "position_noise": 0.01, "observe_force": False}
"""The uncertain, fragile family (preliminary, see the replanning issue): the peak force must
stay within the required force + 8 N, the button position is perceived with 1 cm noise, the
spring is not observed. Margins measured with agents.optimize on 20 held-out contexts
(oracle / blind): 3 N 75 % / 10 %, 6 N 90 % / 25 %, 8 N 95 % / 30 %."""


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
        )
