# scripts/env.sh: source it (bash) to use this checkout after scripts/setup:
#   the .venv/ interpreter and ROS 2 wheels, the colcon overlay in install/, and DDS bound to
#   loopback only (config/fastdds_loopback.xml). Sourced by scripts/test, scripts/demo, scripts/run.
# The ros-wheels-bootstrapper .pth re-executes the venv's python once with LD_LIBRARY_PATH set to
# the wheels' libraries, so nothing here sets that for the wheels themselves.

_np_repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

export VIRTUAL_ENV="$_np_repo/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV" CMAKE_PREFIX_PATH="$VIRTUAL_ENV"

# Overlay: PYTHONPATH, AMENT_PREFIX_PATH and LD_LIBRARY_PATH (needle_msgs' libraries).
if [[ -f "$_np_repo/install/setup.sh" ]]; then
  _np_opts="$-"
  set +u  # colcon's scripts read unset variables
  COLCON_CURRENT_PREFIX="$_np_repo/install" . "$_np_repo/install/setup.sh"
  [[ "$_np_opts" == *u* ]] && set -u
  # colcon leaves an empty entry (= the current directory) in LD_LIBRARY_PATH: drop it.
  LD_LIBRARY_PATH="$(tr -s ':' <<<":${LD_LIBRARY_PATH:-}:" | sed 's/^://; s/:$//')"
  export LD_LIBRARY_PATH
fi

# DDS: loopback only, on Fast DDS, all of it from the XML profile. The discovery range must be
# SYSTEM_DEFAULT ("leave the middleware's settings alone"): with LOCALHOST (or ROS_LOCALHOST_ONLY=1)
# rmw_fastrtps adds its own shared-memory and unrestricted UDPv4 transports to the profile's, and
# those open sockets on 0.0.0.0 and the machine's other addresses (test/test_loopback.py checks).
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export FASTRTPS_DEFAULT_PROFILES_FILE="$_np_repo/config/fastdds_loopback.xml"
export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS FASTDDS_BUILTIN_TRANSPORTS ROS_DISCOVERY_SERVER

unset _np_repo _np_opts
