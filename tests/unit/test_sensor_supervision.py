"""Plausibility limits from the closed loop's expected response, and the sensor-truth detectors (stuck channel,
frozen stream, displacement/velocity consistency), checked against independent computations: a frequency-domain
integral of the Kanai-Tajimi spectrum through the loop assembled per frequency, a simulation of the closed loop by
exact discretisation, and detection times computed from the injected fault times."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from active_controller.core import ControlCore
from active_controller.plausibility import derive_limits
from active_controller.sensor_truth import (
    FAULT_FROZEN_SENSORS,
    FAULT_INCONSISTENT_SENSORS,
    FAULT_STUCK_CHANNEL,
    SensorTruth,
    truth_settings,
)
from active_controller.supervision import derive_supervision
from active_controller.validation import PlantContext
from hybrid_common.constants import G_STD, KANAI_TAJIMI_DEFAULTS
from hybrid_common.model import load_model
from hybrid_common.plant import Controller
from hybrid_design.synthesis import solve_step_a
from structure_sim.ground_motion import make_ground_motion

T = 0.002  # 500 Hz
PGA = 0.15 * G_STD
SETTINGS = {"plausibility": True, "plausibility_pga": PGA, "plausibility_margin": 3.0, "position_limit": 0.0,
            "velocity_limit": 0.0, "position_rate_limit": 0.0, "velocity_rate_limit": 0.0, "sensor_checks": True,
            "stuck_time": 0.25, "frozen_time": 0.1, "consistency_window": 0.1, "consistency_tolerance": 0.3}


@pytest.fixture(scope="module")
def lab() -> tuple[PlantContext, Controller]:
    ctx = PlantContext(load_model("lab-5story-si"), np.zeros(10))
    return ctx, solve_step_a(ctx.sp, 50.0).controller


def _freq(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Frequency response (len(w), ny, nu) of a state-space system."""
    n = A.shape[0]
    X = np.linalg.solve(1j * w[:, None, None] * np.eye(n)[None] - A[None], np.broadcast_to(B, (len(w), *B.shape)))
    return C[None] @ X + D[None]


def test_limits_are_the_margin_times_the_expected_peak_by_a_frequency_integral(lab) -> None:  # noqa: ANN001
    """rms(y_i)/rms(a_g) from the integral of |H_i(jw)|^2 S_KT(w), H = (I - P_u K)^-1 P_w assembled per frequency
    from the plant and the controller apart (not from the closed-loop state space the code uses)."""
    ctx, K = lab
    sp = ctx.sp
    lim = derive_limits(ctx.model, ctx.p, PGA, controller=K)
    w = np.unique(np.concatenate([np.geomspace(1e-2, 1e4, 200_000)]))
    Pw = _freq(sp.A, sp.hinf.Bw[:, :1], sp.Cy, sp.hinf.Dyw[:, :1], w)
    Pu = _freq(sp.A, sp.Bu, sp.Cy, sp.Dyu, w)
    Kf = _freq(K.Ac, K.Bc, K.Cc, K.Dc, w)
    ny = sp.Cy.shape[0]
    H = np.linalg.solve(np.eye(ny)[None] - Pu @ Kf, Pw)[:, :, 0]  # (len(w), ny)
    wg, zg, _ = KANAI_TAJIMI_DEFAULTS
    S = (wg**4 + (2 * zg * wg * w) ** 2) / ((wg**2 - w**2) ** 2 + (2 * zg * wg * w) ** 2)
    a2 = np.trapezoid(S, w)
    value = np.sqrt(np.trapezoid(np.abs(H) ** 2 * S[:, None], w, axis=0) / a2)
    rate = np.sqrt(np.trapezoid(np.abs(H) ** 2 * (w**2 * S)[:, None], w, axis=0) / a2)
    np.testing.assert_allclose(lim.value, 3.0 * PGA * value, rtol=5e-3)
    np.testing.assert_allclose(lim.rate, 3.0 * PGA * rate, rtol=5e-3)


