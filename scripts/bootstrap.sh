#!/usr/bin/env bash
# Create (or reuse) .venv with the pinned requirements and the three packages installed editable.
# Idempotent: a second call only re-checks. Usage: source-free, `bash scripts/bootstrap.sh`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
PY="${PYTHON:-python3}"
stamp=".venv/.bootstrap-stamp"
want="$(cat requirements.txt src/*/setup.py | sha256sum | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.txt
.venv/bin/python -m pip install -q --no-deps -e src/hybrid_design -e src/structure_sim -e src/active_controller
echo "$want" > "$stamp"
