"""hybrid_testbed.report without ROS: a complete plant record is tabulated (exit 0, hybrid row equal to an offline
run), a record with missing samples is refused (exit 4, the table says how much, no reduction), the real-time line
and ``run.realtime`` / ``run.cpu_affinity`` in the JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.design_io import Design
from hybrid_common.model import load_model
from hybrid_common.plant import Controller
from hybrid_testbed.report import ReportInput, realtime_line, report
from hybrid_testbed.run import RunResult
from hybrid_testbed.testbed_config import load_config
from structure_sim.ground_motion import make_ground_motion

from hybrid_testbed import testbed_summary as ts

RT = {"samples": 201, "commands_on_time": 200, "commands_late": 1, "commands_missing": 0, "on_time_fraction": 200 / 201,
      "max_command_age_samples": 1, "safe_hold_episodes": 0, "plant_real_time_factor": 1.0, "plant_cpu_percent": 30.0,
      "controller_latency_us": {"p50": 270.0, "p99": 610.0, "max": 1500.0}, "controller_cpu_percent": 25.0}


def _input(tmp_path: Path, keep: int) -> ReportInput:
    cfg = load_config("lab-5story-si")
    cfg.sample_rate, cfg.ground_motion = 100.0, {"kind": "sine", "duration": 2.0}
    model = load_model("lab-5story-si")
    p = np.zeros(len(model.devices))
    design = Design(model, p, Controller.zero(len(model.control_floors), len(model.sensors)), model.sensor_names,
                    model.input_names, 5.0, "test", {"mode": "passive"})
    gm, ag = make_ground_motion("sine", dt=0.01, duration=2.0, pga=1.0)
    # the "plant record" of a zero controller is the passive run, computed offline
    off = ts.offline_open_loop(model, ag, 0.01, p)
    n, A = ag.size, len(model.actuators)
    rec = {"t": np.arange(n) * 0.01, "q": off["q"], "qdot": off["qdot"], "accel_abs": off["abs_acc"], "a_g": ag,
           "force": np.zeros((n, A)), "command_index": np.arange(n)}
    rec = {k: v[:keep] for k, v in rec.items()}
    run = ts.run_from_plant_record(rec, n, {}, len(model.control_floors), [], [a.name for a in model.actuators],
                                   model.input_names)
    run.record_file = str(tmp_path / "structure_sim.record.npz")
    facts = {"sim_samples": keep, "commands_accepted": keep, "realtime": RT}
    aff = {"requested": True, "enabled": True, "plant_cores": [0], "controller_cores": [1], "reason": None,
           "errors": []}
    res = RunResult(run, 2.0, {"structure_sim": 0}, [], False, facts, "", 0, aff, True)
    return ReportInput(cfg, design, tmp_path / "design.yaml", gm, ag, res, tmp_path)


def test_complete_record_is_tabulated(tmp_path, capsys):
    ri = _input(tmp_path, keep=201)
    assert report(ri, True, False, lambda _m: None) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["run"]["complete"] and out["run"]["realtime"] == RT and out["run"]["cpu_affinity"]["enabled"]
    assert out["rows"]["hybrid"]["peak_drift"] == pytest.approx(out["rows"]["passive"]["peak_drift"], rel=1e-12)
    # the design model driven by the record's a_g and (zero) forces is the record itself: no prediction error
    assert out["rows"]["predicted"]["peak_drift"] == pytest.approx(out["rows"]["hybrid"]["peak_drift"], rel=1e-12)
    assert len(out["prediction_nrmse"]) == 5 and max(out["prediction_nrmse"]) < 1e-12, out["prediction_nrmse"]
    assert report(_input(tmp_path, keep=201), False, False, lambda _m: None) == 0
    text = capsys.readouterr().out
    assert any(ln.startswith("predicted ") for ln in text.splitlines()) and "drift NRMSE per story" in text
    assert realtime_line(RT) in text and "on time 200 (99.50 %)" in text and "p50/p99/max 270/610/1500 us" in text


def test_missing_samples_exit_4_and_no_reduction(tmp_path, capsys):
    ri = _input(tmp_path, keep=150)
    assert report(ri, False, False, lambda _m: None) == 4
    captured = capsys.readouterr()
    line = next(ln for ln in captured.out.splitlines() if ln.startswith("hybrid "))
    assert "incomplete: 51 of 201 samples missing" in line and "%" not in line
    assert "plant record incomplete: 51 of 201 samples missing" in captured.err
    assert report(_input(tmp_path, keep=150), True, False, lambda _m: None) == 4
    out = json.loads(capsys.readouterr().out)
    assert not out["run"]["complete"] and out["rows"]["hybrid"]["peak_drift"] is None
    assert "predicted" not in out["rows"] and out["prediction_nrmse"] is None  # no prediction from part of a run
    assert out["reduction_vs_uncontrolled"]["hybrid"]["peak_drift"] is None


def test_realtime_line_says_what_is_not_reported():
    assert realtime_line({}).count("?") >= 10
