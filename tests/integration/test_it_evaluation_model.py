"""End to end on the evaluation model (issue 16): ``hybrid-testbed lab-5story-si --evaluation-model
lab-5story-si-table --duration 5`` in lock-step, for both plants (``structure-sim``, and ``fake-daq`` behind
``testbed-bridge``): the run completes without a safe hold, the hybrid design keeps the drift finite and below the
uncontrolled evaluation building's, and the plant's record and summary name the evaluation model with the building
it met."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hybrid_common.evaluation_model import load_evaluation_model
from ros_harness import run_node
from structure_sim.plant_record import load_evaluation

# may run beside another test (pytest.ini, marker parallel): a lock-step launcher run
pytestmark = pytest.mark.parallel

TABLE = "lab-5story-si-table"


@pytest.mark.timeout(300)
def test_lab_table_run_through_the_launcher(tmp_path, ros_env, lab_hybrid_design, plant):
    out = tmp_path / "run"
    r = run_node("hybrid-testbed", ros_env, args=["lab-5story-si", "--design", str(lab_hybrid_design),
                                                  "--evaluation-model", TABLE, "--duration", "5", "--json",
                                                  "--out", str(out)], timeout=240)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["plant"] == plant and summary["lockstep"] and summary["evaluation_model"] == TABLE
    run = summary["run"]
    assert run["complete"] and all(c == 0 for c in run["exit_codes"].values()), run
    assert run["lockstep_timeouts"] == 0 and run["watchdog_episodes"] == 0, run
    assert run["realtime"]["safe_hold_episodes"] == 0, run["realtime"]
    # the plant says which evaluation model ran and which building it met (the file's factors)
    ran = run["evaluation_model"]
    table = load_evaluation_model(TABLE)
    assert ran["evaluation_model"] == TABLE and ran["delay_s"] == table.delay and ran["actuator_order"] == 1
    assert ran["building"]["factors"]["stiffness"] == list(table.building.factors["stiffness"])
    source = "fake_daq" if plant == "bridge" else "structure_sim"
    assert load_evaluation(out / "logs" / f"{source}.record.npz") == ran
    # a finite, bounded drift: below the uncontrolled evaluation building's under the same motion
    rows = summary["rows"]
    hybrid, bare = rows["hybrid"]["peak_drift"], rows["uncontrolled"]["peak_drift"]
    assert math.isfinite(hybrid) and 0 < hybrid < 0.8 * bare, (hybrid, bare)
    rec = np.load(out / "hybrid_run.npz")
    assert np.isfinite(rec["q"]).all() and np.abs(rec["q"]).max() < 0.1  # within the +-100 mm position range
