"""Child-process helpers shared by the benchmarks (each benchmark runs as a script from any directory)."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path


def start(argv: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    """Start a node process in its own session, output to ``log``."""
    return subprocess.Popen(argv, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen) -> None:
    """SIGINT (the nodes exit 0 on it), SIGKILL after 10 s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
