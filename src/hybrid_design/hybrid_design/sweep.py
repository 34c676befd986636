"""Trade-off curve: hybrid designs over a range of ``gamma1``, in parallel processes."""

from __future__ import annotations

from typing import Any

import numpy as np
from hybrid_common.model import BuildingModel
from hybrid_common.plant import build_plant

from .engine import check_sdp_size, default_p, min_reachable_gamma1
from .hybrid import design_hybrid
from .margins import design_margins
from .order import (
    DEFAULT_ORDER_BUDGET_S,
    DEFAULT_ORDER_TOL,
    check_order_options,
    parse_order,
    reference_order,
    resolve_default,
)
from .passive import gamma1_passive_min
from .redesign import RedesignError
from .reduction import modal_plant
from .results import DesignError, LogFn, ProgressFn
from .sizing import default_memory_limit
from .synthesis import SynthesisError


def _sweep_one(args: tuple[dict[str, Any], float, str, int, float, float, dict[str, Any]]) -> dict[str, Any]:
    """One point of the trade-off curve (runs in a worker process), with the design's margins at
    ``sample_rate`` (Hz); ``order``: ``reduced_order``, ``order_tol``, ``order_budget`` of the design."""
    from hybrid_common.model import model_from_dict

    model_data, gamma1, solver, max_iter, memory_limit, sample_rate, order = args
    model = model_from_dict(model_data)
    try:
        r = design_hybrid(model, gamma1, solver=solver, max_iter=max_iter, memory_limit=memory_limit, **order)
    except (DesignError, SynthesisError, RedesignError) as exc:  # one failed point does not stop the sweep
        return {"gamma1": gamma1, "error": str(exc)}
    v = r.verification
    return {"gamma1": gamma1, "energy_bound": r.energy_bound, "energy_true": v.energy_true,
            "hinf_true": v.hinf_true, "p": model.p_to_dict(r.p), "iterations": r.iterations,
            "converged": r.converged, "wall_s": r.wall_s, "reduced_order": r.extra["reduced_order"],
            "margins": design_margins(model, r.p, r.controller, gamma1, sample_rate)}


def sweep_gamma1(model: BuildingModel, gammas: list[float] | None = None, points: int = 8,
                 workers: int | None = None, solver: str = "CLARABEL", max_iter: int = 200,
                 progress: ProgressFn | None = None, scheduler: str = "local",
                 memory_limit: float | None = None, log: LogFn | None = None,
                 sample_rate: float | None = None, reduced_order: int | str | None = None,
                 order_tol: float = DEFAULT_ORDER_TOL, order_budget: float = DEFAULT_ORDER_BUDGET_S) -> dict[str, Any]:
    """Trade-off curve of control energy against ``gamma1`` (hybrid designs), one case per ``gamma1`` through
    :func:`hybrid_design.parallel.parallel_map` (Dask ``LocalCluster`` by default, ``serial``, or an address).

    Default range: from just above the tightest ``gamma1`` any controller reaches at ``p0`` (x 1.05) to the
    passive threshold ``gamma1_passive_min``, log-spaced.  Every point states its design's ``margins``
    (:func:`hybrid_design.margins.design_margins`) at ``sample_rate`` (Hz; default the model's testbed rate).

    ``reduced_order``, ``order_tol``, ``order_budget``: the order of every point's design, with the meaning of
    :mod:`hybrid_design.order` (``'auto'``: each point chooses its own and reports it).  At a reduced order the
    tightest reachable ``gamma1`` of the default range is that of the modal model (``R`` given, or for ``'auto'``
    the most modes within ``order_budget``), named ``gamma1_min_reachable_modes``.
    """
    from .parallel import parallel_map

    plant = build_plant(model)
    p0 = default_p(model)
    limit = default_memory_limit() if memory_limit is None else memory_limit
    check_order_options(order_tol, order_budget)
    spec, _ = resolve_default(parse_order(reduced_order), plant, model, p0, order_budget, limit)
    modes = reference_order(spec, plant, model, p0, order_budget, limit)
    check_sdp_size(plant, p0, limit, log, model=model, reduced_order=modes)
    g_ctrl = min_reachable_gamma1(plant if modes is None else modal_plant(plant, model, p0, modes), p0, solver)
    g_pass, p_pass = gamma1_passive_min(model)
    if gammas is None:
        lo_g = 1.05 * g_ctrl
        hi_g = max(g_pass, 1.5 * lo_g)
        gammas = [float(g) for g in np.geomspace(lo_g, hi_g, points)]
    for g in gammas:
        if not np.isfinite(g) or g <= 0:
            raise ValueError(f"gammas: every gamma1 must be a positive number, got {g!r}")
    rate = model.testbed_sample_rate if sample_rate is None else float(sample_rate)
    order = {"reduced_order": reduced_order, "order_tol": order_tol, "order_budget": order_budget}
    jobs = [(model.to_dict(), float(g), solver, max_iter, limit, rate, order) for g in gammas]
    rows = parallel_map(_sweep_one, jobs, scheduler, workers,
                        None if progress is None else (lambda _i, _n, row: progress(row)))
    return {"gamma1_min_reachable": g_ctrl, "gamma1_min_reachable_modes": "full" if modes is None else modes,
            "gamma1_passive_min": g_pass,
            "p_at_gamma1_passive_min": model.p_to_dict(p_pass), "points": rows}
