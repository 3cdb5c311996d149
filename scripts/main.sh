#!/usr/bin/env bash
# Set everything up (venv with the ROS 2 Jazzy wheels) and run the main job: the SLFM closed
# loop over ROS topics on the built-in simulator (the nodes and the recorder in one process,
# lockstep), printing the paper's indices and the loop figures. Extra arguments go to the
# bringup, e.g. --mode realtime or --layout separate.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/setup_venv.sh"
. "$root/scripts/env.sh"
cd "$root"
# A DDS domain of its own unless the caller chose one, so that other ROS graphs never interfere.
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  export ROS_DOMAIN_ID=$(python -c 'import random; print(random.randint(1, 100))')
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
python -m egeso_smc_ros.bringup --scenario slfm --controller proposed --json out/bringup_slfm_proposed.json "$@"
