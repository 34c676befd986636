"""Unit tests of the launcher's fact readers (hybrid_testbed.facts) on sample JSON in the formats of
hybrid_common.contract: push status, plant summary files (sim, bridge + fake DAQ), controller summary."""

from __future__ import annotations

import json

from hybrid_common import contract
from hybrid_testbed import facts


def _status(design_id="abc", complete=True, p="accepted", k="accepted", reason=""):
    return {"design_id": design_id, "complete": complete,
            "targets": {"p": {"node": "/lab1/structure_sim", "state": p, "reason": reason if p != "accepted" else ""},
                        "K": {"node": "/lab1/active_controller", "state": k, "reason": ""}}, "run_id": "run-1"}


def test_push_outcome_accepted_pending_and_other_design():
    assert set(contract.PUSH_STATUS_KEYS) <= set(_status())
    assert facts.push_outcome(_status(), "abc") == ("", True)
    assert facts.push_outcome(_status(complete=False, k="pending"), "abc") == ("", False)  # not answered yet
    assert facts.push_outcome(_status(), "other") == ("", False)  # an older design's push
    assert facts.push_outcome(None, "abc") == ("", False)


def test_push_outcome_failures_name_target_node_and_reason():
    err, done = facts.push_outcome(_status(p="rejected", reason="p.story_1.damping out of range"), "abc")
    assert not done and "(p)" in err and "/lab1/structure_sim" in err and "rejected" in err and "damping" in err
    err, done = facts.push_outcome(_status(complete=False, k="unavailable"), "abc")
    assert not done and "(K)" in err and "unavailable" in err
    # bridge plant: p is skipped (push_to_sim ''), K alone is enough; with push_p a skipped p is an error
    assert facts.push_outcome(_status(p="skipped"), "abc", push_p=False) == ("", True)
    err, done = facts.push_outcome(_status(p="skipped"), "abc", push_p=True)
    assert not done and "(p)" in err and "skipped" in err


def _sim_summary():
    return {"node": "/structure_sim", "samples": 401, "lockstep_timeouts": 2,
            "commands": {"accepted": 399, "malformed": 1, "clipped": 7},
            "watchdog": {"episodes": 3, "samples_zero_force": 12},
            "realtime": {"samples": 401, "commands_on_time": 398, "commands_late": 1, "commands_missing": 2,
                         "on_time_fraction": 398 / 401, "max_command_age_samples": 4, "safe_hold_episodes": 3,
                         "plant_real_time_factor": 0.97, "plant_cpu_percent": 31.5}}


def test_sim_facts_from_summary_file(tmp_path):
    path = tmp_path / "structure_sim.summary.json"
    path.write_text(json.dumps(_sim_summary()))
    got = facts.sim_facts(facts.read_json(path))
    assert got == {"sim_samples": 401, "lockstep_timeouts": 2, "commands_accepted": 399, "commands_malformed": 1,
                   "commands_clipped": 7, "watchdog_episodes": 3, "watchdog_zero_force_samples": 12}
    rt = facts.realtime_facts(facts.read_json(path))
    assert list(rt) == list(contract.REALTIME_KEYS)
    assert rt["commands_missing"] == 2 and isinstance(rt["samples"], int) and rt["plant_cpu_percent"] == 31.5


def test_missing_or_malformed_files_give_no_facts(tmp_path):
    assert facts.read_json(tmp_path / "none.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    assert facts.read_json(tmp_path / "bad.json") is None
    (tmp_path / "list.json").write_text("[1, 2]")
    assert facts.read_json(tmp_path / "list.json") is None
    assert facts.sim_facts(None) == {}
    assert facts.sim_facts({"samples": "many", "commands": {"accepted": None}}) == {}
    assert all(v is None for v in facts.realtime_facts({"realtime": {"samples": float("nan")}}).values())


def test_bridge_facts_take_samples_from_the_daq_and_commands_from_the_bridge():
    daq = {"node": "fake_daq", "samples": 1001, "lockstep_timeouts": 0, "commands": {"accepted": 990},
           "watchdog": {"episodes": 1, "samples_zero_force": 5}}
    bridge = {"node": "/testbed_bridge", "commands": {"accepted": 995, "malformed": 2, "clipped": 0},
              "watchdog": {"episodes": 4, "samples_zero_force": 9}}
    assert facts.bridge_facts(daq, bridge) == {
        "sim_samples": 1001, "lockstep_timeouts": 0, "watchdog_episodes": 1, "watchdog_zero_force_samples": 5,
        "commands_accepted": 995, "commands_malformed": 2, "commands_clipped": 0}
    assert facts.bridge_facts(daq, None)["sim_samples"] == 1001 and "commands_accepted" not in facts.bridge_facts(
        daq, None)


def test_controller_facts():
    got = facts.controller_facts({"latency_us": {"p50": 270.5, "p99": 610.0, "max": 1500}, "cpu_percent": 25.0})
    assert got == {"controller_latency_us": {"p50": 270.5, "p99": 610.0, "max": 1500}, "controller_cpu_percent": 25.0}
    assert facts.controller_facts(None) == {"controller_latency_us": {"p50": None, "p99": None, "max": None},
                                            "controller_cpu_percent": None}