def test_limits_accept_a_real_earthquake_at_the_design_pga_and_are_millimetres(lab) -> None:  # noqa: ANN001
    """El Centro at the design PGA through the closed loop (exact discretisation of the loop assembled from the
    plant and K): every signal and its change per sample stay inside the limits, which are a few times the peak
    response."""
    ctx, K = lab
    sp = ctx.sp
    lim = derive_limits(ctx.model, ctx.p, PGA, controller=K)
    n, nc = sp.A.shape[0], K.Ac.shape[0]
    assert not sp.Dyu.any()  # case A5: y = Cy x + Dyw w
    A = np.block([[sp.A + sp.Bu @ K.Dc @ sp.Cy, sp.Bu @ K.Cc], [K.Bc @ sp.Cy, K.Ac]])
    B = np.vstack([sp.hinf.Bw[:, :1] + sp.Bu @ K.Dc @ sp.hinf.Dyw[:, :1], K.Bc @ sp.hinf.Dyw[:, :1]])
    E = sla.expm(np.block([[A, B], [np.zeros((1, n + nc + 1))]]) * T)
    Ad, Bd = E[: n + nc, : n + nc], E[: n + nc, n + nc:]
    _gm, ag = make_ground_motion("el_centro", dt=T, duration=20.0, pga=PGA)
    x = np.zeros(n + nc)
    Y = np.empty((len(ag), sp.Cy.shape[0]))
    for k, a in enumerate(ag):
        Y[k] = sp.Cy @ x[:n] + sp.hinf.Dyw[:, 0] * (-a)
        x = Ad @ x + Bd[:, 0] * (-a)
    peak = np.abs(Y).max(axis=0)
    assert np.all(peak < lim.value)
    assert np.all(np.abs(np.diff(Y, axis=0)).max(axis=0) < lim.rate * T)
    assert np.all(lim.value < 6.0 * peak)  # a small multiple of the real response, not metres
    assert lim.value[0] < 0.1  # centimetres (the old 2 g resonant-sine rule of the structure alone: 7.8 m)


def _truth(ctx: PlantContext, K: Controller, **over: float) -> SensorTruth:
    m = ctx.model
    s = {**SETTINGS, **over}
    lim = derive_limits(m, ctx.p, PGA, controller=K)  # as the node derives them: the closed loop's
    return SensorTruth(truth_settings(m.sensor_names, [x.quantity for x in m.sensors], [x.floor for x in m.sensors],
                                      lim.value, m.sensor_noise, s["stuck_time"], s["frozen_time"],
                                      s["consistency_window"], s["consistency_tolerance"], T))


def _motion(n: int, amp: float = 0.02, f: float = 1.7) -> np.ndarray:
    """Consistent floor motion (m, m/s): displacements of floors 1-5 and the exact velocities of floors 1, 3, 5."""
    t = np.arange(n) * T
    w = 2 * math.pi * f
    phase = 0.2 * np.arange(5)
    x = (amp * (1 + 0.2 * np.arange(5)))[None] * np.sin(w * t[:, None] + phase[None])
    v = (amp * (1 + 0.2 * np.arange(5)))[None] * w * np.cos(w * t[:, None] + phase[None])
    return np.hstack([x, v[:, [0, 2, 4]]])


def _first_fault(truth: SensorTruth, Y: np.ndarray) -> tuple[int | None, str]:
    for k, y in enumerate(Y):
        bad = truth.update(y, k * T)
        if bad is not None:
            return k, bad[0]
    return None, ""


def test_consistent_motion_rest_and_decay_raise_nothing(lab) -> None:  # noqa: ANN001
    ctx, K = lab
    assert _first_fault(_truth(ctx, K), _motion(5000)) == (None, "")
    assert _first_fault(_truth(ctx, K), np.zeros((2000, 8))) == (None, "")  # at rest: identical frames, no fault
    t = np.arange(4000) * T
    Y = _motion(4000)
    decay = Y * np.exp(-3.0 * t)[:, None]
    decay[:, 5:] -= 3.0 * decay[:, [0, 2, 4]]  # the exact velocities of the decaying displacements
    assert _first_fault(_truth(ctx, K), decay) == (None, "")


@pytest.mark.parametrize("channel", [1, 6])
def test_a_stuck_channel_is_found_stuck_time_after_its_last_change(lab, channel: int) -> None:  # noqa: ANN001
    ctx, K = lab
    Y = _motion(1000)
    k0 = 300
    Y[k0:, channel] = Y[k0 - 1, channel]  # from sample k0 on the channel repeats its last value
    k, kind = _first_fault(_truth(ctx, K, consistency_window=0.0), Y)
    expected = (k0 - 1) + math.ceil(0.25 / T - 1e-9)  # first sample stuck_time after the last change
    assert kind == FAULT_STUCK_CHANNEL and k == expected


def test_a_frozen_stream_is_found_frozen_time_after_the_last_change(lab) -> None:  # noqa: ANN001
    ctx, K = lab
    Y = _motion(1000)
    k0 = 400
    Y[k0:] = Y[k0 - 1]
    k, kind = _first_fault(_truth(ctx, K), Y)
    assert kind == FAULT_FROZEN_SENSORS and k == (k0 - 1) + math.ceil(0.1 / T - 1e-9)
    truth = _truth(ctx, K)
    for i, y in enumerate(Y[:700]):
        truth.update(y, i * T)
    assert truth.update(Y[700] + 1e-4, 700 * T) is None  # a change ends the freeze


