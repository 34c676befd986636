#!/usr/bin/env bash
# Build ros2_ws with colcon and check that every package is detected as ros.ament_python (an invalid
# package.xml silently degrades to a plain python package) and that its package data is installed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root/ros2_ws"
# shellcheck disable=SC1091
source "$root/.venv/bin/activate"
listing="$(colcon list)"
echo "$listing"
for pkg in hybrid_common hybrid_design structure_sim active_controller hybrid_testbed; do
  if ! grep -qE "^${pkg}\s.*\(ros\.ament_python\)" <<<"$listing"; then
    echo "colcon_check: package $pkg is not detected as ros.ament_python" >&2
    exit 1
  fi
done
colcon build --event-handlers console_cohesion- status- summary+ >/dev/null
test -f install/hybrid_design/share/ament_index/resource_index/packages/hybrid_design
find install/hybrid_common -name lu-skelton-5story.yaml | grep -q . || {
  echo "colcon_check: package data (models) missing from the colcon install" >&2; exit 1; }
echo "colcon_check: ok"
