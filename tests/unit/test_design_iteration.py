"""The hybrid iteration's guarantees: a bound that never rises (an injected inaccurate solve is
rejected), ``hybrid_gain`` against energies recomputed independently, the note when hybrid gains nothing, and the
SDP size/memory estimate that refuses an oversized model up front."""

import json
import pickle
import subprocess
import sys
import time

import numpy as np
import pytest
import scipy.linalg as sla
import yaml
from hybrid_common.model import load_model, model_from_dict
from hybrid_common.plant import standard_plant
from hybrid_design.buildings import si_building
from hybrid_design.engine import design_active
from hybrid_design.hybrid import design_hybrid
from hybrid_design.sizing import (
    ProblemTooLargeError,
    available_memory_bytes,
    check_fits,
    step_a_size,
    step_a_size_of,
)
from hybrid_design.synthesis import solve_step_a
from independent import shear_building_loop

from hybrid_design import engine


def _true_energy(model, p, K) -> float:
    """``||T2||_2^2`` of ``z2 = weight u`` from the hand-built loop of tests/independent.py and a Lyapunov solve."""
    Acl, Bcl, _, _ = shear_building_loop(model, p, K)
    n = model.n_floors
    Cy = np.zeros((len(model.sensors), 2 * n))
    for r, s in enumerate(model.sensors):
        Cy[r, s.floor - 1 + (n if s.quantity == "velocity" else 0)] = 1.0
    C2 = model.control_weight * np.hstack([K.Dc @ Cy, K.Cc])
    W = sla.solve_continuous_lyapunov(Acl, -Bcl @ Bcl.T)
    return float(np.trace(C2 @ W @ C2.T))


@pytest.mark.timeout(300)
def test_injected_inaccurate_solve_is_rejected_and_the_bound_never_rises(monkeypatch):
    """From the second Step A on, the 'solver' returns a valid but suboptimal design (solved for a tighter
    gamma1): its bound is above what the redesigned controller already certifies, so it must be rejected."""
    lu = load_model("lu-skelton-5story")
    real = engine._step_a_or_explain
    calls = []

    def inaccurate(plant, p, gamma1, solver):  # noqa: ANN001, ANN202
        calls.append(p.copy())
        if len(calls) == 1:
            return real(plant, p, gamma1, solver)
        return solve_step_a(standard_plant(plant, p), 0.6 * gamma1, solver=solver)

    monkeypatch.setattr(engine, "_step_a_or_explain", inaccurate)
    r = design_hybrid(lu, 10.0, accelerate=False, max_iter=5)
    acc = [e for e in r.history if e["accepted"]]
    rej = [e for e in r.history if not e["accepted"]]
    assert len(calls) == 2 and len(rej) == 1
    assert rej[0]["kind"] == "plain" and rej[0]["energy_bound"] > acc[0]["energy_bound"]
    assert "above" in rej[0]["reason"]
    b = [e["energy_bound"] for e in acc]
    assert all(b2 <= b1 for b1, b2 in zip(b, b[1:]))
    # the accepted design is the redesigned controller, whose bound is the QP value of the first iteration
    assert acc[1]["source"] == "step_b"
    assert r.energy_bound == pytest.approx(acc[0]["energy_bound_redesign"], rel=1e-12)
    assert r.extra["stop_reason"] == "solver_accuracy" and not r.converged
    assert any("solver's accuracy" in n for n in r.extra["notes"])
    # the reported design is verified independently: true energy below its bound, ||T1||inf within gamma1
    assert _true_energy(lu, r.p, r.controller) <= r.energy_bound * (1 + 1e-6)
    assert r.verification.hinf_true <= 10.0


@pytest.mark.timeout(300)
def test_hybrid_gain_matches_independent_energies():
    lu = load_model("lu-skelton-5story")
    r = design_hybrid(lu, 10.0, max_iter=3)
    g = r.extra["hybrid_gain"]
    start = design_active(lu, 10.0)  # the active design at the start p (the same deterministic Step A)
    e0 = _true_energy(lu, start.p, start.controller)
    e1 = _true_energy(lu, r.p, r.controller)
    assert g["active_energy_true"] == pytest.approx(e0, rel=1e-6)
    assert g["hybrid_energy_true"] == pytest.approx(e1, rel=1e-6)
    assert g["energy_reduction"] == pytest.approx((e0 - e1) / e0, rel=1e-5)
    assert g["active_energy_bound"] == pytest.approx(start.energy_bound, rel=1e-6)
    assert g["bound_reduction"] == pytest.approx((start.energy_bound - r.energy_bound) / start.energy_bound, rel=1e-6)
    assert g["bound_reduction"] > 0.05 and not g["below_threshold"]


