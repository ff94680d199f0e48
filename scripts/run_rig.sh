#!/usr/bin/env bash
# The paper's experiment through the node graph (what `make run` calls):
#   recorder -> reference -> controller -> plant, run for the experiment's duration (30 s by
#   default) or until Ctrl-C, then every node is stopped with SIGINT, the bag is finalised,
#   and the run's summary is printed and saved.
#
# usage: scripts/run_rig.sh [--lockstep] [--duration S] [--config FILE] [--params FILE]
#                           [--output DIR] [--controller psmc|pid|pid_antiwindup]
#                           [--reference sinusoid|step|ramp|gait|csv] [--no-summary] [--no-rt]
#                           [--loop-domain N|off]
#   --lockstep    plant publishes /clock and steps on each command; all nodes on sim time
#   --duration    experiment length in s, > 0 (default: experiment.duration_s of the config)
#   --config      experiment config (default: the installed share/exo_rig/config/default.yaml)
#   --params      ROS params file of the nodes (default: config/nodes.yaml)
#   --output      bag directory (default: runs/rig_<realtime|lockstep>_<date>_<time>); the
#                 nodes' logs and summary.json go to DIR_logs
#   --no-summary  skip the summary (and its replay check)
#   --no-rt       normal scheduling for every node (default in real time: plant and controller
#                 on SCHED_FIFO as config/nodes.yaml says, recorder and reference started with
#                 `chrt -f 40`, below them, so that neither starves; needs the right to, else
#                 the nodes warn and run normally)
#   --loop-domain the ROS domain the rig's nodes run on (default: EXO_LOOP_DOMAIN_ID, else
#                 ROS_DOMAIN_ID + 1); the recorder shows the rig on ROS_DOMAIN_ID (topics
#                 relayed, services forwarded), so a ros2 command there never meets the
#                 2 kHz loop (docs/REALTIME.md). `off`: every node on ROS_DOMAIN_ID
#
# Every option is checked before anything starts. Nodes start with `ros2 run PKG EXE` where
# the ros2 command exists, else with the venv's lib/PKG/EXE wrappers, else `python -m
# MODULE`, each in its own process group (job control, `set -m`): `ros2 run` does not
# forward signals to the node it starts, so SIGINT goes to the whole group, node included
# (scripts/ros2_run_rig.sh is the same scheme in a dozen lines; README "Running the nodes").
# Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); the domain is
# ROS_DOMAIN_ID (default 42, never 0).
#
# Exit status: 0 the run completed, every node stopped cleanly and every check passed;
# 1 a node died or a check failed (each failed check is named: nodes, shutdown, bag,
# tracking, replay); 2 a usage error (one line, nothing started); 130 interrupted (Ctrl-C,
# SIGTERM): the nodes are stopped and what was recorded is summarised.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
if [ -z "${VIRTUAL_ENV:-}" ] && [ -f "$ROOT/scripts/env.sh" ]; then
    # shellcheck source=/dev/null
    source "$ROOT/scripts/env.sh" || exit 1
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
if [ "$ROS_DOMAIN_ID" = "0" ]; then
    echo "run_rig: ROS_DOMAIN_ID=0 is shared with other processes here; choose 1-101" >&2
    exit 2
fi
PY="${VIRTUAL_ENV:+$VIRTUAL_ENV/bin/}python"
command -v "$PY" >/dev/null 2>&1 || PY=python3

