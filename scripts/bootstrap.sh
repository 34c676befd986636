#!/usr/bin/env bash
# Create (or reuse) .venv with the pinned requirements and the five packages installed editable.
# Idempotent: when requirements.txt and the setup.py files are unchanged it only checks a stamp.
# pip's output goes to .venv/bootstrap.log (its tail is shown when an install fails).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
PY="${PYTHON:-python3}"
stamp=".venv/.bootstrap-stamp"
want="$(cat requirements.txt src/*/setup.py | sha256sum | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
echo "bootstrap: installing the pinned environment into .venv (log: .venv/bootstrap.log)" >&2
[ -x .venv/bin/python ] || "$PY" -m venv .venv
log=.venv/bootstrap.log
run() {
  if ! "$@" >>"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "bootstrap: failed: $*" >&2
    exit 1
  fi
}
run .venv/bin/python -m pip install --upgrade pip
run .venv/bin/python -m pip install -r requirements.txt
run .venv/bin/python -m pip install --no-deps -e src/hybrid_common -e src/hybrid_design -e src/structure_sim -e src/active_controller -e src/hybrid_testbed
echo "$want" > "$stamp"
echo "bootstrap: done" >&2
