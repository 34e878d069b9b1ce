#!/usr/bin/env bash
# Installs dist/'s wheel as a user would and runs scripts/wheel_smoke.py with it: a fresh venv
# per CPython (the lowest and the highest supported that this machine has), PATH without
# cargo or rustc, from a folder outside the checkout. The lowest gets the core and the envs
# only (no torch); the highest the `rl` extra too and a 200-decision SB3 training. With
# --sdist, also builds and installs dist/'s sdist in a fresh venv (needs the Rust toolchain).
set -euo pipefail
cd "$(dirname "$0")/.."
CHECKOUT="$(pwd)"
WHEEL="$(ls dist/kmpgym-*-abi3-*.whl 2>/dev/null | head -n 1)"
if [ -z "$WHEEL" ]; then
    echo "no wheel in dist/: run bash scripts/wheel.sh first" >&2
    exit 1
fi
echo "wheel: $WHEEL ($(du -h "$WHEEL" | cut -f1))"
python -m zipfile -l "$WHEEL" 2>/dev/null || unzip -l "$WHEEL"

find_python() {  # the first of the given versions this machine has (pyenv's, or on PATH)
    for v in "$@"; do
        for p in "$HOME/.pyenv/versions/$v"*/bin/python"$v" "/usr/bin/python$v" "python$v"; do
            # A pyenv shim answers on PATH without the version installed: ask it to run.
            if command -v "$p" >/dev/null 2>&1 && "$p" -c "" >/dev/null 2>&1; then
                command -v "$p"
                return
            fi
        done
    done
}
LOW="$(find_python 3.11)"
HIGH="$(find_python 3.13 3.12)"
if [ -z "$LOW" ] || [ -z "$HIGH" ]; then
    echo "need CPython 3.11 and 3.13 (or 3.12): found '$LOW' and '$HIGH'" >&2
    exit 1
fi
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
# No Rust toolchain on the user's PATH: only the venv's bin and the system's.
USER_PATH="/usr/local/bin:/usr/bin:/bin"
export MUJOCO_GL="${MUJOCO_GL:-egl}"

smoke() {  # smoke PYTHON NAME EXTRAS [--train]
    local python="$1" name="$2" extras="$3"; shift 3
    local venv="$WORK/$name"
    "$python" -m venv "$venv"
    env PATH="$venv/bin:$USER_PATH" "$venv/bin/python" -m pip install -q --no-cache-dir \
        --upgrade pip
    env PATH="$venv/bin:$USER_PATH" "$venv/bin/python" -m pip install -q --no-cache-dir \
        "$WHEEL$extras"
    (cd "$WORK" && env -u PYTHONPATH PATH="$venv/bin:$USER_PATH" "$venv/bin/python" \
        -c "import kmpgym; print(kmpgym.__file__)")
    cp "$CHECKOUT/scripts/wheel_smoke.py" "$WORK/"  # nothing runs from the checkout
    (cd "$WORK" && env -u PYTHONPATH PATH="$venv/bin:$USER_PATH" "$venv/bin/python" \
        wheel_smoke.py "$CHECKOUT" "$@")
    if command -v cargo >/dev/null 2>&1 && env PATH="$venv/bin:$USER_PATH" sh -c \
        'command -v cargo' >/dev/null 2>&1; then
        echo "cargo is on the user's PATH: the test would not show a toolchain-free install" >&2
        exit 1
    fi
    rm -rf "$venv"
}

echo "== $("$LOW" --version): the wheel alone (core and envs)"
smoke "$LOW" low ""
echo "== $("$HIGH" --version): the wheel with [rl], a 200-decision SB3 training"
smoke "$HIGH" high "[rl]" --train

if [ "${1:-}" = "--sdist" ]; then
    SDIST="$(ls dist/kmpgym-*.tar.gz | head -n 1)"
    echo "== the sdist, built from source: $SDIST"
    venv="$WORK/sdist"
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install -q --no-cache-dir --upgrade pip
    # The checkout's target folder: the dependencies compiled for the wheel are reused.
    CARGO_TARGET_DIR="$CHECKOUT/target" "$venv/bin/python" -m pip install -q --no-cache-dir \
        "$SDIST"
    (cd "$WORK" && "$venv/bin/python" -c \
        "import kmpgym, gymnasium as g; e = g.make('kmpgym/PushButtonViaSPD-v0'); e.reset(seed=0); print('sdist:', kmpgym.__file__)")
fi
echo "wheel tests passed"
