#!/usr/bin/env bash
# Idempotent set-up: system libraries (when root), a virtual environment at .venv,
# torch (CPU build where there is no GPU) first, then this project in editable mode.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
# libllvm19: drjit 1.5 (Mitsuba's llvm_ad_rgb) aborts with LLVM 15/16 and refuses 14.
# EGL/Mesa: off-screen pyvista rendering without an X server.
SYSTEM_PACKAGES=(libllvm19 libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libgbm1)

missing=()
if command -v dpkg-query >/dev/null 2>&1; then
    for pkg in "${SYSTEM_PACKAGES[@]}"; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
    done
fi
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "setup: installing system packages: ${missing[*]}"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    else
        echo "setup: missing system packages: ${missing[*]}" >&2
        echo "setup: run this as root, then re-run make:" >&2
        echo "    sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
        echo "setup: (without libllvm19, Mitsuba's CPU backend cannot run; see README)" >&2
    fi
fi

# Headless Chromium: tests/test_report.py opens the report page in it (and fails without it,
# unless RELIGHTIFY_ALLOW_NO_BROWSER=1).
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "setup: installing chromium (the report's browser test)"
        apt-get update -qq
        if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium >/dev/null; then
            echo "setup: could not install chromium; tests/test_report.py will fail" >&2
        fi
    else
        echo "setup: no chromium; the report's browser test (tests/test_report.py) needs it:" >&2
        echo "    sudo apt-get update && sudo apt-get install -y --no-install-recommends chromium" >&2
    fi
fi

if [ ! -x "$VENV/bin/python" ]; then
    echo "setup: creating virtual environment $VENV"
    "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)

# torch before anything that depends on it, so that no dependency pulls a multi-GB CUDA build.
if ! "$VENV/bin/python" -c "import torch" >/dev/null 2>&1; then
    if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then
        echo "setup: GPU found, installing torch (CUDA build)"
        "${PIP[@]}" install "torch>=2.3"
    else
        echo "setup: no GPU, installing the CPU build torch==2.13.0"
        "${PIP[@]}" install "torch==2.13.0"
    fi
fi

echo "setup: installing the project (editable) with extras ml, faces, viz, dev"
"${PIP[@]}" install -e ".[ml,faces,viz,dev]"

# Fail now, with the fix named, rather than at the first render.
"$VENV/bin/python" -m mitsuba_backend --check
