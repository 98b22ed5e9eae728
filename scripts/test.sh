#!/usr/bin/env bash
# The whole test suite: creates the environment if missing, lints, then runs pytest.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/env.sh"
cd "$here"
ruff check src test scripts
exec python -m pytest -q "$@"
