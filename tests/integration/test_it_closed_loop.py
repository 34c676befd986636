"""El Centro closed loop through ``hybrid-testbed`` (what a user runs): the recorded run equals an offline
simulation of the same sampled closed loop computed here independently with scipy, and the design lowers the
peak drift against the uncontrolled building.

Set-up: lab-5story-si (SI, first mode 1.50 Hz), the active design ``--gamma1 5`` (p = 0, 10 controller states),
El Centro 1940 ELC180 scaled to 0.15 g, the first 5 s of the record at 200 Hz in lock-step sim time (1001
samples).  At 0.15 g the largest story force is ~0.6 kN, below the tendons' 1.73 kN (2 kN at 30 degrees with
1 kN pretension), so saturation is inactive and the offline loop is linear; the test checks that.

Offline reference (no project numerics): M, D, K assembled from the model file; plant state ``x = [q; qdot]``,
``xdot = A x + Bf u + Bg a_g``, discretised over ``h`` with one ``scipy.linalg.expm`` of the augmented matrix
(force zero-order hold, ground first-order hold between samples -- the contract's sampling); the controller
discretised with ``scipy.signal.cont2discrete(..., 'zoh')``; ``u_k = Cd xc_k + Dd y_k`` applied over
``[t_k, t_{k+1})``.  Tolerance: 1e-6 of each signal's peak (round-off is ~1e-12).

Runs for both plants (tests/integration/conftest.py; ``hybrid-testbed`` gets the plant through
``HYBRID_TESTBED_PLANT``): ``structure-sim``, and ``fake-daq`` (lock-step) behind ``testbed-bridge``, whose table
is the bridge's own record (the control PC's): the same samples, its accelerometers read at ``t_k`` with the force
held before ``u_k`` acts.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as ssig
import yaml
from ros_harness import run_node

# may run beside another test (pytest.ini, marker parallel): a lock-step launcher run against the offline loop
pytestmark = pytest.mark.parallel

RATE = 200.0
DURATION = 5.0
PGA_G = 0.15
TOL = 1e-6


def offline_closed_loop(design_file: Path, ag: np.ndarray, h: float) -> dict[str, np.ndarray]:
    doc = yaml.safe_load(design_file.read_text())
    md = doc["model_data"]
    floors = md["floors"]
    N = len(floors)
    m = np.array([f["mass"] for f in floors], float)
    k = np.array([f["story_stiffness"] for f in floors], float)
    c = np.array([f["story_damping"] for f in floors], float)
    p = doc["p"]
    for name, v in p.items():
        story, kind = name.split(".")
        i = int(story.split("_")[1]) - 1
        if kind == "stiffness":
            k[i] += v
        elif kind == "damping":
            c[i] += v
        else:
            m[i] += v

    def chain(s: np.ndarray) -> np.ndarray:  # story i joins floor i and i-1 (story 1 to the ground)
        S = np.diag(s + np.r_[s[1:], 0.0])
        S -= np.diag(s[1:], 1) + np.diag(s[1:], -1)
        return S

    M, D, K = np.diag(m), chain(c), chain(k)
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((N, N)), np.eye(N)], [-Mi @ K, -Mi @ D]])
    Bf = np.vstack([np.zeros((N, N)), Mi])
    Bg = np.r_[np.zeros(N), -np.ones(N)][:, None]   # M qddot + D qdot + K q = f - M 1 a_g
    n, mu = 2 * N, N + 1
    big = np.zeros((n + 2 * mu, n + 2 * mu))
    big[:n, :n] = A * h
    big[:n, n:n + mu] = np.hstack([Bf, Bg]) * h
    big[n:n + mu, n + mu:] = np.eye(mu)
    E = sla.expm(big)
    Phi, G0, G1 = E[:n, :n], E[:n, n:n + mu], E[:n, n + mu:]
    sens = md["sensors"]["signals"]
    C = np.zeros((len(sens), n))
    for r, s in enumerate(sens):
        fl, q = s.split(".")
        C[r, int(fl.split("_")[1]) - 1 + (N if q == "velocity" else 0)] = 1.0
    Kc = doc["controller"]
    Ad, Bd, Cd, Dd, _ = ssig.cont2discrete((np.array(Kc["Ac"]), np.array(Kc["Bc"]), np.array(Kc["Cc"]),
                                            np.array(Kc["Dc"])), h, method="zoh")
    assert Kc["outputs"] == [f"floor_{j}.force" for j in range(1, N + 1)]
    x, xc = np.zeros(n), np.zeros(Ad.shape[0])
    Q, QD, ACC, ACC_BEFORE, U = [], [], [], [], []
    u_prev = np.zeros(N)
    for kk in range(ag.size):
        y = C @ x
        u = Cd @ xc + Dd @ y
        xc = Ad @ xc + Bd @ y
        Q.append(x[:N].copy())
        QD.append(x[N:].copy())
        ACC.append(Mi @ (u - D @ x[N:] - K @ x[:N]))   # qddot + a_g
        ACC_BEFORE.append(Mi @ (u_prev - D @ x[N:] - K @ x[:N]))  # ... with the force held before u_k acts
        U.append(u)
        u_prev = u
        if kk + 1 < ag.size:
            x = Phi @ x + G0[:, :N] @ u + G0[:, N] * ag[kk] + G1[:, N] * (ag[kk + 1] - ag[kk])
    # story forces s with T s = u (story i pushes floor i with +s_i and floor i-1 with -s_i)
    T = np.eye(N) - np.eye(N, k=1)
    S = np.linalg.solve(T, np.array(U).T).T
    # the bare building (no devices, no control) for the drift comparison
    m0 = np.array([f["mass"] for f in floors], float)
    Mi0 = np.diag(1 / m0)
    A0 = np.block([[np.zeros((N, N)), np.eye(N)],
                   [-Mi0 @ chain(np.array([f["story_stiffness"] for f in floors], float)),
                    -Mi0 @ chain(np.array([f["story_damping"] for f in floors], float))]])
    big0 = np.zeros((n + 2, n + 2))
    big0[:n, :n] = A0 * h
    big0[:n, n] = Bg[:, 0] * h
    big0[n, n + 1] = 1.0
    E0 = sla.expm(big0)
    x, Q0 = np.zeros(n), []
    for kk in range(ag.size):
        Q0.append(x[:N].copy())
        if kk + 1 < ag.size:
            x = E0[:n, :n] @ x + E0[:n, n] * ag[kk] + E0[:n, n + 1] * (ag[kk + 1] - ag[kk])
    return {"q": np.array(Q), "qdot": np.array(QD), "abs_acc": np.array(ACC), "abs_acc_before": np.array(ACC_BEFORE),
            "u": np.array(U), "s": S, "q_bare": np.array(Q0)}


def drifts(q: np.ndarray) -> np.ndarray:
    return np.diff(np.hstack([np.zeros((q.shape[0], 1)), q]), axis=1)


@pytest.mark.timeout(240)
def test_el_centro_closed_loop_matches_offline_scipy(tmp_path, ros_env, lab_active_design, plant):
    out = tmp_path / "run"
    r = run_node("hybrid-testbed", ros_env, args=["lab-5story-si", "--design", str(lab_active_design), "--duration",
                                                  str(DURATION), "--sample-rate", str(RATE), "--pga-g", str(PGA_G),
                                                  "--json", "--out", str(out)], timeout=200)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["plant"] == plant  # the launcher ran the plant under test
    n = int(DURATION * RATE) + 1
    run = summary["run"]
    assert run["complete"] and run["recorded_samples"] == n, run
    assert run["lockstep_timeouts"] == 0 and run["commands_malformed"] == 0, run
    assert run["saturated_samples"] == 0, run
    assert all(c == 0 for c in run["exit_codes"].values()), run
    # lifecycle: configured, then armed before the ground motion (--arm auto): the first command is armed
    assert summary["arm"] == "auto" and summary["armed_at_sample"] == 0, summary
    # never disarmed during the record; the bridge ends the run itself once the fake DAQ, done, is silent, with one
    # zero-force frame for the DAQ's sample after its last one (docs/config.md): n
    assert summary["disarmed_at_sample"] == (n if plant == "bridge" else None), summary

    rec = np.load(out / "hybrid_run.npz")
    np.testing.assert_allclose(rec["t"], np.arange(n) / RATE, atol=1e-9)
    ag = rec["ground_accel"]
    assert abs(np.max(np.abs(ag)) - PGA_G * 9.80665) < 1e-9  # the record scaled to 0.15 g within these 5 s
    ref = offline_closed_loop(lab_active_design, ag, 1.0 / RATE)
    # The table comes from the plant interface's own full-rate record: the sim's, whose absolute acceleration over
    # [t_k, t_k+1) has the force applied there, u_k; or behind the bridge the control PC's (the DAQ's frames), whose
    # accelerometer reads at t_k, with the force held before u_k acts.
    acc = "abs_acc_before" if plant == "bridge" else "abs_acc"
    assert run["record_file"].endswith("testbed_bridge.record.npz" if plant == "bridge" else "structure_sim.record.npz")
    for key, ref_key in (("q", "q"), ("qdot", "qdot"), ("abs_acc", acc), ("floor_forces", "u"),
                         ("story_forces", "s")):
        err = np.max(np.abs(rec[key] - ref[ref_key]))
        peak = np.max(np.abs(ref[ref_key]))
        assert peak > 0 and err <= TOL * peak, f"{key}: max error {err:.3g} vs peak {peak:.3g}"
    if plant == "bridge":  # the cross-check: the bridge's record is the fake DAQ's truth, sample by sample
        logs = out / "logs"
        bridge, truth = np.load(logs / "testbed_bridge.record.npz"), np.load(logs / "fake_daq.record.npz")
        names = [str(v) for v in bridge["value_names"]]
        assert np.array_equal(bridge["sample"], np.arange(n)) and np.array_equal(truth["command_index"], np.arange(n))
        for quantity, field in (("position", "q"), ("velocity", "qdot")):
            cols = [names.index(f"response.floor_{i}.{quantity}") for i in range(1, 6)]
            np.testing.assert_array_equal(bridge["values"][:, cols], truth[field])
        np.testing.assert_array_equal(bridge["force"], truth["force"])  # lock-step: answer k applied over [t_k, t_k+1)
    # tendons not saturated (linear loop): every story force below the 1.732 kN limit
    assert np.max(np.abs(ref["s"])) < 2000.0 * np.cos(np.deg2rad(30.0))

    # the design lowers the peak drift against the uncontrolled building (offline here and in the summary)
    peak_hybrid = np.max(np.abs(drifts(rec["q"])))
    peak_bare = np.max(np.abs(drifts(ref["q_bare"])))
    assert peak_hybrid < 0.8 * peak_bare, (peak_hybrid, peak_bare)
    rows = summary["rows"]
    assert rows["hybrid"]["peak_drift"] == pytest.approx(peak_hybrid, rel=1e-9)
    assert rows["uncontrolled"]["peak_drift"] == pytest.approx(peak_bare, rel=1e-6)
    assert rows["hybrid"]["peak_drift"] < rows["uncontrolled"]["peak_drift"]
    assert (out / "hybrid_run.csv").is_file() and (out / "summary.json").is_file()
