#!/usr/bin/env bash
# The main job on the default scenario: creates the environment if missing, then runs it.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/env.sh"
scenario="${1:-$here/config/paper_tuned.yaml}"
if amphi run --help >/dev/null 2>&1; then
  exec amphi run "$scenario" "${@:2}"
fi
exec amphi simulate "$scenario" "${@:2}"
