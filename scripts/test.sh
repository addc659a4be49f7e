#!/usr/bin/env bash
# Set up a virtual environment with ROS 2 Jazzy from PyPI and run every test.
# Usage: scripts/test.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
# DDS stays on this machine; the test fixtures also pick a fresh domain id per run.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$((RANDOM % 100 + 1))}"
export ROS_PYTHON_CHECK_FIELDS=1
export ROS_LOG_DIR="${ROS_LOG_DIR:-$(mktemp -d)}"
PYTHON="${PYTHON:-python3}"
VENV="${VENV:-.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q ".[ros,bags,test,figures,calibration]"
exec "$VENV/bin/python" -m pytest "$@"
