"""Tests of the ROS-free active-controller core against independent computations: discretisation, controller
validation, bumpless switching and malformed samples; then its safety: plausibility limits, fault recovery,
saturation fed back through the conditioning gain, latency accounting.

Independent references: ``scipy.linalg.expm`` of the augmented matrix (ZOH), the bilinear formulas written
out (Tustin), python-control's ``c2d`` / ``forced_response`` / ``feedback`` (discrete responses and sampled
closed loops), ``scipy.signal.dlsim`` (the new controller's own behaviour after a switch), the design discretised
with ``scipy.signal.cont2discrete`` and stepped by hand, the saturation of the lu-skelton/lab actuators written out
(tendon pair at 30 deg, pretension 1 kN, limit 2 kN), peak gains from python-control's frequency response of the
standard plant, the back-calculation gain from ``scipy.linalg.solve_discrete_are``.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as ssig
from active_controller.core import EVENT_REPEAT, RUNNING, SAFE_HOLD, ControlCore
from active_controller.discrete_controller import DiscreteController
from active_controller.plausibility import derive_limits, story_force_capacity
from active_controller.validation import PlantContext, validate_controller
from hybrid_common.actuation import ActuatorMap
from hybrid_common.constants import G_STD
from hybrid_common.controller_params import controller_from_flat, controller_to_flat
from hybrid_common.discretisation import discretise
from hybrid_common.model import load_model
from hybrid_common.plant import Controller
from hybrid_design.synthesis import solve_step_a

from active_controller import core

T_SAMPLE = 0.01  # 100 samples per normalised time unit: closed-loop poles up to ~29 rad/s


@pytest.fixture(scope="module")
def plant() -> PlantContext:
    return PlantContext(load_model("lu-skelton-5story"), np.zeros(10))


@pytest.fixture(scope="module")
def K10(plant: PlantContext) -> Controller:
    return solve_step_a(plant.sp, 10.0).controller


@pytest.fixture(scope="module")
def K20(plant: PlantContext) -> Controller:
    return solve_step_a(plant.sp, 20.0).controller


def _random_controller(rng: np.random.Generator, nc: int = 3, ny: int = 2, nu: int = 2) -> Controller:
    A = rng.standard_normal((nc, nc)) - 2.0 * np.eye(nc)
    return Controller(A, rng.standard_normal((nc, ny)), rng.standard_normal((nu, nc)), rng.standard_normal((nu, ny)))


# ---------------------------------------------------------------------------------------------
# Discretisation
# ---------------------------------------------------------------------------------------------


def test_zoh_matches_augmented_matrix_exponential(K10: Controller) -> None:
    for K in (K10, _random_controller(np.random.default_rng(1))):
        T = 0.05
        nc, ny = K.Bc.shape
        M = np.zeros((nc + ny, nc + ny))
        M[:nc, :nc], M[:nc, nc:] = K.Ac, K.Bc
        E = sla.expm(M * T)
        d = discretise(K, T, "zoh")
        np.testing.assert_allclose(d.Ad, E[:nc, :nc], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(d.Bd, E[:nc, nc:], rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(d.Cd, K.Cc)
        np.testing.assert_array_equal(d.Dd, K.Dc)
        assert d.T == T and d.method == "zoh"
        # scipy's own implementation (the project computes it with scipy.linalg, not scipy.signal).
        for ours, theirs in zip((d.Ad, d.Bd, d.Cd, d.Dd), ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), T, "zoh")):
            np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-14)


def test_tustin_matches_bilinear_formula(K10: Controller) -> None:
    for K in (K10, _random_controller(np.random.default_rng(2))):
        T = 0.05
        nc = K.Ac.shape[0]
        I = np.eye(nc)
        inv = np.linalg.inv(I - K.Ac * T / 2)
        d = discretise(K, T, "tustin")
        np.testing.assert_allclose(d.Ad, inv @ (I + K.Ac * T / 2), rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(d.Bd, inv @ K.Bc * T, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(d.Cd, K.Cc @ inv, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(d.Dd, K.Dc + K.Cc @ inv @ K.Bc * T / 2, rtol=1e-9, atol=1e-11)
        for ours, theirs in zip((d.Ad, d.Bd, d.Cd, d.Dd),
                                ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), T, "bilinear")):
            np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-14)
        # The same transfer function: K(s) at s = (2/T)(z-1)/(z+1) for a point z on the unit circle.
        z = np.exp(1j * 0.3)
        s = 2 / T * (z - 1) / (z + 1)
        Kc = K.Cc @ np.linalg.solve(s * I - K.Ac, K.Bc) + K.Dc
        Kz = d.Cd @ np.linalg.solve(z * I - d.Ad, d.Bd) + d.Dd
        np.testing.assert_allclose(Kz, Kc, rtol=1e-8, atol=1e-10)


def test_discretise_static_gain_and_bad_arguments() -> None:
    K = Controller.zero(2, 3)
    K = Controller(K.Ac, K.Bc, K.Cc, np.arange(6.0).reshape(2, 3))
    for method in ("zoh", "tustin"):
        d = discretise(K, 0.1, method)
        assert d.n_states == 0 and d.Ad.shape == (0, 0) and d.Bd.shape == (0, 3) and d.Cd.shape == (2, 0)
        np.testing.assert_array_equal(d.Dd, K.Dc)
    with pytest.raises(ValueError, match="discretisation"):
        discretise(K, 0.1, "euler")
    with pytest.raises(ValueError, match="sample period"):
        discretise(K, 0.0, "zoh")


@pytest.mark.parametrize("method", ["zoh", "tustin"])
def test_discrete_controller_step_response_matches_python_control(K10: Controller, method: str) -> None:
    T = T_SAMPLE
    ny = K10.Bc.shape[1]
    sysd = control.c2d(control.ss(K10.Ac, K10.Bc, K10.Cc, K10.Dc), T, method=method)
    n = 400
    U = np.zeros((ny, n))
    U[0, :] = 1.0  # unit step on floor_1.position
    U[6, 100:] = -0.5  # later step on floor_3.velocity
    ref = control.forced_response(sysd, T=np.arange(n) * T, U=U).outputs
    dc = DiscreteController(discretise(K10, T, method))
    got = np.column_stack([dc.update(U[:, k]) for k in range(n)])
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
    dc.reset()
    assert np.all(dc.xc == 0)
    np.testing.assert_allclose(dc.update(U[:, 0]), ref[:, 0], rtol=1e-10, atol=1e-14)


# ---------------------------------------------------------------------------------------------
# Closed loops and validation
# ---------------------------------------------------------------------------------------------


def _independent_sampled_poles(plant: PlantContext, K: Controller, T: float, method: str) -> np.ndarray:
    sp = plant.sp
    Pd = control.c2d(control.ss(sp.A, sp.Bu, sp.Cy, sp.Dyu), T, method="zoh")
    Kd = control.c2d(control.ss(K.Ac, K.Bc, K.Cc, K.Dc), T, method=method)
    return control.poles(control.feedback(Pd, Kd, sign=+1))  # u = K y: positive feedback


def test_lu_skelton_design_continuous_and_sampled_closed_loop_stable(plant: PlantContext, K10: Controller) -> None:
    sp = plant.sp
    cl_c = control.feedback(control.ss(sp.A, sp.Bu, sp.Cy, sp.Dyu), control.ss(K10.Ac, K10.Bc, K10.Cc, K10.Dc),
                            sign=+1)
    assert np.max(control.poles(cl_c).real) < 0
    for method in ("zoh", "tustin"):
        poles = _independent_sampled_poles(plant, K10, T_SAMPLE, method)
        assert np.max(np.abs(poles)) < 1.0
        v = validate_controller(K10, plant, T_SAMPLE, method)
        assert v.ok, v.reason
        assert v.info["sampled_cl_spectral_radius"] == pytest.approx(np.max(np.abs(poles)), abs=1e-9)
        assert v.info["continuous_cl_max_real"] == pytest.approx(np.max(control.poles(cl_c).real), abs=1e-9)
        assert v.info["controller_stable"] is True  # information only


def test_too_slow_sampling_rejected(plant: PlantContext, K10: Controller) -> None:
    T = 5.0
    assert np.max(np.abs(_independent_sampled_poles(plant, K10, T, "zoh"))) > 1.0
    v = validate_controller(K10, plant, T, "zoh")
    assert not v.ok and "sampled closed loop" in v.reason and "unstable" in v.reason


def test_rejects_nan_shapes_names_and_destabilising_gain(plant: PlantContext, K10: Controller) -> None:
    Ac = K10.Ac.copy()
    Ac[2, 3] = np.nan
    v = validate_controller(Controller(Ac, K10.Bc, K10.Cc, K10.Dc), plant, T_SAMPLE)
    assert not v.ok and "Ac" in v.reason and "NaN" in v.reason
    v = validate_controller(Controller(K10.Ac, K10.Bc, K10.Cc, np.full_like(K10.Dc, np.inf)), plant, T_SAMPLE)
    assert not v.ok and "Dc" in v.reason
    v = validate_controller(Controller(K10.Ac, np.hstack([K10.Bc, K10.Bc[:, :1]]), K10.Cc,
                                       np.hstack([K10.Dc, K10.Dc[:, :1]])), plant, T_SAMPLE)
    assert not v.ok and "shape" in v.reason
    v = validate_controller(Controller(K10.Ac, K10.Bc, K10.Cc[:4], K10.Dc), plant, T_SAMPLE)
    assert not v.ok and "shape" in v.reason
    v = validate_controller(K10, plant, T_SAMPLE, inputs=list(reversed(plant.model.sensor_names)))
    assert not v.ok and "inputs" in v.reason
    # Huge positive displacement feedback = a large negative stiffness: the structure becomes unstable.
    D = np.zeros((5, 8))
    D[:, :5] = 1e3 * np.eye(5)
    bad = Controller(np.zeros((0, 0)), np.zeros((0, 8)), np.zeros((5, 0)), D)
    assert np.max(np.linalg.eigvals(plant.sp.A + plant.sp.Bu @ D @ plant.sp.Cy).real) > 0  # independent
    v = validate_controller(bad, plant, T_SAMPLE)
    assert not v.ok and "continuous closed loop" in v.reason and "unstable" in v.reason
    v = validate_controller(K10, plant, T_SAMPLE, "euler")
    assert not v.ok and "discretisation" in v.reason


def test_flat_round_trip_and_errors(K10: Controller) -> None:
    flat, shapes = controller_to_flat(K10)
    K = controller_from_flat(flat, shapes)
    for k in ("Ac", "Bc", "Cc", "Dc"):
        np.testing.assert_array_equal(getattr(K, k), getattr(K10, k))
    shapes_bad = dict(shapes, Bc=[10, 7])
    with pytest.raises(ValueError, match="Bc"):
        controller_from_flat(flat, shapes_bad)
    with pytest.raises(ValueError, match="Ac_shape"):
        controller_from_flat(flat, dict(shapes, Ac=[10]))


# ---------------------------------------------------------------------------------------------
# Bumpless switching
# ---------------------------------------------------------------------------------------------


def _signal(n: int, T: float) -> np.ndarray:
    t = np.arange(n) * T
    freqs = np.linspace(0.2, 1.2, 8)
    return np.array([0.3 * np.sin(w * t + i) + 0.1 * np.cos(2.1 * w * t) for i, w in enumerate(freqs)])


@pytest.mark.parametrize("method", ["zoh", "tustin"])
def test_bumpless_switch_then_converges_to_new_controller(plant: PlantContext, K10: Controller, K20: Controller,
                                                          method: str) -> None:
    T, n_before, n_after = T_SAMPLE, 300, 6000
    Y = _signal(n_before + n_after, T)
    names = plant.model.sensor_names
    c = ControlCore(plant, K10, T, method, stale_timeout=1.0, design_id="g10")
    us = [c.on_sample(names, Y[:, k], k * T, k * T).u for k in range(n_before)]
    v = c.propose(K20, design_id="g20")
    assert v.ok, v.reason
    after = []
    for k in range(n_before, n_before + n_after):
        r = c.on_sample(names, Y[:, k], k * T, k * T)
        assert r.ok
        after.append(r.u)
        if k == n_before:
            assert any("switched" in e for e in r.events)
    after = np.array(after).T
    scale = np.abs(np.array(us)).max()
    # No bump: the first command with the new controller equals the last one with the old.
    np.testing.assert_allclose(after[:, 0], us[-1], rtol=0, atol=1e-9 * scale)
    assert c.design_id == "g20"
    # Own behaviour of the new controller: it had run on the whole y history (scipy.signal.dlsim).
    Kd = ssig.cont2discrete((K20.Ac, K20.Bc, K20.Cc, K20.Dc), T, method="zoh" if method == "zoh" else "bilinear")
    _, own, _ = ssig.dlsim((Kd[0], Kd[1], Kd[2], Kd[3], T), Y.T)
    own = own.T[:, n_before:]
    err = np.abs(after - own).max(axis=0)
    assert err[0] > 10 * err[-1]  # there was a difference at the switch, and it decays
    assert err[-1] < 1e-3 * scale


def test_bumpless_static_gain_blends(plant: PlantContext) -> None:
    D = np.zeros((5, 8))
    D[:, 5:] = -0.05 * np.array([[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1]])  # velocity feedback
    K = Controller(np.zeros((0, 0)), np.zeros((0, 8)), np.zeros((5, 0)), D)
    dc = DiscreteController(discretise(K, T_SAMPLE, "zoh"))
    y = np.linspace(-1, 1, 8)
    u_last = np.array([0.1, -0.2, 0.3, 0.0, 0.05])
    res = dc.initialise_bumpless(y, u_last, blend_steps=10)
    assert res > 0
    np.testing.assert_allclose(dc.update(y), u_last, atol=1e-14)
    for _ in range(10):
        u = dc.update(y)
    np.testing.assert_allclose(u, D @ y, atol=1e-14)


# ---------------------------------------------------------------------------------------------
# Supervisor
# ---------------------------------------------------------------------------------------------


@pytest.fixture()
def running_core(plant: PlantContext, K10: Controller) -> ControlCore:
    c = ControlCore(plant, K10, T_SAMPLE, "zoh", stale_timeout=0.05, design_id="g10")
    names = plant.model.sensor_names
    for k in range(20):
        assert c.on_sample(names, 0.01 * np.ones(8) * np.sin(k), k * T_SAMPLE, k * T_SAMPLE).ok
    return c


@pytest.mark.parametrize("case, reason", [
    ("nan", "non_finite"), ("inf", "non_finite"), ("short_values", "wrong_length"), ("unknown", "unknown_name"),
    ("missing", "missing_name"), ("duplicate", "duplicate_name"), ("backwards", "stamp_backwards"),
])
def test_malformed_sample_zero_force_counted_state_untouched(running_core: ControlCore, case: str,
                                                             reason: str) -> None:
    c = running_core
    names = list(c.plant.model.sensor_names)
    values = [0.01] * 8
    stamp = 20 * T_SAMPLE
    if case == "nan":
        values[3] = float("nan")
    elif case == "inf":
        values[0] = float("-inf")
    elif case == "short_values":
        values = values[:7]
    elif case == "unknown":
        names[2] = "floor_9.position"
    elif case == "missing":
        names, values = names[:7], values[:7]
    elif case == "duplicate":
        names[1] = names[0]
    elif case == "backwards":
        stamp = 5 * T_SAMPLE
    xc = c.controller.xc.copy()
    before = dict(c.counts)
    r = c.on_sample(names, values, stamp, stamp)
    assert not r.ok and r.reason.startswith(reason)
    np.testing.assert_array_equal(r.u, np.zeros(5))
    np.testing.assert_array_equal(c.controller.xc, xc)
    assert c.counts[reason] == before[reason] + 1
    assert sum(c.counts[k] for k in core.FAULT_REASONS) == sum(before[k] for k in core.FAULT_REASONS) + 1
    assert c.state == RUNNING
    # A good sample afterwards is processed normally from the untouched state.
    good = c.on_sample(c.plant.model.sensor_names, [0.01] * 8, 20 * T_SAMPLE, 20 * T_SAMPLE)
    sysd = c.controller.system
    np.testing.assert_allclose(good.u, sysd.Cd @ xc + sysd.Dd @ np.full(8, 0.01), rtol=1e-12, atol=1e-15)


def test_permuted_names_are_reordered(plant: PlantContext, K10: Controller) -> None:
    names = plant.model.sensor_names
    y = np.linspace(0.1, 0.8, 8)
    a = ControlCore(plant, K10, T_SAMPLE)
    b = ControlCore(plant, K10, T_SAMPLE)
    perm = [3, 0, 7, 1, 6, 2, 5, 4]
    ua = a.on_sample(names, y, 0.0, 0.0).u
    ub = b.on_sample([names[i] for i in perm], y[perm], 0.0, 0.0).u
    np.testing.assert_allclose(ub, ua, rtol=1e-14)
    np.testing.assert_allclose(ua, K10.Dc @ y, rtol=1e-12)  # zero initial state: u = Dd y = Dc y (ZOH)


def test_stale_then_resume_resets_state(running_core: ControlCore) -> None:
    c = running_core
    names = c.plant.model.sensor_names
    t_last = 19 * T_SAMPLE
    assert not c.check_stale(t_last + 0.04)
    assert c.check_stale(t_last + 0.06)
    assert c.state == SAFE_HOLD and "stale" in c.hold_reason and c.counts["stale"] == 1
    np.testing.assert_array_equal(c.zero_command().u, np.zeros(5))
    assert c.check_stale(t_last + 1.0) and c.counts["stale"] == 1  # one stale episode
    assert np.any(c.controller.xc != 0)
    y = np.full(8, 0.02)
    r = c.on_sample(names, y, 0.5, 0.5)
    assert r.ok and c.state == RUNNING
    assert any("reset" in e for e in r.events) and c.counts["state_reset"] == 1  # counted, as the status shows
    np.testing.assert_allclose(r.u, c.controller.system.Dd @ y, rtol=1e-12)  # fresh (zero) state
    # A gap noticed only by the next sample (timer did not run) also resets.
    c.on_sample(names, y, 0.51, 0.51)
    r = c.on_sample(names, y, 0.9, 0.9)
    assert any("reset" in e for e in r.events) and c.counts["stale"] == 2 and c.counts["state_reset"] == 2


def test_first_sample_leaves_safe_hold_and_repeated_stamp(plant: PlantContext, K10: Controller) -> None:
    c = ControlCore(plant, K10, T_SAMPLE)
    assert c.state == SAFE_HOLD and c.check_stale(0.0)
    names = plant.model.sensor_names
    r1 = c.on_sample(names, np.ones(8) * 0.1, 1.0, 1.0)
    assert c.state == RUNNING
    xc = c.controller.xc.copy()
    r2 = c.on_sample(names, np.ones(8) * 0.3, 1.0, 1.001)
    assert r2.ok and c.counts["repeated_stamp"] == 1
    np.testing.assert_array_equal(r2.u, r1.u)
    np.testing.assert_array_equal(c.controller.xc, xc)


def test_start_handshake_repeats_answered_once_and_older_samples_stay_faults(plant: PlantContext,
                                                                             K10: Controller) -> None:
    """A lock-step plant repeats sample 0 until its answer arrives: each copy gets the same command, the state is
    advanced once (the commands of the samples after it equal those of a core that saw sample 0 once), the copies
    are counted; sample 0 again after sample 1 is an old sample: zero force, a fault."""
    names = plant.model.sensor_names
    rng = np.random.default_rng(3)
    ys = rng.normal(0.0, 1e-3, (4, 8))
    once, repeated = ControlCore(plant, K10, T_SAMPLE), ControlCore(plant, K10, T_SAMPLE)
    ref = [once.on_sample(names, ys[k], k * T_SAMPLE, k * T_SAMPLE).u for k in range(4)]
    first = repeated.on_sample(names, ys[0], 0.0, 0.0)
    for _ in range(3):  # the copies, sim clock frozen during the handshake
        r = repeated.on_sample(names, ys[0].copy(), 0.0, 0.0)
        assert r.ok and EVENT_REPEAT in r.events
        np.testing.assert_array_equal(r.u, first.u)
    assert repeated.counts["repeats_answered"] == 3 and repeated.counts["repeated_stamp"] == 0
    got = [first.u] + [repeated.on_sample(names, ys[k], k * T_SAMPLE, k * T_SAMPLE).u for k in (1, 2, 3)]
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-15)
    assert np.abs(ref[3]).max() > 0 and not np.allclose(ref[3], ref[0])  # the state matters: a real check
    assert repeated.counts["valid"] == 4 and repeated.counts["state_reset"] == 0
    old = repeated.on_sample(names, ys[0], 0.0, 4 * T_SAMPLE)  # a replay of sample 0 once the run advanced
    assert not old.ok and np.all(old.u == 0.0) and repeated.counts["stamp_backwards"] == 1
    assert repeated.counts["repeats_answered"] == 3


def test_rejected_proposal_keeps_old_controller(running_core: ControlCore, K10: Controller) -> None:
    c = running_core
    D = np.zeros((5, 8))
    D[:, :5] = 1e3 * np.eye(5)
    v = c.propose(Controller(np.zeros((0, 0)), np.zeros((0, 8)), np.zeros((5, 0)), D), design_id="bad")
    assert not v.ok and c.counts["rejected_K"] == 1
    assert c.K is K10 and c.design_id == "g10" and c.controller.system.n_states == 10
    v = c.propose(K10, sample_period=5.0)
    assert not v.ok and c.T == T_SAMPLE


def test_period_mismatch_warning(plant: PlantContext, K10: Controller) -> None:
    names = plant.model.sensor_names
    c = ControlCore(plant, K10, T_SAMPLE, stale_timeout=1.0)
    for k in range(40):
        c.on_sample(names, np.zeros(8), k * T_SAMPLE, k * T_SAMPLE)
    assert c.period_mismatch() is None
    c2 = ControlCore(plant, K10, T_SAMPLE, stale_timeout=1.0)
    for k in range(40):
        c2.on_sample(names, np.zeros(8), k * 1.5 * T_SAMPLE, k * 1.5 * T_SAMPLE)
    msg = c2.period_mismatch()
    assert msg is not None and "differs" in msg
    assert c2.measured_period == pytest.approx(1.5 * T_SAMPLE)


def test_actuator_map_is_applied(plant: PlantContext, K10: Controller) -> None:
    seen = []
    c = ControlCore(plant, K10, T_SAMPLE, actuator_map=lambda u: seen.append(u.copy()) or "mapped")
    r = c.on_sample(plant.model.sensor_names, np.ones(8), 0.0, 0.0)
    assert r.actuators == "mapped"
    np.testing.assert_array_equal(seen[-1], r.u)
    r = c.on_sample(plant.model.sensor_names, [np.nan] * 8, 0.01, 0.01)
    assert r.actuators == "mapped" and np.all(seen[-1] == 0)


def test_unstable_controller_rejected_when_required(plant: PlantContext, K10: Controller) -> None:
    """A controller whose own Ac has a pole in the right half plane (eigenvalues computed with numpy here)."""
    Ac = K10.Ac + 0.5 * np.eye(K10.Ac.shape[0])
    assert np.linalg.eigvals(Ac).real.max() > 0
    bad = Controller(Ac, K10.Bc, K10.Cc, K10.Dc)
    v = validate_controller(bad, plant, T_SAMPLE, require_stable_controller=True)
    assert not v.ok and "controller itself is unstable" in v.reason
    assert validate_controller(K10, plant, T_SAMPLE, require_stable_controller=True).ok  # K10 is stable
    v = validate_controller(bad, plant, T_SAMPLE)  # not required: judged by the closed loops only
    assert "controller itself is unstable" not in v.reason


# ----------------------------------------------------------------------------------------------
# Safety: plausibility, fault recovery, saturation fed back
# ----------------------------------------------------------------------------------------------


RATE = 500.0
T = 1.0 / RATE
COS30 = np.cos(np.deg2rad(30.0))


@pytest.fixture(scope="module")
def lab() -> tuple[PlantContext, Controller]:
    ctx = PlantContext(load_model("lab-5story-si"), np.zeros(10))
    return ctx, solve_step_a(ctx.sp, 50.0).controller


def _achieved(u: np.ndarray) -> np.ndarray:
    """Story forces of the lab tendons for floor forces u (one actuator per story: s = cumulative from the roof)."""
    s = np.cumsum(u[::-1])[::-1]
    ta = np.clip(1000.0 + s / (2 * COS30), 0.0, 2000.0)
    tb = np.clip(1000.0 - s / (2 * COS30), 0.0, 2000.0)
    return (ta - tb) * COS30


def _core(ctx: PlantContext, K: Controller, plausible: bool = True, anti_windup: bool = True) -> ControlCore:
    model = ctx.model
    amap = ActuatorMap(model)
    inv = 1.0 / story_force_capacity(model, ctx.p, amap.max_story_force)
    limits = derive_limits(model, ctx.p, 2 * G_STD) if plausible else None
    return ControlCore(ctx, K, T, stale_timeout=1.0, actuator_map=amap.command, limits=limits,
                       feedback=lambda c: (amap.Tc @ c.achieved, float(np.max(np.abs(c.requested) * inv))),
                       anti_windup=anti_windup)


class Reference:
    """The design discretised by scipy (ZOH) and stepped by hand, optionally with back-calculation gain L."""

    def __init__(self, K: Controller, L: np.ndarray | None = None) -> None:
        self.Ad, self.Bd, self.Cd, self.Dd, _ = ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), T, method="zoh")
        self.x = np.zeros(self.Ad.shape[0])
        self.L = L

    def step(self, y: np.ndarray) -> np.ndarray:
        u = self.Cd @ self.x + self.Dd @ y
        s_applied = _achieved(u)
        self.x = self.Ad @ self.x + self.Bd @ y
        if self.L is not None:  # applied floor forces: u_j = s_j - s_{j+1}
            self.x += self.L @ (s_applied - np.r_[s_applied[1:], 0.0] - u)
        return s_applied


def _motion(n: int, amp: float = 0.01) -> np.ndarray:
    """Smooth floor motion (m, m/s) at 1.5 Hz: 5 displacements, velocities of floors 1, 3, 5."""
    t = np.arange(n) * T
    w = 2 * np.pi * 1.5
    return np.array([amp * np.sin(w * t + 0.1 * i) for i in range(5)]
                    + [amp * w * np.cos(w * t + 0.2 * i) for i in range(3)]).T


def _run(core: ControlCore, Y: np.ndarray, glitch: dict[int, np.ndarray] | None = None) -> tuple[np.ndarray, list]:
    names = core.plant.model.sensor_names
    out, results = [], []
    for k, y in enumerate(Y):
        r = core.on_sample(names, (glitch or {}).get(k, y), k * T, k * T)
        out.append(np.asarray(r.actuators.achieved))
        results.append(r)
    return np.array(out), results


def test_derived_limits_overrides_replace_one_kind(lab: tuple[PlantContext, Controller]) -> None:
    """The rule itself is checked against a frequency-domain integral in test_sensor_supervision.py; here: the
    structure alone gives wider limits than the closed loop, and an override replaces every signal of its kind."""
    ctx, K = lab
    lim = derive_limits(ctx.model, ctx.p, 2 * G_STD)
    closed = derive_limits(ctx.model, ctx.p, 2 * G_STD, controller=K)
    assert np.all(closed.value < lim.value)  # control reduces the response
    over = derive_limits(ctx.model, ctx.p, 2 * G_STD, position_limit=0.5, velocity_rate_limit=30.0)
    assert np.all(over.value[:5] == 0.5) and np.all(over.rate[5:] == 30.0)
    np.testing.assert_array_equal(over.value[5:], lim.value[5:])
    with pytest.raises(ValueError, match="plausibility_margin"):
        derive_limits(ctx.model, ctx.p, 2 * G_STD, margin=0.5)


def test_one_1e6_sample_leaves_the_next_commands_normal(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    Y = _motion(300)
    k0 = 150
    out, res = _run(_core(ctx, K), Y, {k0: np.full(8, 1e6)})
    assert not res[k0].ok and res[k0].reason.startswith("implausible_value")
    np.testing.assert_array_equal(out[k0], np.zeros(5))
    ref_clean = Reference(K)
    clean = np.array([ref_clean.step(y) for y in Y])
    ref_skip = Reference(K)  # the controller run on the samples without the glitch
    skip = np.array([ref_skip.step(y) for y in np.delete(Y, k0, axis=0)])
    scale = np.abs(clean).max()
    assert scale < 0.5 * 1732  # the clean run does not saturate
    np.testing.assert_allclose(out[k0 + 1:], skip[k0:], rtol=1e-9, atol=1e-9 * scale)
    # and close to the clean run: the only difference is one state update skipped, which the controller's slow modes
    # (sampled spectral radius ~0.998) carry for a while -- a few per cent of the peak, never a pinned actuator
    assert np.abs(out[k0 + 1:] - clean[k0 + 1:]).max() < 0.05 * scale


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's overflow note with the checks off
@pytest.mark.parametrize("model_name", ["lab-5story-si", "lu-skelton-5story"])
def test_1e308_sample_never_gives_huge_or_non_finite_effort(model_name: str) -> None:
    ctx = PlantContext(load_model(model_name), np.zeros(10))
    K = solve_step_a(ctx.sp, 50.0 if model_name.startswith("lab") else 10.0).controller
    Y = _motion(60, 0.001)
    glitch = {20: np.full(8, 1e308), 21: np.full(8, -1e308), 40: np.r_[np.full(4, 1e308), np.zeros(4)]}
    for plausible in (True, False):
        core = _core(ctx, K, plausible=plausible)
        out, res = _run(core, Y, glitch)
        assert np.all(np.isfinite(out))
        for k in glitch:
            assert not res[k].ok and not np.any(out[k])
        normal = np.abs(np.delete(out, list(glitch), axis=0)).max()
        assert normal < 100.0 * np.abs(out[:20]).max()
        kind = "implausible_value" if plausible else "overflow"
        assert core.counts[kind] == 3, core.counts
        assert np.all(np.isfinite(core.controller.xc))


def test_rate_of_change_spike_is_refused_and_state_untouched(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    core = _core(ctx, K)
    lim = core.plausibility.limits
    Y = _motion(40)
    spike = Y[20].copy()
    spike[0] += 0.5 * lim.value[0]  # within the value limit, but a jump no floor makes in 2 ms
    assert abs(spike[0]) < lim.value[0] and 0.5 * lim.value[0] > lim.rate[0] * T
    out, res = _run(core, Y, {20: spike})
    assert res[20].reason.startswith("implausible_rate") and "floor_1.position" in res[20].reason
    ref = Reference(K)
    want = np.array([ref.step(y) for y in np.delete(Y, 20, axis=0)])
    np.testing.assert_allclose(np.delete(out, 20, axis=0), want, rtol=1e-9, atol=1e-9)


def test_fault_episode_resets_the_state(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    core = _core(ctx, K)
    Y = _motion(40)
    out, res = _run(core, Y, {k: np.full(8, 1e6) for k in range(20, 25)})  # 5 = fault_reset_samples
    assert core.counts["state_reset"] == 1 and any("reset" in e for e in res[25].events)
    ref = Reference(K)  # restarted from zero state at sample 25
    np.testing.assert_allclose(out[25:], [ref.step(y) for y in Y[25:]], rtol=1e-9, atol=1e-9)
    core = _core(ctx, K)  # 4 faults in a row: the state is kept
    out, _ = _run(core, Y, {k: np.full(8, 1e6) for k in range(20, 24)})
    ref = Reference(K)
    want = np.array([ref.step(y) for y in np.delete(Y, range(20, 24), axis=0)])
    np.testing.assert_allclose(np.delete(out, range(20, 24), axis=0), want, rtol=1e-9, atol=1e-9)
    assert core.counts["state_reset"] == 0


def test_saturation_fed_back_through_the_conditioning_gain(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    ref_lin = Reference(K)
    Ad, Cd = ref_lin.Ad, ref_lin.Cd
    R = 0.1 * np.linalg.norm(Cd, 2) ** 2 * np.eye(5)
    P = sla.solve_discrete_are(Ad.T, Cd.T, np.eye(Ad.shape[0]), R)
    L = Ad @ P @ Cd.T @ np.linalg.inv(Cd @ P @ Cd.T + R)
    assert np.max(np.abs(np.linalg.eigvals(Ad - L @ Cd))) < np.max(np.abs(np.linalg.eigvals(Ad)))
    # plausible motion that saturates the tendons (a strong design: small gamma)
    Ks = solve_step_a(ctx.sp, 3.0).controller
    Y = _motion(200, 0.05)
    core = _core(ctx, Ks)
    out, _ = _run(core, Y)
    assert core.counts["saturated"] > 20 and core.counts["overflow"] == 0
    ref_aw, ref_plain = Reference(Ks), Reference(Ks)
    Ads, Cds = ref_aw.Ad, ref_aw.Cd
    Rs = 0.1 * np.linalg.norm(Cds, 2) ** 2 * np.eye(5)
    Ps = sla.solve_discrete_are(Ads.T, Cds.T, np.eye(Ads.shape[0]), Rs)
    ref_aw.L = Ads @ Ps @ Cds.T @ np.linalg.inv(Cds @ Ps @ Cds.T + Rs)
    want = np.array([ref_aw.step(y) for y in Y])
    np.testing.assert_allclose(out, want, rtol=1e-7, atol=1e-6)
    plain = np.array([ref_plain.step(y) for y in Y])
    assert np.abs(plain - want).max() > 1.0  # the feedback changed the commands once saturated
    off, _ = _run(_core(ctx, Ks, anti_windup=False), Y)
    np.testing.assert_allclose(off, plain, rtol=1e-7, atol=1e-6)


def test_future_stamp_is_a_fault_and_not_the_reference(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    core = _core(ctx, K)
    names = ctx.model.sensor_names
    Y = _motion(80)
    out = []
    for k, y in enumerate(Y):
        stamp = 2e9 if k == 30 else k * T
        r = core.on_sample(names, y, stamp, k * T)
        out.append(np.asarray(r.actuators.achieved))
        if k == 30:
            assert not r.ok and r.reason.startswith("stamp_future")
    assert core.counts["stamp_future"] == 1 and core.counts["stamp_backwards"] == 0 and core.counts["valid"] == 79
    ref = Reference(K)
    want = np.array([ref.step(y) for y in np.delete(Y, 30, axis=0)])
    np.testing.assert_allclose(np.delete(np.array(out), 30, axis=0), want, rtol=1e-9, atol=1e-9)
    # a real pause (stamps and the receiving clock both advance 0.5 s, within stale_timeout 1 s) is no fault
    r = core.on_sample(names, Y[-1], 80 * T + 0.5, 80 * T + 0.5)
    assert r.ok and core.counts["stamp_future"] == 1
    # 11 periods ahead with no time passing is a fault; 9 is not (future_stamp_periods 10)
    t_last = 80 * T + 0.5
    assert not core.on_sample(names, Y[-1], t_last + 11 * T, t_last).ok
    assert core.on_sample(names, Y[-1], t_last + 9 * T, t_last).ok


def test_latency_accounting_percentiles_and_decimation(tmp_path: Path) -> None:
    from active_controller.accounting import Accounting
    from hybrid_common.atomic_files import write_json_atomically
    from hybrid_common.contract import monitor_every

    rng = np.random.default_rng(3)
    lat = rng.lognormal(np.log(300e-6), 0.5, 20000)
    acct = Accounting()
    for v in lat:
        acct.record(float(v))
    p = acct.percentiles_us()
    assert abs(p["p50"] - np.percentile(lat * 1e6, 50)) < 1.5 and abs(p["p99"] - np.percentile(lat * 1e6, 99)) < 1.5
    assert p["max"] == pytest.approx(lat.max() * 1e6)
    assert acct.recent_us()["max"] == pytest.approx(lat[-5000:].max() * 1e6)
    assert monitor_every(0.0, 500.0) == 1 and monitor_every(50.0, 500.0) == 10 and monitor_every(1e4, 500.0) == 1
    assert monitor_every(50.0, 1.0 / (1.0 / 500.0)) == 10  # the sim passes 1 / dt
    write_json_atomically(tmp_path / "s.json", {"a": 1})
    assert (tmp_path / "s.json").read_text().startswith("{") and list(tmp_path.iterdir()) == [tmp_path / "s.json"]


def test_late_burst_with_lost_samples_is_not_future(lab: tuple[PlantContext, Controller]) -> None:
    """The sender stalls 60 ms and sends 20-50 in a burst; the reader keeps the last ones: sample 45 (stamp 25
    periods after 20) arrives 1.7 ms after 20.  It leads the receiving clock by less than any sample before."""
    ctx, K = lab
    core = _core(ctx, K)
    names = ctx.model.sensor_names
    Y = _motion(60)
    for k in range(20):
        assert core.on_sample(names, Y[k], k * T, k * T).ok
    assert core.on_sample(names, Y[20], 20 * T, 20 * T + 0.060).ok
    assert core.on_sample(names, Y[45], 45 * T, 20 * T + 0.0617).ok
    assert core.counts["stamp_future"] == 0
