#!/usr/bin/env bash
# Creates .venv and installs kmpgym with every extra (build of the Rust core included).
# Idempotent: a second run only rebuilds what changed.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
# No wheel cache: torch's CUDA wheels are ~3 GB and a cached copy would double them on disk.
.venv/bin/python -m pip install -q --no-cache-dir --upgrade pip "maturin>=1.7,<2"
.venv/bin/python -m pip install -q --no-cache-dir -e ".[all]"
