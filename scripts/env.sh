# Source this file: puts the project venv's ROS 2 Jazzy wheels on the environment.
# Usage: . scripts/env.sh   (EGESO_VENV selects another venv)
# Setting LD_LIBRARY_PATH here spares every Python process the wheels' re-exec bootstrap;
# AMENT_PREFIX_PATH must contain the venv, where the wheels keep share/ament_index.
_egeso_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
_egeso_venv=${EGESO_VENV:-$_egeso_root/.venv}
_egeso_site=$("$_egeso_venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])' 2>/dev/null)
_egeso_libs=$(ls -d "$_egeso_site"/ros_*.libs 2>/dev/null | tr '\n' ':')
export LD_LIBRARY_PATH="$_egeso_venv/lib:${_egeso_libs}${LD_LIBRARY_PATH:-}"
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
export AMENT_PREFIX_PATH="$_egeso_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export PATH="$_egeso_venv/bin:$PATH"
unset _egeso_root _egeso_venv _egeso_site _egeso_libs
