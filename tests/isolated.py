"""Running a case in a fresh interpreter: for cases that could hang or take the interpreter
with them (a timeout fails the test, a crash shows as a negative return code), and for the
commands (``python -m agents.*``)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PRELUDE = """
import numpy as np, mujoco, kmpgym
from kmpgym._spdkmp import solve_ik_native, NativeEpisode
from kmpgym.sim.episode import HOME_TUPLE, PushButtonSim, mujoco_library
from kmpgym.sim.scene import TaskContext, scene_xml
"""


def run_python(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``python ARGS`` in a fresh interpreter; a hang fails the test (timeout), a crash shows
    as a negative return code."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT
    )


def run_isolated(body: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return run_python("-c", PRELUDE + textwrap.dedent(body), timeout=timeout)


def expect_line(out: subprocess.CompletedProcess[str], text: str) -> None:
    assert out.returncode == 0, f"rc={out.returncode}\n{out.stderr[-3000:]}"
    assert text in out.stdout, out.stdout + out.stderr[-2000:]


def run_command(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return run_python("-m", *args, timeout=timeout)


def one_line_refusal(out: subprocess.CompletedProcess[str], text: str) -> None:
    assert out.returncode != 0, out.stdout[-2000:]
    assert "Traceback" not in out.stderr, out.stderr[-3000:]
    assert text in out.stderr, out.stderr[-3000:]
