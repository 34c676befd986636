"""The free-running ``hybrid-testbed`` runs shared by several integration tests (fixture ``free_running_runs``,
tests/integration/conftest.py): each test checks another aspect of the same run, the run itself happens once."""

from __future__ import annotations

import subprocess
from pathlib import Path

from ros_harness import BIN, claim_domain, run_node
from ros_harness import ros_env as harness_env


class FreeRunningRuns:
    """One free-running ``hybrid-testbed`` run per plant, shared by the tests that each check another aspect of it
    (test_it_launcher: the real-time figures and the predicted row; test_it_composition: composed, the record
    complete): ``lab-5story-si --design <lab_active_design> --no-lockstep --plant PLANT --sample-rate 200 --duration 2
    --json --out DIR``, run on first use in its own claimed domain, its result kept for the session."""

    RATE = 200.0  # Hz
    DURATION = 2.0  # s

    def __init__(self, tmp: Path, design: Path) -> None:
        self.tmp, self.design = tmp, design
        self.runs: dict[str, tuple[subprocess.CompletedProcess, Path]] = {}

    def get(self, plant: str) -> tuple[subprocess.CompletedProcess, Path]:
        """(the launcher's completed process, its ``--out`` directory) of the run with ``plant``."""
        if plant not in self.runs:
            work = self.tmp / plant
            work.mkdir(parents=True, exist_ok=True)
            with claim_domain() as domain:
                env = harness_env(work, domain, HYBRID_TESTBED_CACHE=str(work / "design_cache"),
                                  HYBRID_TESTBED_PLANT=plant)
                r = run_node(str(BIN / "hybrid-testbed"), env,
                             args=["lab-5story-si", "--design", str(self.design), "--no-lockstep", "--plant", plant,
                                   "--sample-rate", str(self.RATE), "--duration", str(self.DURATION), "--json",
                                   "--out", str(work / "run")], timeout=100)
            self.runs[plant] = (r, work / "run")
        return self.runs[plant]
