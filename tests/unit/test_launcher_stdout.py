"""``hybrid-testbed``'s standard output carries only its results: what a library writes to file descriptor 1 at the
C level (Fast DDS logs its errors there: "Failed init_port ...: open_and_lock_file failed") goes to stderr, so a
``--json`` summary stays one JSON document."""

from __future__ import annotations

import json
import subprocess
import sys

CHILD = """
import json, os, sys
from hybrid_testbed.cli import keep_stdout_for_results
keep_stdout_for_results()
os.write(1, b"[RTPS_TRANSPORT_SHM Error] Failed init_port fastrtps_port7003: open_and_lock_file failed\\n")
print(json.dumps({"exit_code": 0, "rows": {"hybrid": [1.5]}}))
os.write(1, b"more C-level noise\\n")
"""


def test_c_level_writes_to_stdout_go_to_stderr_and_the_json_stays_alone() -> None:
    r = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"exit_code": 0, "rows": {"hybrid": [1.5]}}, r.stdout
    assert "open_and_lock_file failed" in r.stderr and "more C-level noise" in r.stderr, r.stderr
