"""Reduced-order synthesis: a controller designed on a few modes of a small generated SI building,
verified on the full model against independent computations; balanced scaling leaves the paper's building
untouched."""

import numpy as np
import pytest
import scipy.linalg as sla
from hybrid_common.model import load_model, model_from_dict
from hybrid_common.plant import build_plant, closed_loop, standard_plant
from hybrid_design.buildings import si_building
from hybrid_design.engine import design_active
from hybrid_design.reduction import analysis_bound, modal_plant, riccati_bound
from hybrid_design.scaling import scaling_for
from independent import peak_gain, shear_building_loop


@pytest.fixture(scope="module")
def si5():
    return model_from_dict(si_building(5))


@pytest.mark.timeout(120)
def test_reduced_order_design_meets_gamma1_on_the_full_model(si5):
    gamma1 = 33.0
    r = design_active(si5, gamma1, reduced_order=2)
    K = r.controller
    assert K.Ac.shape == (4, 4)  # order 2 r: designed on two modes
    # the full closed loop, built by hand from M, D, K (tests/independent.py): stable and within gamma1
    Acl, B, C, D = shear_building_loop(si5, r.p, K)
    assert np.linalg.eigvals(Acl).real.max() < 0
    assert peak_gain(Acl, B, C, D) <= gamma1 * (1 + 1e-6)
    # the reported bound is certified on the full model: above the true energy (Lyapunov, hand-built z2 = w u)
    n = si5.n_floors
    Cy = np.zeros((len(si5.sensors), 2 * n))
    for i, s in enumerate(si5.sensors):
        Cy[i, s.floor - 1 + (n if s.quantity == "velocity" else 0)] = 1.0
    C2 = si5.control_weight * np.hstack([K.Dc @ Cy, K.Cc])
    W = sla.solve_continuous_lyapunov(Acl, -B @ B.T)
    energy = float(np.trace(C2 @ W @ C2.T))
    assert energy <= r.energy_bound * (1 + 1e-6)
    assert energy == pytest.approx(r.verification.energy_true, rel=1e-6)
    # and close to the full-order design (two modes carry the response of this building)
    full = design_active(si5, gamma1)
    assert r.energy_bound <= 1.1 * full.energy_bound


def test_modal_plant_matches_the_full_plant_at_low_frequency(si5):
    """The 5-mode projection of a 5-story building is exact: same transfer from ground to drifts."""
    pl = build_plant(si5)
    p = np.zeros(10)
    full, red = standard_plant(pl, p), standard_plant(modal_plant(pl, si5, p, 5), p)
    for w in (0.5, 5.0, 50.0):
        g_full = full.hinf.Cz @ np.linalg.solve(1j * w * np.eye(10) - full.A, full.hinf.Bw) + full.hinf.Dzw
        g_red = red.hinf.Cz @ np.linalg.solve(1j * w * np.eye(10) - red.A, red.hinf.Bw) + red.hinf.Dzw
        np.testing.assert_allclose(g_red, g_full, rtol=1e-8, atol=1e-10 * np.abs(g_full).max())


@pytest.mark.timeout(60)
def test_analysis_bound_no_worse_than_the_synthesis_certificate():
    from hybrid_design.synthesis import solve_step_a

    lu = load_model("lu-skelton-5story")
    sp = standard_plant(build_plant(lu), np.zeros(10))
    a = solve_step_a(sp, 10.0)
    cl = closed_loop(sp, a.controller)
    P, bound = analysis_bound(cl, 10.0)
    assert bound <= a.h2_bound_sq * (1 + 1e-5)
    assert np.linalg.eigvalsh(P).min() > 0
    # the Riccati certificate is the minimal one: no larger than the SDP's, and it satisfies the LMI of docs/method.md
    # section 3 (checked here with numpy, -gamma1^2 I form)
    Pr, bound_r = riccati_bound(cl, 10.0)
    assert bound_r <= bound * (1 + 1e-6) and bound_r == pytest.approx(bound, rel=1e-4)
    B, C, D = cl.hinf
    L = np.block([[cl.A @ Pr + Pr @ cl.A.T, B, Pr @ C.T], [B.T, -np.eye(1), D.T], [C @ Pr, D, -100.0 * np.eye(9)]])
    assert np.linalg.eigvalsh(0.5 * (L + L.T)).max() < 0


def test_scaling_is_identity_on_the_paper_building_and_not_on_si():
    lu, si = load_model("lu-skelton-5story"), load_model("lab-5story-si")
    assert scaling_for(standard_plant(build_plant(lu), np.zeros(10))).identity
    s = scaling_for(standard_plant(build_plant(si), np.zeros(10)))
    assert not s.identity and np.all(s.su == 1024.0)  # forces in units of 1/weight (weight 1e-3 -> 2^10)


@pytest.mark.parametrize("r", [0, 6])
def test_modes_out_of_range_is_an_option_error_with_its_limit(si5, r):
    """The error says which option and the bound; each front end names the option its way."""
    from hybrid_design.engine_options import EngineOptionError

    with pytest.raises(EngineOptionError) as info:
        modal_plant(build_plant(si5), si5, np.zeros(10), r)
    err = info.value
    assert (err.option, err.limit) == ("reduced_order", si5.n_floors)
    assert str(err) == f"reduced_order: must be an integer in [1, 5] (modes kept), got {r}"
    assert err.phrase({"reduced_order": "--reduced-order R"}).startswith("--reduced-order R: must be")
