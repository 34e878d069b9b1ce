"""Regression tests of the reliability defects (issue: no aborts, no panics, no silent NaN)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap


def test_async_vector_env_does_not_hang_after_the_core_used_its_thread_pool() -> None:
    """Forked workers must not wait on the parent's rayon threads (no env variable needed)."""
    code = textwrap.dedent(
        """
        import gymnasium as gym
        import kmpgym
        from kmpgym.pushbutton import PushButtonTask
        PushButtonTask()  # dense KMP algebra in the parent: the thread pool exists
        env = gym.make_vec("kmpgym:kmpgym/PushButtonViaSPD-v0", num_envs=2,
                           vectorization_mode="async")
        env.reset(seed=0)
        env.close()
        print("ok")
        """
    )
    environ = {k: v for k, v in os.environ.items() if k != "RAYON_NUM_THREADS"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=240, env=environ
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "ok" in out.stdout
