#!/usr/bin/env bash
# The main job from a fresh clone: bootstrap .venv, compute the paper's hybrid design (gamma1 = 10) and
# run the simulated testbed under El Centro with it (design -> sim + controller over ROS 2), printing the
# design summary and the uncontrolled / passive / hybrid response table. Outputs go to ./out/.
# Extra arguments are passed to hybrid-testbed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
source scripts/env.sh
mkdir -p out
.venv/bin/hybrid-design --model lu-skelton-5story --gamma1 10 --mode hybrid --out out/design.yaml
if [ -x .venv/bin/hybrid-testbed ]; then
  .venv/bin/hybrid-testbed --design out/design.yaml --out out/run "$@"
fi
