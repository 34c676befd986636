#!/usr/bin/env bash
# The whole test suite from a fresh clone: bootstrap .venv, lint (ruff, then mypy on src/ per mypy.ini), build with
# colcon, run pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
bash scripts/test_deps.sh  # chromium for the live page test
source scripts/env.sh
.venv/bin/ruff check src tests benchmarks scripts
.venv/bin/mypy --config-file mypy.ini
bash scripts/colcon_check.sh
.venv/bin/python -m pytest -q tests "$@"