MODE=realtime DURATION="" CONFIG="" PARAMS="$ROOT/config/nodes.yaml" OUTPUT="" CONTROLLER="" REFERENCE=""
SUMMARY=1 RT=1
if [ -n "${EXO_LOOP_DOMAIN_ID:-}" ]; then LOOP_DOMAIN="$EXO_LOOP_DOMAIN_ID"
elif [ "$ROS_DOMAIN_ID" -lt 101 ] 2>/dev/null; then LOOP_DOMAIN=$((ROS_DOMAIN_ID + 1))
else LOOP_DOMAIN=$((ROS_DOMAIN_ID - 1)); fi
RT_HELPERS=40   # SCHED_FIFO priority of recorder and reference (plant 50, controller 48)
usage() { sed -n '7,24p' "$0" | sed 's/^# \{0,1\}//'; }
usage_error() { echo "run_rig: $*; see scripts/run_rig.sh --help" >&2; exit 2; }
while [ $# -gt 0 ]; do
    case "$1" in
        --duration|--config|--params|--output|--controller|--reference|--loop-domain)
            [ $# -ge 2 ] && [ -n "$2" ] && [ "${2#--}" = "$2" ] || usage_error "$1 needs a value"
            case "$1" in
                --duration) DURATION="$2" ;; --config) CONFIG="$2" ;; --params) PARAMS="$2" ;;
                --output) OUTPUT="$2" ;; --controller) CONTROLLER="$2" ;; --reference) REFERENCE="$2" ;;
                --loop-domain) LOOP_DOMAIN="$2" ;;
            esac
            shift ;;
        --lockstep) MODE=lockstep ;;
        --no-summary) SUMMARY=0 ;;
        --no-rt) RT=0 ;;
        -h|--help) usage; exit 0 ;;
        *) usage_error "unknown option $1" ;;
    esac
    shift
done
[ -f "$PARAMS" ] || usage_error "--params $PARAMS: no such file"
if [ "$LOOP_DOMAIN" = off ]; then
    LOOP_DOMAIN="$ROS_DOMAIN_ID"
elif ! [[ "$LOOP_DOMAIN" =~ ^[0-9]+$ ]] || [ "$LOOP_DOMAIN" -lt 1 ] || [ "$LOOP_DOMAIN" -gt 232 ] \
        || [ "$LOOP_DOMAIN" = "$ROS_DOMAIN_ID" ]; then
    usage_error "--loop-domain $LOOP_DOMAIN: a ROS domain 1-232 other than ROS_DOMAIN_ID=$ROS_DOMAIN_ID, or off"
fi
# Config, duration, controller and reference, checked by the project's own rules.
PREFLIGHT=(preflight ${CONFIG:+--config "$CONFIG"} ${DURATION:+--duration "$DURATION"}
           ${CONTROLLER:+--controller "$CONTROLLER"} ${REFERENCE:+--reference "$REFERENCE"})
CHECKED="$("$PY" -m exo_tools.rig_report "${PREFLIGHT[@]}")" || exit 2
CONFIG="${CHECKED%%$'\t'*}" DURATION="${CHECKED#*$'\t'}"
STAMP="$(date +%Y%m%d_%H%M%S)"
[ -n "$OUTPUT" ] || OUTPUT="runs/rig_${MODE}_${STAMP}"
[ -e "$OUTPUT" ] && usage_error "--output $OUTPUT exists; choose another"
[ -e "${OUTPUT}_logs" ] && usage_error "${OUTPUT}_logs exists; choose another --output"
mkdir -p "$(dirname "$OUTPUT")"
LOGS="${OUTPUT}_logs"
mkdir -p "$LOGS"

