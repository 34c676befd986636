"""Sensor faults on the closed loop with a building that is not the design model (issue 18, item 3).

The lab building with every story's stiffness and damping perturbed (``hybrid_testbed.eval_perturbation``, up to
15 %) is simulated by exact discretisation (ZOH, scipy's ``expm``) under El Centro at the design PGA; the controller
core (limits and sensor checks derived from the *design* model, as the node does) closes the loop on its floor
forces.  Healthy, no sample is refused.  Each fault class injected at 4 s, in strong motion, is caught and the force
is zero within the documented time (docs/sensor_supervision.md): a stuck channel within ``stuck_time`` plus one
period, a frozen stream within ``frozen_time`` plus one period, a sign or scale fault within two
``consistency_window`` (plausibility may refuse the jump first: zero force either way), and it stays zero.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from active_controller.core import FAULT_REASONS, ControlCore
from active_controller.parameters import CONTROLLER_PARAMETERS
from active_controller.sensor_truth import FAULT_FROZEN_SENSORS, FAULT_INCONSISTENT_SENSORS, FAULT_STUCK_CHANNEL
from active_controller.supervision import derive_supervision
from active_controller.validation import PlantContext
from hybrid_common.constants import G_STD
from hybrid_common.model import load_model
from hybrid_common.plant import build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a
from hybrid_testbed.eval_perturbation import perturbed_model
from structure_sim.ground_motion import make_ground_motion

T = 0.002
PGA = 0.15 * G_STD
T_FAULT = 4.0
SETTINGS = {**{r.name: r.default for r in CONTROLLER_PARAMETERS}, "plausibility_pga": PGA}


@pytest.fixture(scope="module")
def loop() -> dict:
    design = load_model("lab-5story-si")
    p = np.zeros(len(design.devices))
    ctx = PlantContext(design, p)
    K = solve_step_a(ctx.sp, 50.0).controller
    true = perturbed_model(design, 1, 0.15, 0)
    sp = standard_plant(build_plant(true), p)
    assert not np.allclose(sp.A, ctx.sp.A)  # another building
    assert not sp.Dyu.any()
    n = sp.A.shape[0]
    B = np.hstack([sp.hinf.Bw[:, :1], sp.Bu])
    E = sla.expm(np.block([[sp.A, B], [np.zeros((B.shape[1], n + B.shape[1]))]]) * T)
    _gm, ag = make_ground_motion("el_centro", dt=T, duration=12.0, pga=PGA)
    return {"ctx": ctx, "K": K, "sp": sp, "Ad": E[:n, :n], "Bd": E[:n, n:], "ag": ag}


def _run(loop: dict, fault=None) -> tuple[ControlCore, list, np.ndarray]:  # noqa: ANN001
    """The closed loop; ``fault(k, y)`` changes the measured sample from T_FAULT on.  (core, results, peak drift)."""
    ctx, sp, Ad, Bd = loop["ctx"], loop["sp"], loop["Ad"], loop["Bd"]
    sup = derive_supervision(ctx, loop["K"], T, SETTINGS)
    core = ControlCore(ctx, loop["K"], T, limits=sup.limits)
    core.set_truth(sup.truth)
    names = ctx.model.sensor_names
    x = np.zeros(sp.A.shape[0])
    results = []
    k_fault = round(T_FAULT / T)
    for k, a in enumerate(loop["ag"]):
        y = sp.Cy @ x + sp.hinf.Dyw[:, 0] * (-a)
        if fault is not None and k >= k_fault:
            y = fault(k, y)
        r = core.on_sample(names, y, k * T, k * T)
        results.append(r)
        x = Ad @ x + Bd @ np.r_[-a, r.u]
    return core, results, x


def test_the_healthy_loop_refuses_nothing(loop: dict) -> None:
    core, results, _ = _run(loop)
    assert all(r.ok for r in results)
    assert sum(core.counts[r] for r in FAULT_REASONS) == 0, core.counts
    assert max(np.abs(r.u).max() for r in results) > 10.0  # it did control (N)


def _held(channels: list[int]):  # noqa: ANN202
    held: dict[int, float] = {}

    def fault(k: int, y: np.ndarray) -> np.ndarray:
        y = y.copy()
        for i in channels:
            held.setdefault(i, float(y[i]))
            y[i] = held[i]
        return y
    return fault


@pytest.mark.parametrize(("name", "fault", "kind", "bound_s"), [
    ("stuck floor_4.position", _held([3]), FAULT_STUCK_CHANNEL, SETTINGS["stuck_time"] + T),
    ("stuck floor_3.velocity", _held([6]), FAULT_STUCK_CHANNEL, SETTINGS["stuck_time"] + T),
    ("all frozen", _held(list(range(8))), FAULT_FROZEN_SENSORS, SETTINGS["frozen_time"] + T),
    ("floor_3.velocity sign", lambda k, y: y * np.r_[np.ones(6), -1.0, 1.0], FAULT_INCONSISTENT_SENSORS,
     2 * SETTINGS["consistency_window"]),
    ("floor_5.position gain 0.5", lambda k, y: y * np.r_[np.ones(4), 0.5, np.ones(3)], FAULT_INCONSISTENT_SENSORS,
     2 * SETTINGS["consistency_window"]),
])
def test_each_fault_class_gives_zero_force_within_the_documented_time(loop: dict, name: str, fault,  # noqa: ANN001
                                                                       kind: str, bound_s: float) -> None:
    core, results, _ = _run(loop, fault)
    k_fault = round(T_FAULT / T)
    assert all(r.ok for r in results[:k_fault]), name
    bound = k_fault + round(bound_s / T)
    first = next(k for k, r in enumerate(results) if not r.ok)
    assert first <= bound, (name, (first - k_fault) * T)
    assert core.counts[kind] > 0, (name, core.counts)
    # zero force from the bound on (a held or inconsistent channel stays caught while the building moves)
    after = results[bound:bound + round(2.0 / T)]
    assert all(not r.ok and not np.any(r.u) for r in after), (name, sum(r.ok for r in after))
