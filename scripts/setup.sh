#!/usr/bin/env bash
# One-command set-up of the development environment in .venv:
#   1. a Python 3.10-3.12 venv,
#   2. the pinned ROS 2 Jazzy wheels and the other dependencies,
#   3. exo_msgs built with CMake into the venv prefix,
#   4. exo_rig, exo_sim, exo_control and exo_tools installed (editable) with their ROS layout
#      (lib/<pkg>/<exe>, ament index markers, share/<pkg>/package.xml).
# Idempotent: each step records a fingerprint of its inputs and is skipped when
# nothing changed. A failing step says which one and where its log is.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${EXO_VENV:-$ROOT/.venv}"
STAMPS="$VENV/.exo-setup"
LOGS="$ROOT/build/setup-logs"
mkdir -p "$LOGS"

step() { printf '[setup] %s\n' "$*"; }
fail() { printf '[setup] FAILED: %s\n' "$*" >&2; exit 1; }

# Run a step, with its output in a log; on failure show the tail of the log.
run_logged() {
    local name="$1"; shift
    local log="$LOGS/$name.log"
    if ! "$@" >"$log" 2>&1; then
        tail -n 25 "$log" >&2 || true
        fail "step '$name' (command: $*); full log: $log"
    fi
}

fingerprint() { cat "$@" 2>/dev/null | sha256sum | cut -d' ' -f1; }
is_current() { [ -f "$STAMPS/$1" ] && [ "$(cat "$STAMPS/$1")" = "$2" ]; }
mark_current() { mkdir -p "$STAMPS"; printf '%s' "$2" >"$STAMPS/$1"; }

# --- 1. Python and the venv ---------------------------------------------------
pick_python() {
    local candidate
    for candidate in ${PYTHON:-} python3.12 python3.11 python3.10 python3; do
        command -v "$candidate" >/dev/null 2>&1 || continue
        if "$candidate" -c 'import sys; sys.exit(0 if (3, 10) <= sys.version_info[:2] <= (3, 12) else 1)' 2>/dev/null; then
            echo "$candidate"; return 0
        fi
    done
    return 1
}

if [ ! -x "$VENV/bin/python" ]; then
    PY="$(pick_python)" || fail "no Python 3.10, 3.11 or 3.12 found (the ROS 2 Jazzy wheels exist only for these); install one or set PYTHON=/path/to/python3.x"
    step "creating $VENV with $("$PY" --version 2>&1)"
    run_logged venv "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -c 'import sys; sys.exit(0 if (3, 10) <= sys.version_info[:2] <= (3, 12) else 1)' \
    || fail "$VENV uses $("$VENV/bin/python" --version 2>&1); the ROS 2 Jazzy wheels need Python 3.10-3.12 (remove $VENV and set PYTHON)"
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check --no-input)

# --- 2. Pinned dependencies ---------------------------------------------------
REQS=("$ROOT/requirements.txt" "$ROOT/requirements-build.txt" "$ROOT/requirements-dev.txt")
fp="$(fingerprint "${REQS[@]}")"
if ! is_current requirements "$fp"; then
    step "installing pinned dependencies (ROS 2 Jazzy wheels, numpy, scipy, mcap, ...)"
    run_logged pip-install "${PIP[@]}" install -r "$ROOT/requirements.txt" -r "$ROOT/requirements-build.txt" -r "$ROOT/requirements-dev.txt"
    mark_current requirements "$fp"
fi

# --- 3. exo_msgs into the venv prefix -----------------------------------------
MSGS="$ROOT/src/exo_msgs"
fp="$(fingerprint "$MSGS/CMakeLists.txt" "$MSGS/package.xml" "$MSGS"/msg/*.msg)"
if ! is_current exo_msgs "$fp" || ! "$VENV/bin/python" -c 'import exo_msgs.msg' >/dev/null 2>&1; then
    command -v cmake >/dev/null || fail "cmake not found: it builds exo_msgs (Debian: apt-get install cmake g++)"
    command -v c++ >/dev/null || fail "no C++ compiler found: it builds exo_msgs (Debian: apt-get install g++)"
    step "building exo_msgs into $VENV"
    BUILD="$ROOT/build/exo_msgs-venv"
    rm -rf "$BUILD"; mkdir -p "$BUILD"
    export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
    run_logged exo_msgs-configure cmake -S "$MSGS" -B "$BUILD" -DCMAKE_INSTALL_PREFIX="$VENV" \
        -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF
    run_logged exo_msgs-build cmake --build "$BUILD" -j 2
    run_logged exo_msgs-install cmake --install "$BUILD"
    run_logged exo_msgs-import env AMENT_PREFIX_PATH="$VENV" "$VENV/bin/python" -c 'import exo_msgs.msg'
    mark_current exo_msgs "$fp"
fi

# --- 4. The Python packages and their ROS layout --------------------------------
fp="$(fingerprint "$ROOT"/src/exo_*/setup.py "$ROOT"/src/exo_*/setup.cfg)"
if ! is_current python-packages "$fp"; then
    step "installing exo_rig, exo_sim, exo_control, exo_tools (editable)"
    # --use-pep517: a PEP 660 editable install whatever the pip version (an old pip would run
    # `setup.py develop`, which honours setup.cfg script_dir and leaves bin/ empty).
    run_logged pip-install-packages "${PIP[@]}" install --no-deps --no-build-isolation --use-pep517 \
        -e "$ROOT/src/exo_rig" -e "$ROOT/src/exo_sim" -e "$ROOT/src/exo_control" -e "$ROOT/src/exo_tools"
    mark_current python-packages "$fp"
fi
# Cheap, so always refreshed: executables for `ros2 run`, markers, package.xml, config.
run_logged ros-layout "$VENV/bin/python" "$ROOT/scripts/install_ros_layout.py" --prefix "$VENV" --root "$ROOT"
step "ready: source scripts/env.sh to use the workspace"
