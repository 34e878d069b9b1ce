#!/usr/bin/env bash
# Set-up plus every Python-side check: lint, types, the stub against the extension, tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/python -m mypy
.venv/bin/python -m mypy.stubtest kmpgym._spdkmp
# pytest exits 5 when it collects nothing: that is a failure here too.
.venv/bin/python -m pytest "$@"
