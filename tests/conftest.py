"""Shared test set-up: the project's ROS defaults, ``tests/`` importable (:mod:`ros_harness`), a free ROS domain."""

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

_here = str(Path(__file__).resolve().parent)
if _here not in sys.path:
    sys.path.insert(0, _here)

from ros_harness import BIN, claim_domain, use_localhost_discovery  # noqa: E402

use_localhost_discovery()
os.environ.setdefault("MPLBACKEND", "Agg")
# The console scripts (structure-sim, active-controller, ...) live beside the interpreter running the tests.
if str(BIN) not in os.environ.get("PATH", "").split(os.pathsep):
    os.environ["PATH"] = str(BIN) + os.pathsep + os.environ.get("PATH", "")


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A random ROS domain (1..232) that no socket uses and no other harness user holds, for this test only."""
    with claim_domain() as domain:
        yield domain
