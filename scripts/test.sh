#!/usr/bin/env bash
# The whole test suite from a fresh clone: bootstrap .venv, lint (ruff, then mypy on src/ per mypy.ini), build with
# colcon, run pytest.  Without arguments the ROS-free unit tests run first on two pytest-xdist workers (CPU-bound
# numerics, independent of each other), then the node, integration and conformance tests one at a time (they run
# real ROS processes with real-time loops, so they get the machine to themselves).  Arguments go to one pytest run.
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
.venv/bin/python -m pytest -q -n 2 tests/unit || status=$?
.venv/bin/python -m pytest -q tests/node tests/integration tests/conformance || status=$?
exit "$status"
