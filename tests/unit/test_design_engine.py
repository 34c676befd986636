"""Hybrid, passive and active designs of the paper's building, checked against the paper and independent
computations; command-line summary and error handling."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from hybrid_common.model import load_model
from hybrid_common.plant import build_plant
from hybrid_design.hybrid import design_hybrid
from hybrid_design.passive import design_passive, gamma1_passive_min, passive_hinf
from independent import peak_gain, shear_building_loop

D_MAX = 0.12726


@pytest.fixture(scope="module")
def lu():
    return load_model("lu-skelton-5story")


@pytest.mark.timeout(300)
def test_hybrid_gamma10_beats_paper(lu):
    r = design_hybrid(lu, 10.0)
    p = lu.p_to_dict(r.p)
    v = r.verification
    assert v.energy_true <= 0.3729  # the paper's hybrid energy
    assert v.hinf_true <= 10.0
    assert all(p[f"story_{i}.damping"] == 0.0 for i in (2, 3, 4, 5))
    assert p["story_1.stiffness"] < 1e-6
    assert abs(p["story_1.damping"] - D_MAX) < 1e-6
    assert r.converged
    # the history's bound never increases by more than solver round-off
    b = [e["energy_bound"] for e in r.history if e["accepted"]]
    assert all(b2 <= b1 for b1, b2 in zip(b, b[1:]))


@pytest.mark.timeout(300)
def test_hybrid_gamma1000_is_practically_passive(lu):
    r = design_hybrid(lu, 1000.0)
    assert r.verification.energy_true < 2e-4
    assert r.verification.hinf_true <= 1000.0


@pytest.mark.timeout(300)
@pytest.mark.regression_pin
def test_passive_threshold_is_a_local_minimum_checked_by_sweep(lu):
    g, p = gamma1_passive_min(lu, starts=3)
    pl = build_plant(lu)
    swept = peak_gain(*shear_building_loop(lu, p))  # independent model and frequency sweep
    assert abs(swept - g) <= 1e-3 * g
    # the paper's gamma1 = 1000 passive design has ||T1||inf ~ 497 (docs/method.md section 10): ours must beat it
    p_paper = lu.p_from_dict({"story_5.stiffness": 0.0054, "story_4.stiffness": 0.0078, "story_3.stiffness": 0.0096,
                              "story_2.stiffness": 0.0101, "story_1.stiffness": 0.0088, "story_1.damping": 0.12726})
    # regression pin: 497 is this tool's own earlier figure for the paper's p (docs/method.md section 10)
    assert abs(peak_gain(*shear_building_loop(lu, p_paper)) - 497) < 5
    assert g < 497
    # no corner of the box does better (1024 corners)
    lo, hi = lu.p_lower, lu.p_upper
    for bits in range(2 ** len(lo)):
        corner = np.where([(bits >> i) & 1 for i in range(len(lo))], hi, lo)
        assert passive_hinf(pl, corner) >= g * (1 - 1e-6)
    # no random perturbation inside the box does better
    rng = np.random.default_rng(0)
    for _ in range(30):
        q = np.clip(p + rng.normal(scale=0.02, size=p.size) * (hi - lo), lo, hi)
        assert passive_hinf(pl, q) >= g * (1 - 1e-6)


@pytest.mark.timeout(300)
def test_passive_mode_says_when_control_is_required(lu):
    g, _ = gamma1_passive_min(lu, starts=3)
    low = design_passive(lu, 0.5 * g, starts=3)
    assert low.extra["control_required"] is True
    high = design_passive(lu, 2.0 * g, starts=3)
    assert high.extra["control_required"] is False
    assert high.verification.hinf_true <= 2.0 * g
    # the design for the looser spec uses less device capacity than the minimiser of ||T1||inf
    lo, hi = lu.p_lower, lu.p_upper
    p_min = lu.p_from_dict(high.extra["p_at_gamma1_passive_min"])
    assert np.sum((high.p - lo) / (hi - lo)) < np.sum((p_min - lo) / (hi - lo))
    # independent check of the constraint: hand-built model, frequency sweep
    assert peak_gain(*shear_building_loop(lu, high.p)) <= 2.0 * g * (1 + 1e-6)
    assert not high.controller.Dc.any() and high.controller.Ac.size == 0


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "hybrid_design.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.timeout(300)
def test_cli_active_json_summary_and_files(tmp_path):
    out = tmp_path / "d.yaml"
    r = _cli("--model", "lu-skelton-5story", "--gamma1", "10", "--mode", "active", "--out", str(out), "--json",
             "--quiet")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in ("model", "mode", "gamma1", "p", "energy_bound", "energy_true", "hinf_true", "iterations",
                "converged", "wall_s", "controller"):
        assert key in s
    assert abs(s["energy_bound"] - 0.7263) < 0.0073  # the paper's Figure 4 starts at bound 0.852: 0.852^2
    K = s["controller"]
    assert np.array(K["Ac"]).shape == (10, 10) and np.array(K["Dc"]).shape == (5, 8)
    assert K["inputs"][0] == "floor_1.position" and K["outputs"][-1] == "floor_5.force"
    assert out.exists() and (tmp_path / "d.params.yaml").exists()
    assert (tmp_path / "d_convergence.png").exists() and (tmp_path / "d_freqresp.png").exists()
    params = yaml.safe_load((tmp_path / "d.params.yaml").read_text())
    ctrl = params["active_controller"]["ros__parameters"]
    assert ctrl["Ac_shape"] == [10, 10] and len(ctrl["Ac"]) == 100
    m = s["margins"]  # at the rate the testbed runs the model (its model file's sample_rate)
    assert m["sample_rate"] == load_model("lu-skelton-5story").sample_rate == 25.0 and m["discretisation"] == "zoh"
    for key in ("delay_s", "delay_s_perf", "actuator_bandwidth_hz", "actuator_bandwidth_hz_perf",
                "stiffness_factor", "damping_factor"):
        assert key in m
    assert m["stable_nominal"] and m["delay_s"] >= m["delay_s_perf"] > 0
    assert yaml.safe_load(out.read_text())["margins"] == m


def test_cli_bad_input_exit_2_names_field(tmp_path):
    r = _cli("--gamma1", "-3", "--quiet")
    assert r.returncode == 2 and "--gamma1" in r.stderr
    bad = load_model("lu-skelton-5story").to_dict()
    bad["floors"][1]["mass"] = 0.0
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(bad))
    r = _cli("--model", str(f), "--quiet")
    assert r.returncode == 2 and "floors[2].mass" in r.stderr
    r = _cli("--mode", "active", "--p", "story_1.damping=5", "--quiet")
    assert r.returncode == 2 and "story_1.damping" in r.stderr
    r = _cli("--mode", "active", "--solver", "NOPE", "--quiet")
    assert r.returncode == 2 and "CLARABEL" in r.stderr
    r = _cli("--mode", "active", "--sample-rate", "0", "--quiet")
    assert r.returncode == 2 and "--sample-rate" in r.stderr


@pytest.mark.timeout(300)
def test_cli_active_with_scs_agrees_with_clarabel():
    r = _cli("--mode", "active", "--gamma1", "10", "--solver", "SCS", "--json", "--quiet", "--no-plots")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert abs(s["energy_bound"] - 0.7263) / 0.7263 < 0.01 and s["hinf_true"] <= 10.0


@pytest.mark.timeout(400)
def test_cli_sweep_trade_off_curve(tmp_path):
    """Looser gamma1 never needs more control energy; every point meets its own gamma1."""
    out = tmp_path / "sweep.yaml"
    r = _cli("--mode", "sweep", "--gammas", "10", "40", "1000", "--workers", "2", "--out", str(out), "--json",
             "--quiet")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    pts = s["points"]
    assert [p["gamma1"] for p in pts] == [10.0, 40.0, 1000.0]
    assert all(p["hinf_true"] <= p["gamma1"] for p in pts)
    e = [p["energy_true"] for p in pts]
    assert e[0] > e[1] > e[2] and e[2] < 2e-4
    assert s["gamma1_passive_min"] < 497  # beats the paper's passive design (docs/method.md section 10)
    assert (tmp_path / "sweep_tradeoff.png").exists()


@pytest.mark.timeout(300)
def test_cli_unreachable_gamma1_reports_smallest_value():
    # the acceleration feed-through F2 B1 (ones on 5 floors) alone has gain sqrt(5) ~ 2.236
    r = _cli("--gamma1", "2.0", "--mode", "active", "--quiet", "--json")
    assert r.returncode == 3
    err = json.loads(r.stdout)
    assert err["error"] == "infeasible" and "smallest reachable value is" in err["message"]
    assert err["message"] in r.stderr
    assert err["gamma1_min"] >= np.sqrt(5) - 1e-3 and f"{err['gamma1_min']:.6g}" in err["message"]


@pytest.mark.timeout(300)
def test_plain_iteration_obeys_the_papers_ordering(lu):
    """Theorem of docs/method.md section 6 for the plain iteration: gamma_a^{k+1} <= gamma_h^k <= gamma_a^k."""
    r = design_hybrid(lu, 10.0, accelerate=False, max_iter=3)
    h = [e for e in r.history if e["accepted"]]
    assert len(h) >= 3 and all(e["step_scale"] == 1.0 for e in h)
    for e, nxt in zip(h, h[1:]):
        assert e["energy_bound_redesign"] <= e["energy_bound"] * (1 + 1e-7)
        assert nxt["energy_bound"] <= e["energy_bound_redesign"] * (1 + 1e-5)
    # docs/method.md: the plain steps are small -- k2 after three steps is far from its final 0.5
    assert 0 < r.p[lu.device_names.index("story_2.stiffness")] < 0.1


@pytest.mark.timeout(300)
def test_hybrid_in_case_a6_keeps_p0_and_says_why():
    from hybrid_common.model import model_from_dict

    d = load_model("lu-skelton-5story").to_dict()
    d["sensors"]["noise"] = 0.01
    m = model_from_dict(d)
    r = design_hybrid(m, 10.0)
    assert np.all(r.p == 0.0) and r.verification.hinf_true <= 10.0
    assert r.extra["notes"] and "active design" in r.extra["notes"][0]
