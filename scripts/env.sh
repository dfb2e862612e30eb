# Source me: the environment in which the tuna workspace runs (used by ./tuna and make test).
TUNA_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export TUNA_ROOT
VENV="$TUNA_ROOT/.venv"
# install/setup.bash replaces AMENT_PREFIX_PATH: put the venv in front of it first, then after.
export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
export COLCON_CURRENT_PREFIX="$TUNA_ROOT/install"
# shellcheck disable=SC1091
set +u
. "$TUNA_ROOT/install/setup.bash"
case ":$AMENT_PREFIX_PATH:" in *":$VENV:"*) ;; *) export AMENT_PREFIX_PATH="$AMENT_PREFIX_PATH:$VENV" ;; esac
export PATH="$VENV/bin:$PATH"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Keep discovery on this machine unless the user asks otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export PYTHONUNBUFFERED=1
# TUNA_DEV=1: import the packages from src/ (edits take effect without a rebuild).
if [ "${TUNA_DEV:-0}" = 1 ]; then
  for _p in "$TUNA_ROOT"/src/tuna_*/; do
    [ -f "$_p/setup.py" ] && PYTHONPATH="$_p:$PYTHONPATH"
  done
  export PYTHONPATH
fi
