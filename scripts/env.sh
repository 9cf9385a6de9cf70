# Source me (bash): the project environment for running things from the repository.
#   . scripts/env.sh
# - activates the project venv (.venv) without the activate script's prompt changes,
# - puts the venv (where the ROS 2 Jazzy wheels live) on AMENT_PREFIX_PATH/CMAKE_PREFIX_PATH,
# - sources the colcon workspace overlay ros2_ws/install/setup.bash if it was built,
# - keeps DDS on loopback unless the caller chose otherwise (ROS_AUTOMATIC_DISCOVERY_RANGE).
# Safe to source more than once; does not fail under `set -u`.

_nrv_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
export NRV_ROOT="$_nrv_root"
export VIRTUAL_ENV="$_nrv_root/.venv"
case ":${PATH}:" in
  *":$VIRTUAL_ENV/bin:"*) ;;
  *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;;
esac
unset PYTHONHOME

_nrv_prepend() {  # _nrv_prepend VAR DIR: prepend DIR to the :-list VAR unless present
  local cur="${!1:-}"
  case ":$cur:" in
    *":$2:"*) ;;
    *) if [ -n "$cur" ]; then export "$1=$2:$cur"; else export "$1=$2"; fi ;;
  esac
}
_nrv_prepend AMENT_PREFIX_PATH "$VIRTUAL_ENV"
_nrv_prepend CMAKE_PREFIX_PATH "$VIRTUAL_ENV"

export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

# the real ROS 2 tools' interface package (make setup installs them when ros2-tools is found)
if [ -f "$VIRTUAL_ENV/opt/ros2-tools/local_setup.bash" ]; then
  case $- in *u*) _nrv_u=1; set +u ;; *) _nrv_u= ;; esac
  . "$VIRTUAL_ENV/opt/ros2-tools/local_setup.bash"
  if [ -n "$_nrv_u" ]; then set -u; fi
  unset _nrv_u
fi

if [ -f "$_nrv_root/ros2_ws/install/setup.bash" ]; then
  # colcon's scripts are not written for `set -u`
  case $- in *u*) _nrv_u=1; set +u ;; *) _nrv_u= ;; esac
  . "$_nrv_root/ros2_ws/install/setup.bash"
  if [ -n "$_nrv_u" ]; then set -u; fi
  unset _nrv_u
fi
unset -f _nrv_prepend
unset _nrv_root
