"""Shared test set-up: the project's ROS defaults, ``tests/`` importable (:mod:`ros_harness`, :mod:`independent`)
from every folder, a marker per folder (``pytest -m unit``), a free ROS domain, the paper's active design computed
once per session."""

import os
import subprocess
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
# No launcher of a test cleans Fast DDS's shared memory: the suite's runs start concurrently (two workers), and the
# clean-up makes a participant starting meanwhile fail (hybrid_common.ros_runtime.clean_stale_shm).  The suite's
# controlling process cleans once before any test and once after the last (pytest_configure, pytest_unconfigure).
os.environ["HYBRID_SHM_CLEAN"] = "0"
# The console scripts (structure-sim, active-controller, ...) live beside the interpreter running the tests.
if str(BIN) not in os.environ.get("PATH", "").split(os.pathsep):
    os.environ["PATH"] = str(BIN) + os.pathsep + os.environ.get("PATH", "")


def _clean_shared_memory(config: pytest.Config) -> None:
    """In the controlling process only (not an xdist worker: none of them runs yet, or any more)."""
    if not hasattr(config, "workerinput"):
        from hybrid_common.ros_runtime import clean_stale_shm

        clean_stale_shm()


def pytest_configure(config: pytest.Config) -> None:
    _clean_shared_memory(config)


def pytest_unconfigure(config: pytest.Config) -> None:
    _clean_shared_memory(config)


#: folder of tests/ -> marker of every test in it (registered in pytest.ini)
FOLDER_MARKERS = ("unit", "node", "integration", "conformance")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Marks each test with the name of its folder under ``tests/``."""
    here = Path(_here)
    for item in items:
        path = Path(str(item.fspath)).resolve()
        if here in path.parents and (folder := path.relative_to(here).parts[0]) in FOLDER_MARKERS:
            item.add_marker(folder)


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A random ROS domain (1..232) that no socket uses and no other harness user holds, for this test only."""
    with claim_domain() as domain:
        yield domain


@pytest.fixture(scope="session")
def paper_active_design_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's building, active design at gamma1 = 10, by ``hybrid-design`` (computed once per session)."""
    path = tmp_path_factory.mktemp("paper_active") / "d10.yaml"
    subprocess.run([str(BIN / "hybrid-design"), "--mode", "active", "--gamma1", "10", "--out", str(path), "--quiet",
                    "--no-plots"], check=True, timeout=120)
    return path
