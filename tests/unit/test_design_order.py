"""The model order of the synthesis (issue 20): one meaning of every ``reduced_order`` value, the automatic
choice on small generated SI buildings (stops early where the higher modes barely matter, goes on where they
matter, stops on the budget), close modes kept in pairs; checked against full-order designs and a closed loop
built by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg as sla
from hybrid_common.model import model_from_dict
from hybrid_common.plant import build_plant
from hybrid_design.buildings import si_building
from hybrid_design.engine import design_active
from hybrid_design.engine_options import EngineOptionError
from hybrid_design.order import (
    CLOSE_MODE_GAP,
    OrderSpec,
    choose_order,
    parse_order,
    resolve_order,
    synthesis_sizes,
)
from independent import building_mdk, peak_gain, shear_building_loop

TOL = 0.005


@pytest.fixture(scope="module")
def si4():
    return model_from_dict(si_building(4))


@pytest.fixture(scope="module")
def si5():
    return model_from_dict(si_building(5))


def _true_energy(model, p, K) -> float:  # noqa: ANN001
    """``||T2||2^2`` of the full closed loop built by hand (tests/independent.py), ``z2 = w u``."""
    Acl, B, _, _ = shear_building_loop(model, p, K)
    n = model.n_floors
    Cy = np.zeros((len(model.sensors), 2 * n))
    for i, s in enumerate(model.sensors):
        Cy[i, s.floor - 1 + (n if s.quantity == "velocity" else 0)] = 1.0
    C2 = model.control_weight * np.hstack([K.Dc @ Cy, K.Cc])
    return float(np.trace(C2 @ sla.solve_continuous_lyapunov(Acl, -B @ B.T) @ C2.T))


@pytest.mark.parametrize(("value", "spec"), [
    (None, OrderSpec("default")), ("", OrderSpec("default")), ("auto", OrderSpec("auto")),
    ("FULL", OrderSpec("full")), (4, OrderSpec("modes", 4)), ("4", OrderSpec("modes", 4))])
def test_every_value_has_one_meaning(value, spec) -> None:  # noqa: ANN001
    assert parse_order(value) == spec


@pytest.mark.parametrize("value", [0, "0", -1, "four", 2.5, True])
def test_invalid_values_name_the_option_and_the_allowed_values(value) -> None:  # noqa: ANN001
    with pytest.raises(EngineOptionError) as info:
        parse_order(value)
    assert info.value.option == "reduced_order"
    assert "'auto', 'full' or a number of modes >= 1" in str(info.value)


def test_auto_stops_early_where_the_higher_modes_barely_matter(si5) -> None:
    """5 stories at gamma1 = 33: from 2 modes on the certified bound moves by < 0.01 %; the choice stops after
    the next order, well before 5 modes, and its bound is that of the full-order design within the tolerance."""
    gamma1 = 33.0
    r = design_active(si5, gamma1, reduced_order="auto")
    rep = r.extra["reduced_order"]
    assert rep["reason"] == "converged", rep
    assert [t["R"] for t in rep["tried"]] == [2, 3]
    assert rep["chosen"] in (2, 3) and r.controller.Ac.shape == (2 * rep["chosen"],) * 2
    assert r.energy_bound == min(t["bound"] for t in rep["tried"])
    assert rep["certified_bound"] == r.energy_bound and rep["modal_bound"] > 0
    full = design_active(si5, gamma1, reduced_order="full")
    assert full.extra["reduced_order"]["chosen"] == "full"
    assert abs(r.energy_bound - full.energy_bound) <= TOL * full.energy_bound
    # certified on the full model: the hand-built closed loop meets gamma1 and its energy is below the bound
    Acl, B, C, D = shear_building_loop(si5, r.p, r.controller)
    assert peak_gain(Acl, B, C, D) <= gamma1 * (1 + 1e-6)
    assert _true_energy(si5, r.p, r.controller) <= r.energy_bound * (1 + 1e-6)
    json.dumps(rep)  # the summary's block is plain data


def test_auto_goes_on_where_the_higher_modes_matter(si4) -> None:
    """4 stories at gamma1 = 29.35: each added mode still lowers the certified bound by ~1 % up to 3 modes; the
    choice goes on to every mode and lands within the tolerance of a 4-mode design computed here."""
    gamma1 = 29.35
    plant, p = build_plant(si4), np.zeros(len(si4.devices))
    choice = choose_order(plant, si4, p, gamma1, "CLARABEL", order_tol=TOL)
    tried = choice.report["tried"]
    assert [t["R"] for t in tried][:3] == [2, 3, 4], tried
    assert abs(tried[1]["bound"] - tried[0]["bound"]) > TOL * tried[0]["bound"]  # 3 modes still mattered
    assert choice.report["reason"] in ("converged", "all_modes")
    higher = design_active(si4, gamma1, p, reduced_order=4)
    assert choice.first is not None
    assert choice.first.h2_bound_sq <= higher.energy_bound * (1 + TOL)
    assert _true_energy(si4, p, choice.first.controller) <= choice.first.h2_bound_sq * (1 + 1e-6)


def test_a_budget_that_forbids_the_next_order_stops_with_that_reason(si4) -> None:
    plant, p = build_plant(si4), np.zeros(len(si4.devices))
    t2 = max(s.time_s for s in synthesis_sizes(plant, si4, p, 2))
    t3 = max(s.time_s for s in synthesis_sizes(plant, si4, p, 3))
    assert t3 > 1.01 * t2  # the estimate grows with the order
    choice = choose_order(plant, si4, p, 29.35, "CLARABEL", order_tol=TOL, order_budget=1.01 * t2)
    assert choice.report["reason"] == "budget", choice.report
    assert [t["R"] for t in choice.report["tried"]] == [2] and choice.modes == 2
    assert "3 modes not tried" in choice.report["detail"] and "order_budget" in choice.report["detail"]


def test_default_is_full_order_for_a_small_building_and_auto_over_the_budget(si5) -> None:
    plant, p = build_plant(si5), np.zeros(len(si5.devices))
    small = resolve_order(OrderSpec("default"), plant, si5, p, 33.0, "CLARABEL")
    assert small.modes is None and small.report["reason"] == "default_full"
    t_full = synthesis_sizes(plant, si5, p, None)[0].time_s
    big = resolve_order(OrderSpec("default"), plant, si5, p, 33.0, "CLARABEL", order_budget=0.5 * t_full)
    assert big.modes is not None and big.report["detail"].startswith("default: full-order Step A SDP")


def _tuned_top_floor_building(mass_ratio: float = 0.0005) -> dict:
    """4 stories whose light top floor is tuned to the first mode of the three below (a tuned mass): modes 1 and
    2 are a close pair."""
    data = si_building(4)
    below = model_from_dict(si_building(3))
    M, _, K = building_mdk(below, np.zeros(len(below.devices)))
    w1 = float(np.sqrt(sla.eigh(K, M, eigvals_only=True)[0]))
    m_top = mass_ratio * sum(f["mass"] for f in data["floors"][:3])
    data["floors"][3].update(mass=m_top, story_stiffness=m_top * w1**2, story_damping=1e-3 * m_top * w1)
    for d in data["devices"]:
        if d["story"] == 4:
            d["upper"] = data["floors"][3]["story_stiffness" if d["kind"] == "stiffness" else "story_damping"]
    return data


def test_close_modes_are_kept_in_pairs() -> None:
    model = model_from_dict(_tuned_top_floor_building())
    p = np.zeros(len(model.devices))
    M, _, K = building_mdk(model, p)
    w = np.sqrt(sla.eigh(K, M, eigvals_only=True))
    assert (w[1] - w[0]) / w[0] < CLOSE_MODE_GAP and (w[2] - w[1]) / w[1] > CLOSE_MODE_GAP
    choice = resolve_order(OrderSpec("modes", 1), build_plant(model), model, p, 1e3, "CLARABEL")
    assert choice.modes == 2 and choice.report["chosen"] == 2
    assert "close modes 1 and 2" in choice.notes[0]
