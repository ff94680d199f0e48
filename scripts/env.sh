# Source this file (bash/zsh) to use the workspace from the venv:  source scripts/env.sh
# It activates .venv, points the ament index at the venv prefix (so `ros2 run` on a
# machine that has the ros2 command, ament_index_python and the nodes find the
# packages), and keeps ROS discovery on this machine.
_exo_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
if [ ! -f "$_exo_root/.venv/bin/activate" ]; then
    echo "no .venv in $_exo_root: run 'make setup' first" >&2
    return 1 2>/dev/null || exit 1
fi
. "$_exo_root/.venv/bin/activate"
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
# Discovery stays on loopback; pick a domain of your own with ROS_DOMAIN_ID (never 0 here).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
unset _exo_root
