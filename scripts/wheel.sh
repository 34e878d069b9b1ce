#!/usr/bin/env bash
# Builds what a user installs with pip into dist/: one abi3 wheel (CPython >= 3.11, Linux
# x86-64, the manylinux tag maturin's own audit accepts on this machine's glibc, stripped)
# and the sdist. Needs the Rust toolchain and maturin (scripts/setup.sh installs it in .venv).
set -euo pipefail
cd "$(dirname "$0")/.."
MATURIN="${MATURIN:-.venv/bin/maturin}"
if [ ! -x "$MATURIN" ]; then
    MATURIN="$(command -v maturin || true)"
fi
if [ -z "$MATURIN" ]; then
    echo "maturin not found: run bash scripts/setup.sh first (or pip install 'maturin>=1.7,<2')" >&2
    exit 1
fi
rm -rf dist
# --auditwheel check: refuse a wheel that would need a shared library outside the manylinux
# policy (nothing is vendored; the MuJoCo library is the installed mujoco wheel's, opened at
# run time by path).
"$MATURIN" build --release --strip --auditwheel check --out dist
"$MATURIN" sdist --out dist
ls -l dist
