"""Step A (mixed H2/H-inf LMI synthesis) and Step B (system-equivalent QP) against independent checks."""

import numpy as np
import pytest
import scipy.linalg as sla
from hybrid_common.model import load_model, model_from_dict
from hybrid_common.plant import build_plant, closed_loop, standard_plant
from hybrid_design.norms import h2_norm_squared, hinf_norm
from hybrid_design.redesign import solve_step_b
from hybrid_design.synthesis import solve_step_a
from independent import shear_building_loop

P_PAPER = np.array([0.2002, 0.4292, 0.5, 0.5, 0, 0, 0, 0, 0, 0.1273])  # paper's hybrid p for gamma1 = 10


@pytest.fixture(scope="module")
def lu():
    m = load_model("lu-skelton-5story")
    pl = build_plant(m)
    sp = standard_plant(pl, np.zeros(10))
    return m, pl, sp, solve_step_a(sp, 10.0)


@pytest.mark.regression_pin
def test_active_bound_reproduces_method_md(lu):
    _, _, sp, a = lu
    assert abs(a.h2_bound_sq - 0.7263) / 0.7263 < 0.01  # the paper's Figure 4 starts at bound 0.852: 0.852^2
    cl = closed_loop(sp, a.controller)
    true = h2_norm_squared(cl.A, *cl.h2)
    assert true <= a.h2_bound_sq
    # regression pin: about 0.605, this tool's own figure (docs/method.md; the paper's controller: 0.5694)
    assert 0.55 < true < 0.65
    assert hinf_norm(cl.A, *cl.hinf)[0] <= 10.0


def test_recovered_controller_satisfies_closed_loop_lmi(lu):
    """Recovery vs the closed-loop LMI of docs/method.md section 3, evaluated with numpy on (Acl, P)."""
    _, _, sp, a = lu
    cl = closed_loop(sp, a.controller)
    B, C, D = cl.hinf
    P, g = a.P, 10.0
    assert np.linalg.eigvalsh(P).min() > 0
    L = np.block([[cl.A @ P + P @ cl.A.T, B, P @ C.T],
                  [B.T, -np.eye(B.shape[1]), D.T],
                  [C @ P, D, -g**2 * np.eye(C.shape[0])]])
    assert np.linalg.eigvalsh(0.5 * (L + L.T)).max() < 0
    # the bound from the recovered P equals the SDP's trace(Z)
    assert np.isclose(a.h2_bound_sq, a.sdp_value, rtol=1e-4)
    # and P upper-bounds the controllability Gramian (the H2 Lyapunov inequality)
    Wc = sla.solve_continuous_lyapunov(cl.A, -B @ B.T)
    assert np.linalg.eigvalsh(P - Wc).min() > -1e-9


@pytest.mark.regression_pin
def test_step_a_at_paper_p(lu):
    """At the paper's p_opt Step A reproduces the paper's hybrid energy 0.3729; bound and ||T1||inf as before."""
    _, pl, _, _ = lu
    sp = standard_plant(pl, P_PAPER)
    a = solve_step_a(sp, 10.0)
    cl = closed_loop(sp, a.controller)
    assert abs(h2_norm_squared(cl.A, *cl.h2) - 0.3729) < 0.004  # the paper: 0.3729 at its p_opt
    # regression pin: bound 0.4788 and ||T1||inf 9.955 are this tool's own figures (docs/method.md section 10;
    # the paper states only <= 10)
    assert abs(a.h2_bound_sq - 0.4788) < 0.005
    assert abs(hinf_norm(cl.A, *cl.hinf)[0] - 9.955) < 0.02


def test_step_b_keeps_t1_and_lowers_the_bound(lu):
    m, pl, sp, a = lu
    b = solve_step_b(pl, np.zeros(10), a.controller, a.P, m.p_lower, m.p_upper)
    assert b.h2_bound_sq < a.h2_bound_sq
    assert np.all(b.dp[5:9] == 0)  # d5..d2: their velocities are not both measured (docs/method.md section 5)
    assert np.any(b.dp != 0)
    # closed-loop invariance, with both loops built independently of hybrid_common.plant (tests/independent.py)
    A0, B0, C0, D0 = shear_building_loop(m, np.zeros(10), a.controller)
    A1, B1, C1, D1 = shear_building_loop(m, b.dp, b.controller)
    for X0, X1 in ((A0, A1), (B0, B1), (C0, C1), (D0, D1)):
        np.testing.assert_allclose(X1, X0, atol=1e-9 * max(1.0, np.abs(X0).max()))
    # so P0 still certifies gamma1 for the new design: the H-inf LMI of docs/method.md section 3 with numpy
    L = np.block([[A1 @ a.P + a.P @ A1.T, B1, a.P @ C1.T], [B1.T, -np.eye(1), D1.T],
                  [C1 @ a.P, D1, -100.0 * np.eye(C1.shape[0])]])
    assert np.linalg.eigvalsh(0.5 * (L + L.T)).max() < 0
    # and the QP's value is the bound trace(C2cl P0 C2cl') of the new controller (z2 = u = Cc~ xc + Dc~ y)
    n = 10
    Cy = np.zeros((8, n))
    Cy[np.arange(5), np.arange(5)] = 1.0
    Cy[5:, [5, 7, 9]] = np.eye(3)
    C2 = np.hstack([b.controller.Dc @ Cy, b.controller.Cc])
    assert np.isclose(np.trace(C2 @ a.P @ C2.T), b.h2_bound_sq, rtol=1e-9)
    # monotonicity: Step A at the new p does no worse than the QP's value
    a1 = solve_step_a(standard_plant(pl, b.dp), 10.0)
    assert a1.h2_bound_sq <= b.h2_bound_sq * (1 + 1e-5)


