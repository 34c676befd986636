"""Passive design (``K = 0``): the smallest ``||T1||inf`` any ``p`` in the box reaches (``gamma1_passive_min``,
"when is control required") and the least device use that meets ``gamma1``."""

from __future__ import annotations

import math
import time

import numpy as np
from hybrid_common.model import BuildingModel
from hybrid_common.plant import Controller, DescriptorPlant, build_plant, standard_plant
from scipy import optimize

from .norms import hinf_norm, hinf_norm_sweep, is_stable
from .results import DesignError, DesignResult, history_entry
from .verification import verify_design


def passive_hinf(plant: DescriptorPlant, p: np.ndarray) -> float:
    """``||T1||inf`` of the passive design ``p`` (``K = 0``); inf when unstable."""
    sp = standard_plant(plant, p)
    A = sp.A
    if not is_stable(A):
        return math.inf
    return hinf_norm(A, sp.hinf.Bw, sp.hinf.Cz, sp.hinf.Dzw)[0]


def gamma1_passive_min(model: BuildingModel, starts: int = 6, seed: int = 0) -> tuple[float, np.ndarray]:
    """Smallest ``||T1||inf`` over the box with ``K = 0`` (local search from several starts, best kept).

    Bounded Powell search in box-normalised coordinates on ``log ||T1||inf``; the starts are the box
    corners ``lo``/``hi``, its centre and seeded random points.  Returns ``(value, p)``.
    """
    plant = build_plant(model)
    lo, hi = model.p_lower, model.p_upper
    width = np.where(hi > lo, hi - lo, 1.0)
    fixed = hi <= lo

    def to_p(s: np.ndarray) -> np.ndarray:
        return np.where(fixed, lo, lo + np.clip(s, 0.0, 1.0) * width)

    def f(s: np.ndarray) -> float:
        h = passive_hinf(plant, to_p(s))
        return math.log(h) if np.isfinite(h) else 1e3

    rng = np.random.default_rng(seed)
    x0s = [np.ones(len(lo)), np.full(len(lo), 0.5), np.zeros(len(lo))]
    x0s += [rng.uniform(size=len(lo)) for _ in range(max(0, starts - len(x0s)))]
    best = (math.inf, to_p(x0s[0]))
    bounds = [(0.0, 1.0)] * len(lo)
    for x0 in x0s[:starts]:
        r = optimize.minimize(f, x0, method="Powell", bounds=bounds, options={"xtol": 1e-4, "ftol": 1e-7,
                                                                              "maxfev": 4000})
        x = np.clip(r.x, 0.0, 1.0)
        val = passive_hinf(plant, to_p(x))
        # snap coordinates that ended within the search tolerance of a bound onto it, when that is no worse
        for i in range(len(x)):
            for edge in (0.0, 1.0):
                if 0 < abs(x[i] - edge) < 1e-3:
                    xs = x.copy()
                    xs[i] = edge
                    vs = passive_hinf(plant, to_p(xs))
                    if vs <= val:
                        x, val = xs, vs
        if val < best[0]:
            best = (val, to_p(x))
    return best


def design_passive(model: BuildingModel, gamma1: float, *, starts: int = 6) -> DesignResult:
    """Passive design (``K = 0``): ``gamma1_passive_min`` with its ``p``, and the least normalised device
    use ``sum (p_i - lo_i) / (hi_i - lo_i)`` that meets ``gamma1`` (bisection along the segment from the lower
    bounds to the minimiser, then SLSQP from there; a local result).

    When no ``p`` in the box meets ``gamma1`` the result carries ``meets_gamma1 = False`` and
    ``control_required = True``; its ``p`` is the one that attains ``gamma1_passive_min``.
    """
    t0 = time.perf_counter()
    plant = build_plant(model)
    lo, hi = model.p_lower, model.p_upper
    width = np.where(hi > lo, hi - lo, 1.0)
    gmin, p_min = gamma1_passive_min(model, starts=starts)
    sp_min = standard_plant(plant, p_min)
    g_sweep, _ = hinf_norm_sweep(sp_min.A, sp_min.hinf.Bw, sp_min.hinf.Cz, sp_min.hinf.Dzw)
    if abs(g_sweep - gmin) > 1e-3 * gmin:
        raise DesignError(f"passive threshold: Hamiltonian ||T1||inf {gmin:.6g} and frequency sweep {g_sweep:.6g} "
                          "disagree")
    p = p_min
    if gmin <= gamma1:
        # shrink the minimiser towards the lower bounds: smallest t with ||T1(lo + t (p_min - lo))||inf <= gamma1
        t_lo, t_hi = 0.0, 1.0
        for _ in range(40):
            t = 0.5 * (t_lo + t_hi)
            if passive_hinf(plant, lo + t * (p_min - lo)) <= gamma1:
                t_hi = t
            else:
                t_lo = t
        p = lo + t_hi * (p_min - lo)
        s0 = (p - lo) / width
        cons = [{"type": "ineq", "fun": lambda s: 1.0 - passive_hinf(plant, lo + s * width) / gamma1}]
        r = optimize.minimize(lambda s: float(np.sum(s)), s0, method="SLSQP", bounds=[(0, 1)] * len(lo),
                              constraints=cons, options={"maxiter": 200, "ftol": 1e-9})
        cand = lo + np.clip(r.x, 0, 1) * width
        if passive_hinf(plant, cand) <= gamma1 and np.sum((cand - lo) / width) < np.sum(s0):
            p = cand
    K = Controller.zero(len(model.control_floors), len(model.sensors))
    v = verify_design(plant, model, p, K, gamma1, 0.0)
    if not v.stable or not v.p_in_box:
        raise DesignError("passive design failed its own verification (unstable or outside the box)")
    extra = {"gamma1_passive_min": float(gmin), "p_at_gamma1_passive_min": model.p_to_dict(p_min),
             "control_required": bool(gmin > gamma1)}
    hist = [history_entry(0, p, 0.0, None, v, model, time.perf_counter() - t0, 1.0, True)]
    return DesignResult(model, "passive", gamma1, p, K, 0.0, v, 1, True, time.perf_counter() - t0, hist, extra)
