"""Design engine: the active mode (Step A at fixed ``p``) and the Step A services the other modes share.

The modes: ``active`` here; ``passive`` in :mod:`hybrid_design.passive`; ``hybrid`` (the iteration of
docs/method.md section 6) in :mod:`hybrid_design.hybrid`; ``sweep`` (the trade-off curve) in
:mod:`hybrid_design.sweep`.  Every design is verified independently of the SDP (:mod:`hybrid_design.verification`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import cvxpy as cp
import numpy as np
from hybrid_common.model import BuildingModel, check_p_in_box
from hybrid_common.plant import DescriptorPlant, build_plant, standard_plant

from .order import (
    DEFAULT_ORDER_BUDGET_S,
    DEFAULT_ORDER_TOL,
    OrderChoice,
    parse_order,
    resolve_order,
    small_numerics,
    synthesis_sizes,
    with_truncation,
)
from .results import DesignResult, InfeasibleGammaError, LogFn, history_entry
from .scaling import scaled_plant, scaling_for
from .sizing import SdpSize, check_fits, default_memory_limit, format_bytes, step_a_size_of
from .synthesis import STRICT_MARGIN, SynthesisError, solve_step_a, solver_options
from .verification import require_verified, verify_design


def min_reachable_gamma1(plant: DescriptorPlant, p: np.ndarray, solver: str = "CLARABEL") -> float:
    """Smallest H-infinity level any controller reaches at ``p`` (one SDP: the H-inf LMI with ``t = gamma^2``)."""
    sp = standard_plant(plant, p)
    sp = scaled_plant(sp, scaling_for(sp))  # w and z are not scaled: the reachable level is unchanged
    A, Bu, Cy = sp.A, sp.Bu, sp.Cy
    n, m, ny = A.shape[0], Bu.shape[1], Cy.shape[0]
    h = sp.hinf
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((n, n), symmetric=True)
    Ah, Bh, Ch = cp.Variable((n, n)), cp.Variable((n, ny)), cp.Variable((m, n))
    Dh = cp.Variable((m, ny)) if sp.case == "A5" else np.zeros((m, ny))
    t = cp.Variable()
    Av = cp.bmat([[A @ Y + Bu @ Ch, A + Bu @ Dh @ Cy], [Ah, X @ A + Bh @ Cy]])
    Bv = cp.vstack([h.Bw + Bu @ Dh @ h.Dyw, X @ h.Bw + Bh @ h.Dyw])
    Cv = cp.hstack([h.Cz @ Y + h.Dzu @ Ch, h.Cz + h.Dzu @ Dh @ Cy])
    Dv = h.Dzw + h.Dzu @ Dh @ h.Dyw
    nw, nz = h.Bw.shape[1], h.Cz.shape[0]
    L = cp.bmat([[Av + Av.T, Bv, Cv.T], [Bv.T, -np.eye(nw), Dv.T], [Cv, Dv, -t * np.eye(nz)]])
    Xm = cp.bmat([[Y, np.eye(n)], [np.eye(n), X]])
    prob = cp.Problem(cp.Minimize(t), [0.5 * (L + L.T) << -STRICT_MARGIN * np.eye(2 * n + nw + nz),
                                       0.5 * (Xm + Xm.T) >> STRICT_MARGIN * np.eye(2 * n)])
    prob.solve(solver=solver, **solver_options(solver, step_a_size_of(sp).kkt_dim))
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(f"min gamma1: solver {solver} returned status '{prob.status}'")
    gamma1_squared = t.value
    assert gamma1_squared is not None  # an optimal solve sets every variable
    return float(np.sqrt(max(float(gamma1_squared), 0.0)))


def _step_a_or_explain(plant: DescriptorPlant, p: np.ndarray, gamma1: float, solver: str):  # noqa: ANN202
    try:
        return solve_step_a(standard_plant(plant, p), gamma1, solver=solver)
    except SynthesisError as exc:
        try:
            gmin = min_reachable_gamma1(plant, p, solver)
        except SynthesisError:
            raise exc from None
        if gamma1 <= gmin * (1 + 1e-3):
            raise InfeasibleGammaError(
                f"gamma1 = {gamma1:g} is below what any controller reaches at this p: the smallest reachable "
                f"value is {gmin:.6g} (choose gamma1 > {gmin:.4g})", gmin) from None
        raise


def design_active(model: BuildingModel, gamma1: float, p: np.ndarray | None = None,
                  solver: str = "CLARABEL", *, memory_limit: float | None = None,
                  log: LogFn | None = None, reduced_order: int | str | None = None,
                  order_tol: float = DEFAULT_ORDER_TOL, order_budget: float = DEFAULT_ORDER_BUDGET_S) -> DesignResult:
    """Step A at fixed ``p`` (default: the bare structure ``p = 0`` clipped into the box) at the order
    ``reduced_order`` means (:mod:`hybrid_design.order`: ``'full'``, ``R`` modes, ``'auto'``, ``None`` = the default
    rule); a reduced-order design is checked and certified on the full model (:mod:`hybrid_design.reduction`)."""
    t0 = time.perf_counter()
    plant = build_plant(model)
    p = default_p(model) if p is None else np.asarray(p, dtype=float)
    check_p_in_box(model, p)
    choice = choose_synthesis_order(plant, model, p, gamma1, solver, reduced_order, order_tol, order_budget,
                                    memory_limit, log)
    size = check_sdp_size(plant, p, memory_limit, log, model=model, reduced_order=choice.modes)
    with small_numerics(choice.modes):
        a = choice.first if choice.first is not None else step_a_function(plant, model, gamma1, solver,
                                                                           choice.modes)(p, True)
        v = require_verified(verify_design(plant, model, p, a.controller, gamma1, a.h2_bound_sq), "active design")
    report = with_truncation(choice, a, order_tol)
    hist = [history_entry(0, p, a.h2_bound_sq, None, v, model, time.perf_counter() - t0, 1.0, True)]
    extra: dict[str, Any] = {"sdp_size": size.as_dict(), "reduced_order": report}
    if choice.notes:
        extra["notes"] = list(choice.notes)
    return DesignResult(model, "active", gamma1, p, a.controller, a.h2_bound_sq, v, 1, True,
                        time.perf_counter() - t0, hist, extra)


def choose_synthesis_order(plant: DescriptorPlant, model: BuildingModel, p: np.ndarray, gamma1: float, solver: str,
                           reduced_order: int | str | None, order_tol: float, order_budget: float,
                           memory_limit: float | None, log: LogFn | None) -> OrderChoice:
    """:func:`hybrid_design.order.resolve_order` of a front end's ``reduced_order`` value (one meaning for all)."""
    return resolve_order(parse_order(reduced_order), plant, model, p, gamma1, solver, order_tol=order_tol,
                         order_budget=order_budget, memory_limit=memory_limit, log=log)


