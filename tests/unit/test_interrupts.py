"""hybrid_common.errors.run_tool: SIGINT ends a program with a result with 130, SIGTERM and SIGHUP with 143,
also when SIGINT was inherited ignored (a program started with ``&`` from a script without job control)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

PROGRAM = """
import sys, time
from hybrid_common.errors import run_tool

def body():
    print("ready", flush=True)
    time.sleep(60)
    return 0

sys.exit(run_tool("probe", body))
"""


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # what bash does for `cmd &` without job control


@pytest.mark.parametrize(("sig", "code", "inherited_ignore"), [
    (signal.SIGINT, 130, False), (signal.SIGINT, 130, True), (signal.SIGTERM, 143, True), (signal.SIGHUP, 143, True)])
def test_signal_ends_a_tool_with_its_exit_code(sig: signal.Signals, code: int, inherited_ignore: bool) -> None:
    proc = subprocess.Popen([sys.executable, "-c", PROGRAM], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_ignore_sigint if inherited_ignore else None)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(0.2)
        proc.send_signal(sig)
        rc = proc.wait(timeout=20)
    finally:
        proc.kill()
    assert rc == code, proc.stderr.read() if proc.stderr else ""
