"""Unit tests of the ROS-free testbed summary numerics (hybrid_testbed.testbed_summary) and the testbed configs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hybrid_common.model import load_model
from hybrid_common.plant import structural_matrices
from hybrid_testbed.launcher import ConfigError, builtin_configs, load_config
from scipy.integrate import solve_ivp

from hybrid_testbed import testbed_summary as ts


def test_drifts_and_metrics_by_hand():
    q = np.array([[0.0, 0.0], [1.0, 3.0], [-2.0, -1.0]])
    d = ts.story_drifts(q)
    np.testing.assert_array_equal(d, [[0, 0], [1, 2], [-2, 1]])
    acc = np.array([[0.0, 0.5], [-4.0, 1.0], [2.0, 0.0]])
    s = np.array([[1.0, 0.0], [-3.0, 0.0], [1.0, 0.0]])
    m = ts.response_metrics(q, acc, s)
    assert m["peak_drift"] == 2.0 and m["peak_drift_story"] in (1, 2)
    assert m["rms_drift"] == pytest.approx(np.sqrt(5 / 3))        # story 1: (0 + 1 + 4) / 3
    assert m["peak_abs_acc"] == 4.0
    assert m["peak_force"] == 3.0 and m["rms_force"] == pytest.approx(np.sqrt(11 / 3))
    m0 = ts.response_metrics(q, acc)
    assert m0["peak_force"] == 0.0 and m0["rms_force"] == 0.0


def test_offline_rows_against_solve_ivp_and_passive_better_with_damping():
    model = load_model("lab-5story-si")
    dt = 0.002
    t = np.arange(0, 2.0 + 1e-12, dt)
    ag = 1.5 * np.sin(2 * np.pi * 1.5 * t)  # resonant
    p = np.zeros(len(model.devices))
    p[model.device_names.index("story_1.damping")] = 2097.0
    rows = ts.summary_rows(model, p, ag, dt, None)
    assert set(rows) == {"uncontrolled", "passive"}
    # independent: the bare building integrated with solve_ivp (ground linear between samples)
    M, D, K = structural_matrices(model)
    Mi = np.linalg.inv(M)

    def f(tt, x):  # noqa: ANN001, ANN202
        a = np.interp(tt, t, ag)
        return np.r_[x[5:], Mi @ (-D @ x[5:] - K @ x[:5]) - a]

    sol = solve_ivp(f, (0, t[-1]), np.zeros(10), t_eval=t, rtol=1e-10, atol=1e-12, max_step=dt)
    peak = np.max(np.abs(ts.story_drifts(sol.y[:5].T)))
    assert rows["uncontrolled"]["peak_drift"] == pytest.approx(peak, rel=1e-4)
    assert rows["passive"]["peak_drift"] < rows["uncontrolled"]["peak_drift"]
    red = ts.reductions(rows)
    assert red["uncontrolled"]["peak_drift"] == 0.0 and red["passive"]["peak_drift"] > 0


def test_save_and_table(tmp_path):
    t = np.array([0.0, 0.01, 0.02])
    rec = {"t": t, "q": np.c_[t, 2 * t], "qdot": np.zeros((3, 2)), "accel_abs": np.ones((3, 2)),
           "a_g": 0.1 * np.ones(3),
           "force": np.array([[1.0, -1.0], [1.0, -1.0], [0.0, 0.0]]), "command_index": np.array([0, 1, -1])}
    u = {ts.stamp_key(v): [0.5, 0.5] for v in t[:2]}  # last u not received (monitoring only)
    run = ts.run_from_plant_record(rec, 3, u, 2, ["floor_1", "floor_2"], ["story_1.brace", "story_2.brace"],
                                   ["floor_1.force", "floor_2.force"])
    assert run.n == 3 and run.complete() and run.monitoring_missing == {"floor_forces": 1}
    assert np.isnan(run.floor_forces[2]).all()
    npz, csv = run.save(tmp_path)
    data = np.load(npz)
    np.testing.assert_array_equal(data["q"][:, 1], [0.0, 0.02, 0.04])
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("t,ground_accel,floor_1.position") and len(lines) == 4
    model = load_model("lab-5story-si")
    rows = ts.summary_rows(model, np.zeros(10), np.zeros(3), 0.01, None)
    rows["hybrid"] = ts.response_metrics(run.q, run.abs_acc, run.story_forces[:2])
    table = ts.format_table(rows, "SI")
    assert "uncontrolled" in table and "hybrid" in table and "peak drift [m]" in table
    assert json.loads(ts.dumps({"x": np.float64("nan"), "y": np.arange(2)})) == {"x": None, "y": [0, 1]}


def test_builtin_configs_load():
    assert {"lu-skelton-5story", "lab-5story-si"} <= set(builtin_configs())
    lu = load_config("lu-skelton-5story")
    assert lu.model == "lu-skelton-5story" and lu.lockstep and lu.ground_motion["kind"] == "el_centro"
    lab = load_config("lab-5story-si")
    kw = lab.ground_kwargs()
    assert kw["pga"] == pytest.approx(0.15 * 9.80665) and kw["dt"] == pytest.approx(1 / lab.sample_rate)
    with pytest.raises(ConfigError):
        load_config("no-such-config")


def _plant_record(n: int, n_floors: int = 2, n_act: int = 2) -> dict[str, np.ndarray]:
    t = np.arange(n) * 0.01
    q = np.outer(np.sin(t), np.arange(1, n_floors + 1)) * 1e-3
    return {"t": t, "q": q, "qdot": np.zeros((n, n_floors)), "accel_abs": np.outer(np.cos(t), np.ones(n_floors)),
            "a_g": 0.1 * np.ones(n), "force": np.outer(np.linspace(-3, 5, n), np.ones(n_act)),
            "command_index": np.arange(n) - 1}


def test_plant_record_file_gives_the_hybrid_row(tmp_path):
    from hybrid_common.contract import PLANT_RECORD_FIELDS

    rec = _plant_record(50)
    path = tmp_path / "structure_sim.record.npz"
    np.savez(path, **rec)
    loaded = ts.load_plant_record(path)
    assert loaded is not None and set(loaded) == set(PLANT_RECORD_FIELDS)
    u = {ts.stamp_key(t): [0.5, -0.5] for t in rec["t"][::2]}  # monitoring at half rate
    run = ts.run_from_plant_record(loaded, 50, u, 2, ["floor_1", "floor_2"], ["a1", "a2"], ["u1", "u2"])
    assert run.complete() and run.source == "plant record" and run.monitoring_missing == {"floor_forces": 25}
    assert np.isnan(run.floor_forces[1]).all() and run.floor_forces[2].tolist() == [0.5, -0.5]
    model = load_model("lab-5story-si")
    rows = ts.summary_rows(model, np.zeros(10), np.zeros(3), 0.01, run)
    # by hand: drifts of q = sin(t) [1, 2] e-3 are sin(t) [1, 1] e-3; forces linspace(-3, 5)
    assert rows["hybrid"]["peak_drift"] == pytest.approx(np.max(np.abs(np.sin(rec["t"]))) * 1e-3)
    assert rows["hybrid"]["peak_force"] == 5.0 and rows["hybrid"]["samples"] == 50
    npz, _ = run.save(tmp_path / "out")
    assert np.load(npz)["command_index"].tolist() == list(range(-1, 49))
    (tmp_path / "partial.npz").write_bytes(b"not an npz")
    assert ts.load_plant_record(tmp_path / "partial.npz") is None
    np.savez(tmp_path / "nofield.npz", t=rec["t"])
    assert ts.load_plant_record(tmp_path / "nofield.npz") is None and ts.load_plant_record(tmp_path / "x.npz") is None


def test_missing_data_gives_no_reduction_but_says_how_much():
    rec = _plant_record(40)
    rec["q"][5] = np.nan  # one corrupt row, and 60 of 100 samples never recorded
    run = ts.run_from_plant_record(rec, 100, {}, 2, ["f1", "f2"], ["a1", "a2"], ["u1", "u2"])
    assert not run.complete() and run.missing == {"samples": 60, "non_finite": 1}
    assert run.missing_samples() == 61
    model = load_model("lab-5story-si")
    rows = ts.summary_rows(model, np.zeros(10), np.zeros(3), 0.01, run)
    hyb = rows["hybrid"]
    assert hyb["incomplete"] and hyb["missing_samples"] == 61 and hyb["expected_samples"] == 100
    assert all(np.isnan(hyb[m]) for m in ts.METRICS)
    assert np.isnan(ts.reductions(rows)["hybrid"]["peak_drift"])
    table = ts.format_table(rows, "SI")
    line = next(ln for ln in table.splitlines() if ln.startswith("hybrid"))
    assert "incomplete: 61 of 100 samples missing" in line and "%" not in line
    assert json.loads(ts.dumps(rows))["hybrid"]["peak_drift"] is None


def test_empty_plant_record_is_all_missing():
    empty = {"t": np.zeros(0), "q": np.zeros((0, 5)), "qdot": np.zeros((0, 5)), "accel_abs": np.zeros((0, 5)),
             "a_g": np.zeros(0), "force": np.zeros((0, 5)), "command_index": np.zeros(0, int)}
    run = ts.run_from_plant_record(empty, 7, {}, 5, [], [], [])
    assert run.n == 0 and not run.complete() and run.missing_samples() == 7 and run.q.shape == (0, 5)
    rows = ts.summary_rows(load_model("lab-5story-si"), np.zeros(10), np.zeros(7), 0.01, run)
    assert rows["hybrid"]["incomplete"] and rows["hybrid"]["missing_samples"] == 7
