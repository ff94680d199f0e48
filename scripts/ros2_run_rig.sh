#!/usr/bin/env bash
# The four nodes with `ros2 run`, stopped cleanly: the pattern for your own launch scripts
# (README "Running the nodes"; scripts/run_rig.sh does the same with more checks).
#
#   scripts/ros2_run_rig.sh [SECONDS]     (default 30; Ctrl-C or SIGTERM stops it earlier)
#
# `ros2 run` starts the node as its child and does not forward signals to it; started from
# a script its SIGINT is even ignored, and SIGTERM to it leaves the node running as an
# orphan. So: `set -m` gives every background job its own process group (with SIGINT at its
# default), and the script signals the whole group, `ros2 run` and node alike. Without the
# `ros2` command (a pip-only install) the venv's lib/PKG/EXE wrappers stand in for it.
# The nodes run on a loop domain of their own (ROS_DOMAIN_ID + 1, or EXO_LOOP_DOMAIN_ID);
# the recorder shows them on ROS_DOMAIN_ID, where `ros2` commands cannot stall the loop
# (docs/REALTIME.md).
set -u -m
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
LOOP="${EXO_LOOP_DOMAIN_ID:-$((ROS_DOMAIN_ID + 1))}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ARGS=(--ros-args --params-file "$ROOT/config/nodes.yaml")
run() {  # PKG EXE ARGS...: start a node in its own process group, remember its group
    if command -v ros2 >/dev/null; then ROS_DOMAIN_ID=$LOOP ros2 run "$@" &
    else ROS_DOMAIN_ID=$LOOP "${VIRTUAL_ENV:?source scripts/env.sh}/lib/$1/$2" "${@:3}" & fi
    GROUPS_+=("$!")
}
stop() {  # SIGINT to each group (last started first); again after 5 and 10 s to what is
          # left (a node that ros2 run had not started yet), SIGKILL after 20 s
    for ((t = 0; t < 20; t++)); do
        ((t % 5)) || for ((i = ${#GROUPS_[@]} - 1; i >= 0; i--)); do kill -INT -- "-${GROUPS_[$i]}" 2>/dev/null; done
        jobs -pr | grep -q . || break
        sleep 1
    done
    for g in "${GROUPS_[@]}"; do kill -KILL -- "-$g" 2>/dev/null; done; wait
}
GROUPS_=()
trap 'stop; exit 130' INT TERM
run exo_tools recorder --ros-args -p "output:=runs/ros2_run_$(date +%Y%m%d_%H%M%S)" \
    -p "relay_domain_id:=$ROS_DOMAIN_ID"
run exo_tools reference "${ARGS[@]}" -p time_origin:=first_joint_state
run exo_control controller "${ARGS[@]}"
run exo_sim plant "${ARGS[@]}" -p "duration_s:=${1:-30}" -p wait_for_subscribers:=3 \
    -p wait_for_recorder:=recorder -p wait_for_first_command:=true
wait "${GROUPS_[3]}"   # the plant ends the experiment (or a signal ends the wait)
stop
