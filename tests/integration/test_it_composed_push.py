"""A design push to the composed free-running testbed does not stall the sim (issue 18, item 4).

``hybrid-control-host --plant sim`` (the sim and the controller on one executor, the sim free-running at 1 kHz on
its tick timer) gets two pushes mid-run the way ``hybrid-design-node`` makes them (the eight controller matrices,
every ``p.<device>``, ``design_id`` and the fingerprint in one ``set_parameters_atomically`` call):

1. a ``K`` that passes the cheap checks but not the validation (the second design with its output gain 10^4 times:
   the sampled closed loop is unstable);
2. the second design (another ``p`` and ``K``).

Each push is answered at once ("accepted, switching once prepared"); the outcome is data on ``controller/status``:
``switch`` = ``refused`` with the reason, ``count.rejected_K`` one up, the running design and its parameters kept
(the pushed values set back); then ``switched`` with ``design_id`` the new design's.

The late samples are counted from the run's own data.  For each push the controller's status gives the wall time
from the push to its outcome (``switch_prepare_s``) and the samples it answered meanwhile (``switch_samples``); the
sim's summary gives its throughput over the whole run (``plant_real_time_factor``) and the samples it took more than
a period after they were due (``samples_late``) or lost to a stall (``tick_overruns``).  Before the preparation
moved off the executor, the tick stopped for the whole preparation (0.1-1 s: no sample at all in it).  Now the
samples during the preparation come at least at a fifth of the run's own average pace (measured: 38-100 %; the
worker's CPU competes with the sim on 2 cores): a bound that holds on this loaded machine (other test runs beside:
the sim itself may not keep 1 kHz), where an absolute bound on late samples would not.  The late samples during
each preparation (expected minus answered) are printed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from design_push import design_push_params, second_design
from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.design_io import load_design
from hybrid_common.plant import Controller
from ros_harness import ProcessGroup, TopicObserver
from sensor_msgs.msg import JointState

MODEL = "lab-5story-si"
RATE = 1000.0
DURATION = 8.0
#: the samples answered while a switch is prepared, at least this fraction of the run's average pace (measured on
#: this loaded machine: 38-100 %; an executor that waits for the preparation answers none)
PACE_FRACTION = 0.2

def _status(messages: list) -> dict[str, str]:
    return {kv.key: kv.value for kv in messages[-1].status[0].values} if messages else {}


@pytest.mark.timeout(120)
def test_a_push_to_the_composed_free_running_sim_costs_no_stall(tmp_path: Path, ros_env: dict[str, str],
                                                               ros_domain: int, lab_active_design: Path) -> None:
    design = load_design(lab_active_design)
    sim_summary, ctrl_summary = tmp_path / "sim.json", tmp_path / "controller.json"
    params = {
        "/structure_sim": {"ros__parameters": {
            "design_file": str(lab_active_design), "sample_rate": RATE, "duration": DURATION, "pga_g": 0.1,
            "lockstep": False, "exit_on_end": True, "wait_for_subscribers": 1, "wait_timeout": 60.0,
            "summary_file": str(sim_summary), "monitor_rate": 20.0}},
        "/active_controller": {"ros__parameters": {
            "design_file": str(lab_active_design), "sample_rate": RATE, "summary_file": str(ctrl_summary),
            "monitor_rate": 20.0, "stale_timeout": 0.5}},
    }
    params_file = tmp_path / "host.params.yaml"
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    p_b, K_b = second_design(MODEL)
    K_bad = Controller(K_b.Ac, K_b.Bc, 1e4 * np.asarray(K_b.Cc), 1e4 * np.asarray(K_b.Dc))
    with ProcessGroup(ros_env, tmp_path / "logs") as group:
        host = group.start("hybrid-control-host", args=["--plant", "sim", "--ros-args", "--params-file",
                                                        str(params_file)])
        with TopicObserver(ros_domain, "composed_push_tester") as obs:
            status = obs.subscribe("/controller/status", DiagnosticArray)
            # the switch's worker process up before the run starts (the sim waits for this test's subscription)
            assert obs.spin_until(lambda: not host.alive() or _status(status).get("switch_worker") == "ready",
                                  60.0), host.output()
            assert host.alive(), host.output()
            old = obs.get_parameters("/active_controller", ["Cc", "design_id"])
            obs.subscribe("/structure/sensors", JointState)
            assert obs.wait_for("/structure/sensors", 5, 20.0), host.output()  # the run started
            obs.spin_for(1.0)

            res = obs.set_parameters_atomically("/active_controller",
                                                design_push_params(MODEL, K_bad, p_b, "push-bad"))
            assert res.successful, res.reason  # answered at once: accepted, switching once prepared
            assert obs.spin_until(lambda: _status(status).get("switch_design_id") == "push-bad"
                                  and _status(status).get("switch") == "refused", 20.0), _status(status)
            st = _status(status)
            assert st["design_id"] == design.design_id and st["count.rejected_K"] == "1", st
            assert st["switch_reason"].startswith("rejected:"), st
            switches = [(float(st["switch_prepare_s"]), int(st["switch_samples"]))]
            kept = obs.get_parameters("/active_controller", ["Cc", "design_id"])
            assert kept["design_id"] == old["design_id"] == design.design_id
            np.testing.assert_array_equal(kept["Cc"], old["Cc"])  # the refused values set back

            res = obs.set_parameters_atomically("/active_controller", design_push_params(MODEL, K_b, p_b, "push-b"))
            assert res.successful, res.reason  # answered at once: accepted, switching once prepared
            assert obs.spin_until(lambda: _status(status).get("switch") == "switched"
                                  and _status(status).get("design_id") == "push-b", 20.0), _status(status)
            st = _status(status)
            assert st["switch_design_id"] == "push-b"
            switches.append((float(st["switch_prepare_s"]), int(st["switch_samples"])))
            assert host.alive(), host.output()
            assert obs.spin_until(lambda: not host.alive(), DURATION + 30.0), "the run did not end"
    assert host.returncode == 0, host.output()
    sim = json.loads(sim_summary.read_text())
    assert sim["complete"] and sim["samples"] == sim["record_samples"], sim
    pace = sim["realtime"]["plant_real_time_factor"] * RATE  # samples per wall second, the run's average
    print(f"composed free-running {RATE:g} Hz, {sim['samples']} samples at {pace:.0f} per s on average; "
          f"{sim['samples_late']} samples late by more than a period, {sim['tick_overruns']} lost to stalls")
    for (prep_s, answered), what in zip(switches, ("refused K", "design b")):
        print(f"  push ({what}): prepared in {prep_s * 1e3:.0f} ms, {answered} samples answered meanwhile, "
              f"{max(0, round(prep_s * RATE) - answered)} late")
        if what == "design b":  # a new p: the validation plant, limits and capacity sweep (the refusal can be quick)
            assert prep_s >= 0.02, "the preparation was too quick to tell"
        assert answered >= PACE_FRACTION * pace * prep_s - 2, (what, prep_s, answered, pace)  # 2: sample rounding
    assert json.loads(ctrl_summary.read_text())["design_id"] == "push-b"
