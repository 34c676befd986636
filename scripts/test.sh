#!/usr/bin/env bash
# The whole test suite from a fresh clone: bootstrap .venv, lint (ruff, then mypy on src/ per mypy.ini), build with
# colcon, run pytest.  Without arguments two phases: first the ROS-free unit tests together with the ROS process
# tests marked `parallel` (lock-step runs or no real-time loop, exact results: each claims its own ROS domain and
# log dir through tests/ros_harness.py) on two pytest-xdist workers; then every other node, integration and
# conformance test one at a time (free-running real-time loops and timing checks get the machine to themselves).
# Arguments go to one pytest run.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
bash scripts/test_deps.sh  # chromium for the live page test
source scripts/env.sh
.venv/bin/ruff check src tests benchmarks scripts
.venv/bin/mypy --config-file mypy.ini
bash scripts/colcon_check.sh
if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest -q "$@"
fi
status=0
ros_tests=(tests/node tests/integration tests/conformance)
.venv/bin/python -m pytest -q -n 2 -m "unit or parallel" tests/unit "${ros_tests[@]}" || status=$?
.venv/bin/python -m pytest -q -m "not unit and not parallel" "${ros_tests[@]}" || status=$?
exit "$status"