def test_step_b_general_E_with_mass_devices():
    """A designable mass gives nonzero E_i: T1 must still be unchanged after the QP."""
    d = load_model("lu-skelton-5story").to_dict()
    # all velocities measured, so that the mass device is free to move (its V_i acts on every state)
    d["sensors"]["signals"] = [f"floor_{i}.{q}" for q in ("position", "velocity") for i in range(1, 6)]
    d["devices"] = [{"kind": "mass", "floor": 5, "lower": -0.2, "upper": 0.3},
                    {"kind": "stiffness", "story": 1, "lower": 0, "upper": 0.5},
                    {"kind": "damping", "story": 1, "lower": 0, "upper": 0.12726}]
    m = model_from_dict(d)
    pl = build_plant(m)
    p0 = np.array([0.1, 0.1, 0.05])
    sp = standard_plant(pl, p0)
    a = solve_step_a(sp, 10.0)
    b = solve_step_b(pl, p0, a.controller, a.P, m.p_lower, m.p_upper)
    assert abs(b.dp[0]) > 1e-4  # the mass really changes: the E_i terms of U_i and V_i are exercised
    assert b.h2_bound_sq < a.h2_bound_sq
    # T1 unchanged, both loops built by hand from M, D, K (tests/independent.py), the mass in M
    A0, B0, C0, D0 = shear_building_loop(m, p0, a.controller)
    A1, B1, C1, D1 = shear_building_loop(m, p0 + b.dp, b.controller)
    for X0, X1 in ((A0, A1), (B0, B1), (C0, C1), (D0, D1)):
        np.testing.assert_allclose(X1, X0, atol=1e-8 * max(1.0, np.abs(X0).max()))


def test_noisy_sensors_case_a6_is_strictly_proper():
    d = load_model("lu-skelton-5story").to_dict()
    d["sensors"]["noise"] = 0.01
    m = model_from_dict(d)
    pl = build_plant(m)
    assert pl.case == "A6"
    sp = standard_plant(pl, np.zeros(10))
    a = solve_step_a(sp, 10.0)
    assert not a.controller.Dc.any()
    cl = closed_loop(sp, a.controller)
    assert h2_norm_squared(cl.A, *cl.h2) <= a.h2_bound_sq
    assert hinf_norm(cl.A, *cl.hinf)[0] <= 10.0


def test_kanai_tajimi_filter_h2_channel():
    """With a ground filter the H2 channel sees the coloured earthquake: check against an explicit cascade."""
    d = load_model("lu-skelton-5story").to_dict()
    d["ground_filter"] = {"type": "kanai_tajimi", "omega_g": 0.6, "zeta_g": 0.4, "intensity": 1.0}
    m = model_from_dict(d)
    pl = build_plant(m)
    sp = standard_plant(pl, np.zeros(10))
    a = solve_step_a(sp, 10.0)
    cl = closed_loop(sp, a.controller)
    energy = h2_norm_squared(cl.A, *cl.h2)
    assert energy <= a.h2_bound_sq
    # independent: the structure-only closed loop (drop the 2 filter states from the controller's view is
    # not possible), so compare the H2 channel's frequency response with T(w->u)(jw) * F(jw)
    B1, C1, D1 = cl.hinf
    Bh, Ch, Dh = cl.h2
    wg, zg = 0.6, 0.4
    for w in (0.1, 0.3, 0.9):
        s = 1j * w
        F = (2 * zg * wg * s + wg**2) / (s**2 + 2 * zg * wg * s + wg**2)
        n = cl.A.shape[0]
        T_gu = Ch @ np.linalg.solve(s * np.eye(n) - cl.A, B1)  # u from the direct disturbance w
        T_nu = Ch @ np.linalg.solve(s * np.eye(n) - cl.A, Bh)  # u from the filter's white noise
        # w = -a_g, so u from white noise is -F times u from w
        np.testing.assert_allclose(T_nu, -F * T_gu, rtol=1e-6, atol=1e-10)
    assert hinf_norm(cl.A, B1, C1, D1)[0] <= 10.0
