"""The report's ``predicted`` row (hybrid_testbed.prediction): on a plant record of today's plant
(which simulates exactly the design model) the prediction error is ~0; on a building whose stiffness is 15 % off
(simulated independently with scipy) the drift NRMSE is clearly non-zero and equals one computed in the test."""

from __future__ import annotations

import numpy as np
import pytest
from hybrid_common.model import load_model
from hybrid_testbed.prediction import drift_nrmse, predict
from independent import building_mdk
from scipy.integrate import solve_ivp
from structure_sim.ground_motion import make_ground_motion
from structure_sim.plant_loop import PlantLoop

from hybrid_testbed import testbed_summary as ts

DT = 0.005


def _design_p(model) -> np.ndarray:  # noqa: ANN001
    """Some passive devices inside the box (a quarter of each range)."""
    return np.array([lo + 0.25 * (hi - lo) for lo, hi in zip(model.p_lower, model.p_upper)])


def _recorded(rec: dict[str, np.ndarray], model) -> ts.RecordedRun:  # noqa: ANN001
    n = rec["t"].size
    return ts.run_from_plant_record(rec, n, {}, len(model.control_floors),
                                    [f"floor_{i}" for i in range(1, model.n_floors + 1)],
                                    [a.name for a in model.actuators], model.input_names)


def test_prediction_of_the_plants_own_record_is_exact(tmp_path):
    model = load_model("lab-5story-si")
    p = _design_p(model)
    _gm, ag = make_ground_motion("el_centro", dt=DT, duration=4.0, pga=0.15 * 9.80665)
    loop = PlantLoop(model, DT, ag, p)
    names = loop.actuator_names
    phase = np.arange(len(names))
    while not loop.done:  # story drift feedback plus a sine through the plant's command path (clipped at the limits)
        _t, y, _a = loop.sample()
        drift = np.diff(np.r_[0.0, y[:model.n_floors]])  # the position sensors, floors 1..5
        s = -2.0e5 * drift + 2500.0 * np.sin(2 * np.pi * 1.5 * loop.t + phase)
        assert loop.set_command(names, s, command_index=-1) is None
        loop.advance()
    path = tmp_path / "structure_sim.record.npz"
    loop.record.save(path)
    rec = ts.load_plant_record(path)
    assert rec is not None and rec["t"].size == ag.size
    limit = 2000.0 * np.cos(np.deg2rad(30.0))  # tendon pair at its force limit: some commands were clipped
    assert np.abs(rec["force"]).max() == pytest.approx(limit) and loop.counters.clipped > 0
    run = _recorded(rec, model)
    pred = predict(model, p, run, DT)
    scale = np.abs(ts.story_drifts(run.q)).max()
    assert np.abs(ts.story_drifts(pred.q) - ts.story_drifts(run.q)).max() <= 1e-9 * scale
    assert pred.nrmse.shape == (model.n_floors,) and np.all(pred.nrmse < 1e-9), pred.nrmse
    np.testing.assert_allclose(pred.abs_acc, run.abs_acc, rtol=0, atol=1e-9 * np.abs(run.abs_acc).max())
    rows = ts.summary_rows(model, p, ag, DT, run, pred)
    assert rows["predicted"]["peak_drift"] == pytest.approx(rows["hybrid"]["peak_drift"], rel=1e-9)
    assert rows["predicted"]["peak_force"] == rows["hybrid"]["peak_force"]
    assert "predicted" in ts.format_table(rows, "SI")


def _scipy_run(M: np.ndarray, D: np.ndarray, K: np.ndarray, ag: np.ndarray, floor_forces: np.ndarray) -> np.ndarray:
    """Floor displacements ``(n, N)`` of ``M q'' + D q' + K q = f - M 1 a_g`` from rest, integrated with solve_ivp
    one sample at a time: ``f`` held over each sample, ``a_g`` linear between samples."""
    N = M.shape[0]
    Mi = np.linalg.inv(M)
    x = np.zeros(2 * N)
    out = np.zeros((ag.size, N))
    for k in range(ag.size - 1):
        f, a0, a1 = floor_forces[k], ag[k], ag[k + 1]

        def rhs(t, x, f=f, a0=a0, a1=a1):  # noqa: ANN001, ANN202
            a = a0 + (a1 - a0) * t / DT
            return np.r_[x[N:], Mi @ (f - D @ x[N:] - K @ x[:N]) - a]

        x = solve_ivp(rhs, (0.0, DT), x, rtol=1e-10, atol=1e-13, method="DOP853").y[:, -1]
        out[k + 1] = x[:N]
    return out


def test_perturbed_building_gives_the_independent_nrmse():
    model = load_model("lab-5story-si")
    p = _design_p(model)
    N = model.n_floors
    _gm, ag = make_ground_motion("el_centro", dt=DT, duration=3.0, pga=0.15 * 9.80665)
    n = ag.size
    t = np.arange(n) * DT
    # applied story forces (N): one per actuator story; floor forces by hand (+s on floor i, -s on floor i-1)
    s = 300.0 * np.sin(2 * np.pi * 1.3 * t[:, None] + np.arange(len(model.actuators)))
    f = np.zeros((n, N))
    for a, act in enumerate(model.actuators):
        f[:, act.story - 1] += s[:, a]
        if act.story > 1:
            f[:, act.story - 2] -= s[:, a]
    M, D, K = building_mdk(model, p)
    q_real = _scipy_run(M, D, 1.15 * K, ag, f)  # the "real" building: stiffness 15 % above the model's
    q_model = _scipy_run(M, D, K, ag, f)  # the design model, independently
    # a record of the real building: q from scipy (velocities and accelerations unused by the prediction error)
    rec = {"t": t, "q": q_real, "qdot": np.gradient(q_real, DT, axis=0), "accel_abs": np.zeros((n, N)), "a_g": ag,
           "force": s, "command_index": np.arange(n)}
    pred = predict(model, p, _recorded(rec, model), DT)
    np.testing.assert_allclose(pred.q, q_model, rtol=0, atol=1e-7 * np.abs(q_model).max())
    d_real = np.diff(np.c_[np.zeros(n), q_real], axis=1)
    d_model = np.diff(np.c_[np.zeros(n), q_model], axis=1)
    expected = np.sqrt(np.mean((d_model - d_real) ** 2, axis=0)) / np.sqrt(np.mean(d_real**2, axis=0))
    assert np.all(expected > 0.1), expected  # clearly wrong model: the error is a good part of the response
    np.testing.assert_allclose(pred.nrmse, expected, rtol=1e-5)


def test_nrmse_by_hand():
    meas = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, 3.0], [-1.0, -3.0]])  # drifts [1, 0], [-1, 0], [1, 2], [-1, -2]
    pred = 1.1 * meas  # 10 % too large everywhere
    np.testing.assert_allclose(drift_nrmse(meas, pred), [0.1, 0.1])
    zero = np.zeros((3, 2))
    assert drift_nrmse(zero, zero).tolist() == [0.0, 0.0]
    assert drift_nrmse(zero, zero + [[0.0, 1.0]]).tolist() == [0.0, np.inf]
    with pytest.raises(ValueError, match="do not match"):
        drift_nrmse(zero, np.zeros((3, 3)))
