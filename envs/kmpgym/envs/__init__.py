"""Gymnasium environments of kmpgym (registered on ``import kmpgym``)."""

from gymnasium.envs.registration import register

ENV_IDS = ("kmpgym/PushButtonViaSPD-v0",)


def register_envs() -> None:
    from gymnasium.envs.registration import registry

    if "kmpgym/PushButtonViaSPD-v0" not in registry:
        register(
            id="kmpgym/PushButtonViaSPD-v0",
            entry_point="kmpgym.envs.push_button:PushButtonViaSPDEnv",
            vector_entry_point="kmpgym.envs.push_button_vector:make_vector_env",
        )
