#!/usr/bin/env bash
# System packages the tests need beyond .venv: Debian's chromium, the headless browser of the live page test
# (tests/integration/test_it_live.py, tests/headless_browser.py).  Installed when missing; when it cannot be installed
# this says so and the test fails naming the package (never a silent skip).
set -uo pipefail
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
  echo "test_deps: installing Debian's chromium (apt-get install -y chromium) for the live page test" >&2
  if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } >/dev/null 2>&1; then
    echo "test_deps: could not install chromium (apt-get install -y chromium); the live page test will fail naming it" >&2
  fi
fi
exit 0
