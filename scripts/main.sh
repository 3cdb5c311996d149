#!/usr/bin/env bash
# Set everything up (venv with the ROS 2 Jazzy wheels) and run the main job.
# Extra arguments go to the main job.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/setup_venv.sh"
. "$root/scripts/env.sh"
cd "$root"
for target in table1 table2 slfm; do
  python -m egeso_smc_ros.reproduce "$target" --json "out/$target.json" --plots "out/figures" "$@"
  echo
done