def default_p(model: BuildingModel) -> np.ndarray:
    """The bare structure: no added device value (``0`` clipped into each box)."""
    return model.p_from_dict({})


def check_sdp_size(plant: DescriptorPlant, p: np.ndarray, memory_limit: float | None, log: LogFn | None,
                   what: str = "Step A SDP", model: BuildingModel | None = None,
                   reduced_order: int | None = None) -> SdpSize:
    """Estimate the SDPs before building them; refuse over the memory limit, else say the estimates.  Returns the
    largest one."""
    limit = default_memory_limit() if memory_limit is None else memory_limit
    if reduced_order is None:
        sizes = [step_a_size_of(standard_plant(plant, p), what)]
    else:
        if model is None:
            raise ValueError("check_sdp_size: reduced_order needs the model (its modes)")
        sizes = synthesis_sizes(plant, model, p, reduced_order, what)
        if len(sizes) == 1 and log:
            log("full-model certificate: stabilising solution of a Riccati equation (no SDP)")
    for size in sizes:
        check_fits(size, memory_limit)
        if log:
            log(f"{size.describe()} (limit {format_bytes(limit)})")
    return max(sizes, key=lambda z: z.memory_bytes)


def step_a_function(plant: DescriptorPlant, model: BuildingModel, gamma1: float, solver: str,
                    reduced_order: int | None) -> Callable[[np.ndarray, bool], Any]:
    """Step A at ``p`` (``explain``: name the smallest reachable gamma1 on failure), full or reduced order."""
    def step_a(p: np.ndarray, explain: bool) -> Any:  # noqa: ANN401
        if reduced_order is not None:
            from .reduction import solve_step_a_reduced

            return solve_step_a_reduced(plant, model, p, gamma1, reduced_order, solver)
        if explain:
            return _step_a_or_explain(plant, p, gamma1, solver)
        return solve_step_a(standard_plant(plant, p), gamma1, solver=solver)
    return step_a
