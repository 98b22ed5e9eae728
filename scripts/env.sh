#!/usr/bin/env bash
# Create the project's virtual environment if it is missing (idempotent), then export the ROS
# environment every local run and test uses: discovery limited to this machine.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$here/.venv"
stamp="$venv/.amphi-installed"
python_bin="${AMPHI_PYTHON:-$(command -v python3.11 || command -v python3.12 || command -v python3)}"
if [ ! -x "$venv/bin/python" ]; then
  echo "amphi: creating $venv with $python_bin" >&2
  "$python_bin" -m venv "$venv"
fi
if [ ! -f "$stamp" ] || [ "$here/pyproject.toml" -nt "$stamp" ]; then
  echo "amphi: installing amphi and its dependencies into $venv" >&2
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -e "$here[test]" 2>&1 \
    | grep -v "^WARNING: Location" || true
  "$venv/bin/python" -c "import rclpy, numpy, cv2, rosbags, amphi_formation" 
  touch "$stamp"
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export PATH="$venv/bin:$PATH"
