#!/usr/bin/env bash
# The main job: creates the environment if missing, then runs the distributed ROS system (simulator node +
# one robot node process per robot, lockstep) on the default scenario and ends with the summary table.
# Extra arguments go to `amphi run`, e.g.  bash scripts/demo.sh config/paper_fig8.yaml --record bags/fig8
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/env.sh"
scenario="${1:-$here/config/paper_tuned.yaml}"
exec amphi run "$scenario" "${@:2}"
