# Source me (bash): the project environment for running things from the repository.
#   . scripts/env.sh
# - activates the project venv (.venv) without the activate script's prompt changes,
# - puts the venv (where the ROS 2 Jazzy wheels live) on AMENT_PREFIX_PATH/CMAKE_PREFIX_PATH,
# - sources the colcon workspace overlay ros2_ws/install/setup.bash if it was built,
# - keeps DDS on loopback unless the caller chose otherwise: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
#   and the Fast DDS profile nrv_sim/data/dds/fastdds_nrv.xml (FASTRTPS_DEFAULT_PROFILES_FILE: every
#   socket bound to 127.0.0.1); another range or ROS_STATIC_PEERS -> fastdds_nrv_lan.xml; a profile
#   of your own is kept (docs/ros.md, "DDS on loopback").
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
case "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" in
  ""|"$_nrv_root/nrv_sim/data/dds/fastdds_nrv.xml"|"$_nrv_root/nrv_sim/data/dds/fastdds_nrv_lan.xml")
    if [ "$ROS_AUTOMATIC_DISCOVERY_RANGE" = LOCALHOST ] && [ -z "${ROS_STATIC_PEERS:-}" ]; then
      export FASTRTPS_DEFAULT_PROFILES_FILE="$_nrv_root/nrv_sim/data/dds/fastdds_nrv.xml"
    else
      export FASTRTPS_DEFAULT_PROFILES_FILE="$_nrv_root/nrv_sim/data/dds/fastdds_nrv_lan.xml"
    fi ;;
esac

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