# How to start PKG EXE MODULE: ros2 run, else the venv wrapper, else python -m.
launcher() {
    local pkg="$1" exe="$2" module="$3"
    if command -v ros2 >/dev/null 2>&1; then
        echo "ros2 run $pkg $exe"
    elif [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/lib/$pkg/$exe" ]; then
        echo "$VIRTUAL_ENV/lib/$pkg/$exe"
    else
        echo "$PY -m $module"
    fi
}

NAMES=() PIDS=()
set -m  # every background job gets its own process group (pgid = its pid)
start_node() {  # name pkg exe module args...   (CHRT: optional scheduling prefix)
    local name="$1" pkg="$2" exe="$3" module="$4"; shift 4
    local cmd
    cmd="${CHRT:+$CHRT }env ROS_DOMAIN_ID=$LOOP_DOMAIN $(launcher "$pkg" "$exe" "$module")"
    # shellcheck disable=SC2086
    $cmd "$@" >"$LOGS/$name.log" 2>&1 &
    NAMES+=("$name"); PIDS+=("$!")
    echo "[run_rig] started $name (pid $!): $cmd $*" >&2
}

alive() { kill -0 "$1" 2>/dev/null; }

# SIGINT to each node's process group (the node, and ros2 run's child), then wait.
stop_all() {
    local i pid
    for ((i = ${#PIDS[@]} - 1; i >= 0; i--)); do
        pid="${PIDS[$i]}"
        alive "$pid" && kill -INT -- "-$pid" 2>/dev/null
    done
    local deadline=$((SECONDS + 15))
    for ((i = ${#PIDS[@]} - 1; i >= 0; i--)); do
        pid="${PIDS[$i]}"
        while alive "$pid" && [ $SECONDS -lt $deadline ]; do sleep 0.1; done
        if alive "$pid"; then
            echo "[run_rig] ${NAMES[$i]} (pid $pid) ignored SIGINT for 15 s: SIGTERM" >&2
            kill -TERM -- "-$pid" 2>/dev/null; sleep 2
            alive "$pid" && kill -KILL -- "-$pid" 2>/dev/null
        fi
    done
}

INTERRUPTED=0
on_signal() { INTERRUPTED=1; }
trap on_signal INT TERM

COMMON=(--ros-args --params-file "$PARAMS" -p "config_file:=$CONFIG")
if [ "$MODE" = lockstep ]; then
    SIM=(-p use_sim_time:=true)
    REF_ARGS=(-p time_origin:=zero)
    SUBSCRIBERS=2   # controller, recorder
    # The graph runs as fast as plant and controller allow; a deep writer history lets the
    # recorder fall behind for a while (10 s of samples) without losing any.
    DEPTH=(-p qos_depth:=20000)
    DELAY=(-p start_delay_s:=1.0)   # the recorder subscribes topic by topic: let it finish
else
    SIM=()
    REF_ARGS=(-p time_origin:=first_joint_state)
    SUBSCRIBERS=3   # controller, recorder, reference (takes the first sample as its epoch)
    DEPTH=() DELAY=(-p wait_for_first_command:=true)   # the controller starts with its reference
fi
CTRL_ARGS=()
[ -n "$CONTROLLER" ] && CTRL_ARGS+=(-p "controller_type:=$CONTROLLER")
HELPER_CHRT="" REC_ARGS=()
if [ "$MODE" = lockstep ] || [ $RT = 0 ]; then
    COMMON+=(-p realtime_priority:=0 -p reception_priority:=0)
    REC_ARGS=(-p reception_priority:=0)
elif command -v chrt >/dev/null 2>&1 && chrt -f "$RT_HELPERS" true 2>/dev/null; then
    HELPER_CHRT="chrt -f $RT_HELPERS"
fi
[ -n "$REFERENCE" ] && REF_ARGS+=(-p "reference_type:=$REFERENCE")

RELAY=()
if [ "$LOOP_DOMAIN" != "$ROS_DOMAIN_ID" ]; then
    RELAY=(-p "relay_domain_id:=$ROS_DOMAIN_ID")
    WHERE="loop domain $LOOP_DOMAIN, shown on domain $ROS_DOMAIN_ID"
else
    WHERE="domain $ROS_DOMAIN_ID"
fi
echo "[run_rig] $MODE run of $DURATION s, config $CONFIG, $WHERE, bag $OUTPUT" >&2
# The recorder stays on wall time (its discovery timer would wait for /clock, which starts
# only once the plant sees the recorder: a deadlock); it logs receive times anyway.
CHRT="$HELPER_CHRT" start_node recorder exo_tools recorder exo_tools.recorder_node --ros-args \
    -p "output:=$OUTPUT" ${RELAY[@]+"${RELAY[@]}"} ${REC_ARGS[@]+"${REC_ARGS[@]}"}
CHRT="$HELPER_CHRT" start_node reference exo_tools reference exo_tools.reference_node \
    "${COMMON[@]}" ${SIM[@]+"${SIM[@]}"} "${REF_ARGS[@]}"
start_node controller exo_control controller exo_control.controller_node "${COMMON[@]}" \
    ${SIM[@]+"${SIM[@]}"} -p "mode:=$MODE" ${DEPTH[@]+"${DEPTH[@]}"} ${CTRL_ARGS[@]+"${CTRL_ARGS[@]}"}
start_node plant exo_sim plant exo_sim.plant_node "${COMMON[@]}" -p "mode:=$MODE" \
    -p "duration_s:=$DURATION" -p "wait_for_subscribers:=$SUBSCRIBERS" -p wait_for_recorder:=recorder \
    ${DEPTH[@]+"${DEPTH[@]}"} \
    ${DELAY[@]+"${DELAY[@]}"}

# The plant ends the experiment: it exits 0 after its duration. Any other exit is a death,
# noticed within a poll (0.1 s), also at start-up.
DIED="" DIED_NAME=""
PLANT_PID="${PIDS[3]}"
while [ $INTERRUPTED = 0 ]; do
    for i in "${!PIDS[@]}"; do
        if ! alive "${PIDS[$i]}"; then
            wait "${PIDS[$i]}"; rc=$?
            if [ "${NAMES[$i]}" = plant ] && [ $rc = 0 ]; then
                break 2
            fi
            DIED_NAME="${NAMES[$i]}"
            DIED="$DIED_NAME (exit status $rc; log: $LOGS/$DIED_NAME.log)"
            break 2
        fi
    done
    sleep 0.1
done
STATUS=0
CHECKS=()
if [ -n "$DIED" ]; then
    echo "[run_rig] ERROR: node $DIED died during the run; its last lines:" >&2
    tail -n 5 "$LOGS/$DIED_NAME.log" | sed 's/^/    /' >&2
    CHECKS+=("nodes=$DIED died during the run")
    STATUS=1
else
    CHECKS+=("nodes=ok")
    [ $INTERRUPTED = 1 ] && echo "[run_rig] interrupted: stopping the nodes" >&2
fi
stop_all
SHUTDOWN=""
for i in "${!PIDS[@]}"; do
    [ "${NAMES[$i]}" = "$DIED_NAME" ] && continue
    [ "${PIDS[$i]}" = "$PLANT_PID" ] && [ -z "$DIED" ] && [ $INTERRUPTED = 0 ] && continue
    wait "${PIDS[$i]}" 2>/dev/null; rc=$?
    # 0, or 130 = ended by our SIGINT (a ros2 run wrapper reports it so)
    if [ $rc != 0 ] && [ $rc != 130 ]; then
        echo "[run_rig] ERROR: ${NAMES[$i]} exited with status $rc at shut-down (log: $LOGS/${NAMES[$i]}.log)" >&2
        SHUTDOWN+="${SHUTDOWN:+, }${NAMES[$i]} exit status $rc"
        STATUS=1
    fi
done
CHECKS+=("shutdown=${SHUTDOWN:-ok}")
trap - INT TERM

if [ -f "$OUTPUT/metadata.yaml" ]; then
    CHECKS+=("bag=ok")
    echo "bag: $OUTPUT"
else
    CHECKS+=("bag=no finished bag at $OUTPUT (recorder log: $LOGS/recorder.log)")
    echo "[run_rig] ERROR: no finished bag at $OUTPUT (recorder log: $LOGS/recorder.log)" >&2
    if [ -e "$OUTPUT" ]; then
        echo "[run_rig] recover what was recorded with: exo bag recover $OUTPUT ${OUTPUT%/}_recovered" >&2
    fi
    STATUS=1
fi
if [ $SUMMARY = 1 ]; then
    CHECK_ARGS=()
    for c in "${CHECKS[@]}"; do CHECK_ARGS+=(--check "$c"); done
    "$PY" -m exo_tools.rig_report summary "$OUTPUT" "$CONFIG" "$LOGS" "${CHECK_ARGS[@]}" || STATUS=1
fi
echo "logs: $LOGS" >&2
[ $INTERRUPTED = 1 ] && exit 130
exit $STATUS
