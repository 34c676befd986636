"""Evaluation on an evaluation model (``hybrid-evaluate --evaluation-model``, issue 16 item 4).

Independent references: an evaluation model without any difference from the design model must give the design
model's numbers (the evaluation plant and its stepwise loop against the design simulator's linear path); one that
only scales the building must give what the design simulator gives on a building scaled here by hand, the criteria
normalised by the uncontrolled run of that same building; the share of the designed reduction kept is recomputed
from the peaks.  A few seconds of El Centro at the lab model's 500 Hz.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml
from hybrid_common.model import load_model
from hybrid_design.engine import design_active
from hybrid_testbed.eval_config import DesignSpec, EvalConfig, zero_controller
from hybrid_testbed.eval_simulation import ground_acceleration, simulate_closed_loop
from hybrid_testbed.evaluation import evaluate, format_table

from hybrid_testbed import evaluate_cli

RATE, DUR = 500.0, 3.0
#: A passive design of the lab model: dampers of 1 kN s/m in every story (no stiffness added).
P_DAMPERS = np.array([0.0] * 5 + [1000.0] * 5)
PEAKS = ("drift_ratio_peak", "acc_peak", "base_shear_peak", "drift_ratio_rms", "force_peak")


@pytest.fixture(scope="module")
def si():
    return load_model("lab-5story-si")


@pytest.fixture(scope="module")
def designs(si):
    a = design_active(si, 146.0)
    return [DesignSpec("active", a.p, a.controller), DesignSpec("passive", P_DAMPERS, zero_controller(si))]


def _file(tmp_path, data: dict) -> str:
    path = tmp_path / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _cases(ev, plant: str) -> dict[str, dict]:
    return {c["design"]: c for c in ev.cases if c["plant"] == plant and c["draw"] == 0 and c["perturbation"] == 0}


def test_an_ideal_evaluation_model_reproduces_the_design_model(tmp_path, si, designs) -> None:
    cfg = EvalConfig(records=("el_centro",), scales=(1.0,), sample_rate=RATE, duration=DUR,
                     evaluation_model=_file(tmp_path, {"name": "ideal", "design_model": si.name}))
    ev = evaluate(si, designs, cfg, scheduler="serial")
    des, evc = _cases(ev, "design"), _cases(ev, "evaluation")
    assert set(evc) == {"uncontrolled", "active", "passive"} and des["active"]["path"] == "linear"
    for name in evc:
        for key in PEAKS:  # stepwise evaluation plant vs the design simulator's closed-loop recursion
            assert evc[name][key] == pytest.approx(des[name][key], rel=1e-9, abs=1e-12), (name, key)
    rows = {r["design"]: r for r in ev.evaluation_table}
    assert rows["active"]["drift_reduction_kept"] == pytest.approx(1.0, rel=1e-9)
    assert rows["active"]["J1"] == pytest.approx(rows["active"]["J1_design"], rel=1e-9) and rows["active"]["stable"]
    assert ev.evaluation["name"] == "ideal" and ev.evaluation["building"]["factors"]["stiffness"] == [1.0] * 5
    assert "on evaluation model ideal" in format_table(ev)


def test_a_scaled_building_against_the_design_simulator_on_that_building(tmp_path, si, designs) -> None:
    k, c, m = [0.9, 0.92, 0.88, 0.95, 0.93], 2.0, 1.03
    cfg = EvalConfig(records=("el_centro",), scales=(1.0,), sample_rate=RATE, duration=DUR,
                     evaluation_model=_file(tmp_path, {"name": "scaled", "building": {
                         "factors": {"stiffness": k, "damping": c, "mass": m}}}))
    ev = evaluate(si, designs, cfg, scheduler="serial")
    evc, des = _cases(ev, "evaluation"), _cases(ev, "design")
    scaled = dataclasses.replace(si, masses=tuple(v * m for v in si.masses),
                                 story_stiffness=tuple(v * f for v, f in zip(si.story_stiffness, k)),
                                 story_damping=tuple(v * c for v in si.story_damping))
    dt = 1.0 / RATE
    ag = ground_acceleration("el_centro", 1.0, dt, 1.0, DUR)
    h = 3.0  # SI story height (hybrid_testbed.eval_criteria.story_heights)
    peak = {}
    for d in [DesignSpec("uncontrolled", np.zeros(len(si.devices)), zero_controller(si)), *designs]:
        r = simulate_closed_loop(scaled, d.p, d.controller, ag, dt)
        drift = np.diff(np.hstack([np.zeros((r.q.shape[0], 1)), r.q]), axis=1)
        peak[d.name] = np.abs(drift).max() / h
        assert evc[d.name]["drift_ratio_peak"] == pytest.approx(peak[d.name], rel=1e-9)
        assert evc[d.name]["acc_peak"] == pytest.approx(np.abs(r.abs_acc).max(), rel=1e-9)
    for name in ("active", "passive"):
        j1 = peak[name] / peak["uncontrolled"]  # normalised by the uncontrolled *scaled* building
        assert evc[name]["J1"] == pytest.approx(j1, rel=1e-9)
        kept = (1.0 - j1) / (1.0 - des[name]["J1"])
        row = next(r for r in ev.evaluation_table if r["design"] == name)
        assert row["drift_reduction_kept"] == pytest.approx(kept, rel=1e-9)
    assert ev.evaluation["building"]["story_stiffness"] == pytest.approx(list(scaled.story_stiffness))


def test_cli_evaluation_model_with_random_draws(tmp_path, si, designs) -> None:
    from hybrid_common.design_io import save_design
    from hybrid_design.report import summary_dict

    a = design_active(si, 146.0)
    path = tmp_path / "d.yaml"
    save_design(path, summary_dict(a), si)
    table = _file(tmp_path, {"name": "drawn", "design_model": si.name, "delay": 1.0e-3,
                             "actuators": {"tau": 2.0e-3},
                             "building": {"random": {"cov": {"stiffness": 0.1}, "seed": 3}}})
    out = tmp_path / "out"
    rc = evaluate_cli.main(["--design", str(path), "--records", "el_centro", "--scales", "1", "--duration", "2",
                            "--sample-rate", "500", "--scheduler", "serial", "--quiet", "--no-active", "--no-plots",
                            "--evaluation-model", table, "--evaluation-draws", "2", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "evaluation.json").read_text())
    rows = {r["design"]: r for r in data["evaluation_table"]}
    assert set(rows) == {"hybrid", "passive"} and (out / "evaluation_table.csv").is_file()
    draws = [c for c in data["cases"] if c["plant"] == "evaluation"]
    assert sorted({c["draw"] for c in draws}) == [0, 1, 2]
    # the draws are different buildings (seeds 4, 5 after the file's 3): different uncontrolled peaks
    unc = {c["draw"]: c["drift_ratio_peak"] for c in draws if c["design"] == "uncontrolled"}
    assert len(set(unc.values())) == 3
    hyb = [c for c in draws if c["design"] == "hybrid" and c["draw"] > 0]
    assert rows["hybrid"]["drift_reduction_kept_draws"] == pytest.approx(min(c["drift_reduction_kept"] for c in hyb))
    assert rows["hybrid"]["unstable_draws"] == 0 and data["evaluation"]["draws"] == 2


@pytest.mark.parametrize("extra, field", [
    (["--evaluation-model", "no-such-table"], "evaluation_model"),
    (["--evaluation-draws", "2"], "evaluation_draws"),
    (["--evaluation-model", "lab-5story-si-table", "--evaluation-draws", "2"], "evaluation_draws"),
])
def test_cli_bad_evaluation_model_names_the_field(extra, field, capsys) -> None:
    rc = evaluate_cli.main(["--gamma1", "10", "--quiet", "--scheduler", "serial", *extra])
    err = capsys.readouterr().err
    assert rc == 2 and field in err, err