@pytest.mark.parametrize(("channel", "gain", "caught"), [(6, -1.0, True), (2, -1.0, True), (7, 0.5, True),
                                                          (5, 1.6, True), (6, 0.85, False), (7, 1.15, False)])
def test_sign_and_scale_faults_are_found_within_the_window(lab, channel: int, gain: float,  # noqa: ANN001
                                                           caught: bool) -> None:
    """A sign flip or a gain error beyond the tolerance (|1 - a| / max(1, |a|) > 0.3) is found once a window of
    one-way motion lies after it begins (here, 1.7 Hz motion, within two windows) and latched; a gain error inside
    the tolerance is not a fault."""
    ctx, K = lab
    Y = _motion(2000)
    k0 = 500
    Y[k0:, channel] *= gain
    truth = _truth(ctx, K)
    k, kind = _first_fault(truth, Y)
    if not caught:
        assert k is None
        return
    assert kind == FAULT_INCONSISTENT_SENSORS and k0 <= k <= k0 + 2 * round(0.1 / T)
    assert truth.update(_motion(2001)[-1], 2000 * T) is not None  # latched: the next sample too


def test_noise_does_not_trip_the_detectors_and_a_noisy_stuck_channel_is_still_caught(lab) -> None:  # noqa: ANN001
    ctx, K = lab
    m = ctx.model
    sigma = 2e-5
    lim = derive_limits(m, ctx.p, PGA, controller=K)
    settings = truth_settings(m.sensor_names, [x.quantity for x in m.sensors], [x.floor for x in m.sensors],
                              lim.value, sigma, 0.25, 0.1, 0.1, 0.3, T)
    rng = np.random.default_rng(3)
    Y = _motion(10_000) + sigma * rng.standard_normal((10_000, 8))
    assert _first_fault(SensorTruth(settings), Y) == (None, "")
    Y[5000:, 3] = Y[4999, 3]
    k, kind = _first_fault(SensorTruth(settings), Y)
    assert kind == FAULT_STUCK_CHANNEL and k is not None and k <= 4999 + round(0.25 / T) + 1


def test_the_core_answers_a_sensor_truth_fault_with_zero_force(lab) -> None:  # noqa: ANN001
    ctx, K = lab
    sup = derive_supervision(ctx, K, T, SETTINGS)
    core = ControlCore(ctx, K, T, limits=sup.limits)
    core.set_truth(sup.truth)
    Y = _motion(1000, amp=0.01)
    k0 = 400 + int(np.argmin(np.abs(Y[400:500, 6])))  # the flip at a zero of the velocity (no jump: plausible)
    Y[k0:, 6] *= -1.0
    names = ctx.model.sensor_names
    results = [core.on_sample(names, y, k * T, k * T) for k, y in enumerate(Y)]
    first = next(k for k, r in enumerate(results) if not r.ok)
    assert k0 <= first <= k0 + 2 * round(0.1 / T)
    assert results[first].reason.startswith(FAULT_INCONSISTENT_SENSORS)
    assert all(not r.ok and not np.any(r.u) for r in results[first:])
    assert core.counts[FAULT_INCONSISTENT_SENSORS] == len(results) - first
    assert np.any(results[first - 1].u)  # it was commanding before


def test_sensors_resuming_after_a_stale_gap_start_a_new_stream(lab) -> None:  # noqa: ANN001
    """After a gap longer than stale_timeout the detectors start afresh: the velocity integrated across the gap
    (consistent motion on both sides) is no evidence of a sign fault, a value repeated from before it no stuck one."""
    ctx, K = lab
    sup = derive_supervision(ctx, K, T, SETTINGS)
    core = ControlCore(ctx, K, T, stale_timeout=0.05, limits=None)
    core.set_truth(sup.truth)
    Y = _motion(3000, amp=0.01)
    names = ctx.model.sensor_names
    ks = list(range(0, 500)) + list(range(1700, 3000))  # 2.4 s without samples
    results = [core.on_sample(names, Y[k], k * T, k * T) for k in ks]
    assert all(r.ok for r in results), next(r.reason for r in results if not r.ok)
    assert core.counts["stale"] == 1
    # the same gap without the reset: the integral over the gap disagrees with the displacement change
    truth = _truth(ctx, K)
    bad = [truth.update(Y[k], k * T) for k in ks]
    assert any(b is not None and b[0] == FAULT_INCONSISTENT_SENSORS for b in bad)
