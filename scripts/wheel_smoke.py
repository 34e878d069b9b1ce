"""What a user does first with an installed kmpgym wheel (run by scripts/test_wheel.sh from a
folder outside the checkout, in a fresh venv).

    python wheel_smoke.py CHECKOUT [--train]

Fails if kmpgym (or anything it imports) comes from the checkout instead of site-packages.
"""

from __future__ import annotations

import runpy
import sys
import sysconfig
from pathlib import Path


def main() -> None:
    checkout = Path(sys.argv[1]).resolve()
    train = "--train" in sys.argv[2:]
    import gymnasium as gym
    import numpy as np

    import kmpgym

    site = Path(sysconfig.get_paths()["purelib"]).resolve()
    where = Path(kmpgym.__file__).resolve()
    print(f"kmpgym {kmpgym.__version__} from {where}")
    assert site in where.parents, f"kmpgym imported from {where}, not from {site}"
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__file__", None)
        if path and checkout in Path(path).resolve().parents:
            raise SystemExit(f"{name} was imported from the checkout: {path}")
    ext = Path(kmpgym._spdkmp.__file__).resolve()
    assert ext.suffix == ".so" and "abi3" in ext.name, ext
    assert (where.parent / "_spdkmp.pyi").exists() and (where.parent / "py.typed").exists()
    assert (where.parent / "assets" / "push_button_demos.npz").exists()

    sys.argv = ["kmpgym.quickstart"]
    runpy.run_module("kmpgym.quickstart", run_name="__main__")

    for env_id in kmpgym.ENV_IDS:
        env = gym.make(env_id)
        obs, _ = env.reset(seed=0)
        done, steps = False, 0
        while not done:
            obs, reward, term, trunc, info = env.step(env.action_space.sample())
            assert np.isfinite(reward)
            done, steps = term or trunc, steps + 1
        print(f"{env_id}: one episode, {steps} decision(s), success {info['is_success']}")
        env.close()

    venv = gym.make_vec(
        "kmpgym/PushButtonReplanSPD-v0", num_envs=2, vectorization_mode="vector_entry_point"
    )
    venv.reset(seed=0)
    venv.step(venv.action_space.sample())
    venv.close()
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make("kmpgym/PushButtonTiltedReplanSPD-v1").unwrapped, skip_render_check=True)
    print("vector env step and gymnasium's check_env: ok")

    if train:
        from stable_baselines3 import SAC

        env = gym.make("kmpgym/PushButtonReplanSPD-v0")
        model = SAC("MlpPolicy", env, learning_starts=100, batch_size=64, seed=0, device="cpu")
        model.learn(200)
        obs, _ = env.reset(seed=1)
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(action)
        print("SB3 SAC: 200 decisions on kmpgym/PushButtonReplanSPD-v0: ok")
    else:
        try:
            import torch  # noqa: F401
        except ImportError:
            print("no torch here: the core and the envs work without the training extras")
        else:
            raise SystemExit("torch is installed in the venv without training extras")


if __name__ == "__main__":
    main()
