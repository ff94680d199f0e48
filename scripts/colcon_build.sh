#!/usr/bin/env bash
# Build the workspace with colcon, as a rig engineer does on a full ROS 2 Jazzy install,
# here against the venv prefix (the Jazzy wheels), into build/colcon and install/.
# Then check that each ROS executable is where `ros2 run` looks for it.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
: "${VIRTUAL_ENV:?source scripts/env.sh first}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
colcon --log-base build/colcon-log build \
    --base-paths src --build-base build/colcon --install-base install \
    --event-handlers console_cohesion- summary+ \
    --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$VIRTUAL_ENV/bin/python"
status=0
for exe in exo_sim/plant exo_control/controller exo_tools/reference exo_tools/recorder \
        exo_rig/bridge_template; do
    pkg="${exe%%/*}"
    if [ ! -x "install/$pkg/lib/$exe" ]; then
        echo "colcon: install/$pkg/lib/$exe is missing or not executable" >&2; status=1
    fi
    if [ ! -e "install/$pkg/share/ament_index/resource_index/packages/$pkg" ]; then
        echo "colcon: ament index marker of $pkg is missing" >&2; status=1
    fi
done
[ -f install/exo_msgs/share/exo_msgs/msg/ValveCommand.msg ] || { echo "colcon: exo_msgs interfaces missing" >&2; status=1; }
[ "$status" = 0 ] && echo "colcon: workspace built; executables in place under install/"
exit "$status"