@pytest.mark.timeout(300)
def test_small_gain_is_said_and_stops_early():
    d = load_model("lu-skelton-5story").to_dict()
    for dev in d["devices"]:  # devices 200 times smaller: hybrid can hardly help
        dev["upper"] = dev["upper"] / 200
    m = model_from_dict(d)
    r = design_hybrid(m, 10.0)
    g = r.extra["hybrid_gain"]
    assert g["below_threshold"] and 0 <= g["bound_reduction"] < 0.01
    assert any("hybrid gains little" in n for n in r.extra["notes"])
    assert r.iterations <= 4


def test_size_estimate_formula_against_hand_count():
    sp = standard_plant(engine.build_plant(load_model("lu-skelton-5story")), np.zeros(10))
    s = step_a_size_of(sp)
    # X, Y: 2 * 55, Ah 100, Bh 10x8, Ch 5x10, Dh 5x8, Z 5x5 symmetric (docs/method.md section 4)
    assert s.n_vars == 110 + 100 + 80 + 50 + 40 + 15
    assert s.lmi_dims == (2 * 10 + 1 + 9, 2 * 10 + 5)
    size = step_a_size(80, 40, 60, 1, 80, 40, True)
    with pytest.raises(ProblemTooLargeError, match=r"estimated solver memory .* exceeds the memory limit") as info:
        check_fits(size, 4 * 2**30)
    err = info.value
    assert err.option == "memory_limit" and err.limit == 4 * 2**30 and not err.default_limit and err.size == size
    assert size.memory_bytes > err.limit
    assert str(err).startswith("memory_limit: ") and "{" not in str(err)
    assert err.phrase({"memory_limit": "--memory-limit", "reduced_order": "--reduced-order"}).startswith(
        "--memory-limit: ") and "(--reduced-order: the number of modes kept)" in err.phrase(
        {"reduced_order": "--reduced-order"})
    again = pickle.loads(pickle.dumps(err))  # a sweep point's error comes back from a Dask worker
    assert type(again) is ProblemTooLargeError and str(again) == str(err) and again.size == size


@pytest.mark.timeout(120)
def test_memory_estimate_against_measured_peak_rss():
    """Calibration check: the estimate is within a factor 1.6 of Clarabel's measured peak on a 6-story SDP."""
    # peak resident set of this process image (VmHWM; ru_maxrss would inherit the parent's peak across exec)
    code = ("import numpy as np; from hybrid_common.model import model_from_dict; "
            "from hybrid_common.plant import build_plant, standard_plant; "
            "from hybrid_design.buildings import si_building; from hybrid_design.synthesis import solve_step_a; "
            "hwm = lambda: int([x for x in open('/proc/self/status') if x.startswith('VmHWM')][0].split()[1]); "
            "sp = standard_plant(build_plant(model_from_dict(si_building(6))), np.zeros(12)); "
            "r0 = hwm(); solve_step_a(sp, 100.0); print((hwm() - r0) * 1024)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=110)
    assert out.returncode == 0, out.stderr
    measured = float(out.stdout.split()[-1])
    sp = standard_plant(engine.build_plant(model_from_dict(si_building(6))), np.zeros(12))
    est = step_a_size_of(sp).memory_bytes
    assert measured / 1.6 < est < measured * 1.6


@pytest.mark.timeout(120)
@pytest.mark.parametrize("mode, limit", [("hybrid", None), ("active", "4G")])
def test_cli_refuses_a_40_floor_model_quickly(tmp_path, mode, limit):
    f = tmp_path / "b40.yaml"
    f.write_text(yaml.safe_dump(si_building(40)))
    t0 = time.perf_counter()
    # the full order forced: by default the engine would choose a reduced order for it (test_design_order.py)
    args = ["--model", str(f), "--mode", mode, "--gamma1", "100", "--reduced-order", "full", "--quiet", "--json"]
    r = subprocess.run([sys.executable, "-m", "hybrid_design.cli", *args,
                        *(["--memory-limit", limit] if limit else [])], capture_output=True, text=True, timeout=100)
    assert r.returncode == 2, r.stderr
    assert time.perf_counter() - t0 < 30
    assert "24100 scalar variables" in r.stderr and "LMIs of dimension 241 and 200" in r.stderr
    assert "estimated solver memory" in r.stderr and "GiB" in r.stderr and "exceeds the memory limit" in r.stderr
    # the engine's error in the CLI's terms: its flags, not the option names
    assert "--memory-limit: " in r.stderr and "(--reduced-order: the number of modes kept)" in r.stderr
    assert "memory_limit" not in r.stderr and "reduced_order" not in r.stderr
    err = json.loads(r.stdout)  # the same as data
    assert (err["error"], err["option"]) == ("invalid_input", "--memory-limit") and err["message"] in r.stderr
    assert err["limit"] == (4 * 2**30 if limit else pytest.approx(0.5 * available_memory_bytes(), rel=0.2))
