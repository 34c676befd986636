"""Design engine: active, passive, hybrid and sweep modes, each design verified independently of the SDP.

* ``active``: Step A at fixed ``p``.
* ``passive``: ``K = 0``; the smallest ``||T1||inf`` any ``p`` in the box reaches (``gamma1_passive_min``,
  "when is control required") and the least device use that meets ``gamma1``.
* ``hybrid``: the iteration of docs/method.md section 6 with an accelerated step (see :func:`design_hybrid`).
* ``sweep``: hybrid designs over a range of ``gamma1`` (the trade-off curve), in parallel processes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
from hybrid_common.model import BuildingModel, check_p_in_box
from hybrid_common.plant import Controller, DescriptorPlant, build_plant, closed_loop, standard_plant
from scipy import optimize

from .iteration import Candidate, eta_seconds, gain_note, hybrid_gain, projected_gain
from .norms import h2_norm_squared, hinf_norm, hinf_norm_sweep, is_stable
from .redesign import RedesignError, solve_step_b
from .scaling import scaled_plant, scaling_for
from .sizing import SdpSize, analysis_size, check_fits, default_memory_limit, format_bytes, step_a_size_of
from .synthesis import STRICT_MARGIN, SynthesisError, solve_step_a, solver_options

MODES = ("active", "passive", "hybrid", "sweep")


class DesignError(RuntimeError):
    """A design could not be computed or failed its own verification."""


class InfeasibleGammaError(DesignError):
    """``gamma1`` is below what any controller reaches; ``gamma1_min`` says what is reachable."""

    def __init__(self, message: str, gamma1_min: float) -> None:
        super().__init__(message)
        self.gamma1_min = gamma1_min


@dataclass
class Verification:
    """Independent checks of a design (no SDP involved)."""

    stable: bool
    max_real_eig: float
    hinf_true: float
    hinf_peak_rad_s: float
    energy_true: float
    energy_bound: float | None
    p_in_box: bool
    meets_gamma1: bool
    bound_above_true: bool

    @property
    def ok(self) -> bool:
        return self.stable and self.p_in_box and self.meets_gamma1 and self.bound_above_true


@dataclass
class DesignResult:
    """Outcome of one design run (all energies are squared H2 norms, ``||.||_2^2``)."""

    model: BuildingModel
    mode: str
    gamma1: float
    p: np.ndarray
    controller: Controller
    energy_bound: float | None
    verification: Verification
    iterations: int
    converged: bool
    wall_s: float
    history: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)


def verify_design(plant: DescriptorPlant, model: BuildingModel, p: np.ndarray, K: Controller, gamma1: float,
                  energy_bound: float | None, rtol: float = 1e-6) -> Verification:
    """Closed-loop stability, true ``||T1||inf`` (Hamiltonian), true ``||T2||2^2`` (Lyapunov), bound, box."""
    try:
        check_p_in_box(model, p)
        in_box = True
    except ValueError:
        in_box = False
    cl = closed_loop(standard_plant(plant, p), K)
    eig = np.linalg.eigvals(cl.A)
    max_re = float(eig.real.max())
    stable = is_stable(cl.A)
    if stable:
        hinf, w = hinf_norm(cl.A, *cl.hinf)
        energy = h2_norm_squared(cl.A, *cl.h2)
    else:
        hinf, w, energy = math.inf, float("nan"), math.inf
    bound_ok = energy_bound is None or energy <= energy_bound * (1 + 1e-5) + 1e-9
    return Verification(stable, max_re, float(hinf), float(w), float(energy), energy_bound, in_box,
                        bool(hinf <= gamma1 * (1 + rtol)), bool(bound_ok))


def _checked(v: Verification, what: str) -> Verification:
    if not v.ok:
        reasons = []
        if not v.stable:
            reasons.append(f"closed loop unstable (max Re eig {v.max_real_eig:.3g})")
        if not v.meets_gamma1:
            reasons.append(f"true ||T1||inf = {v.hinf_true:.6g} exceeds gamma1")
        if not v.bound_above_true:
            reasons.append(f"true energy {v.energy_true:.6g} above the bound {v.energy_bound:.6g}")
        if not v.p_in_box:
            reasons.append("p outside its box")
        raise DesignError(f"{what} failed its own verification: " + "; ".join(reasons))
    return v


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
    return float(np.sqrt(max(t.value, 0.0)))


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
                  log: LogFn | None = None, reduced_order: int | None = None) -> DesignResult:
    """Step A at fixed ``p`` (default: the bare structure ``p = 0`` clipped into the box); ``reduced_order = r``:
    synthesis on ``r`` modes, checked and certified on the full model (:mod:`hybrid_design.reduction`)."""
    t0 = time.perf_counter()
    plant = build_plant(model)
    p = _default_p(model) if p is None else np.asarray(p, dtype=float)
    check_p_in_box(model, p)
    size = _size_check(plant, p, memory_limit, log, model=model, reduced_order=reduced_order)
    a = _step_a_fn(plant, model, gamma1, solver, reduced_order)(p, True)
    v = _checked(verify_design(plant, model, p, a.controller, gamma1, a.h2_bound_sq), "active design")
    hist = [_hist_entry(0, p, a.h2_bound_sq, None, v, model, time.perf_counter() - t0, 1.0, True)]
    return DesignResult(model, "active", gamma1, p, a.controller, a.h2_bound_sq, v, 1, True,
                        time.perf_counter() - t0, hist, {"sdp_size": size.as_dict(), "reduced_order": reduced_order})


def _default_p(model: BuildingModel) -> np.ndarray:
    """The bare structure: no added device value (``0`` clipped into each box)."""
    return model.p_from_dict({})


def _hist_entry(k: int, p: np.ndarray, bound: float, gh: float | None, v: Verification, model: BuildingModel,
                dt: float, alpha: float, accepted: bool) -> dict[str, Any]:
    return {"iteration": k, "energy_bound": float(bound), "energy_bound_redesign": None if gh is None else float(gh),
            "energy_true": v.energy_true, "hinf_true": v.hinf_true, "p": model.p_to_dict(p),
            "step_scale": float(alpha), "accepted": bool(accepted), "time_s": float(dt)}


ProgressFn = Callable[[dict[str, Any]], None]
LogFn = Callable[[str], None]


def _size_check(plant: DescriptorPlant, p: np.ndarray, memory_limit: float | None, log: LogFn | None,
                what: str = "Step A SDP", model: BuildingModel | None = None,
                reduced_order: int | None = None) -> SdpSize:
    """Estimate the SDPs before building them; refuse over the memory limit, else say the estimates.  Returns the
    largest one."""
    limit = default_memory_limit() if memory_limit is None else memory_limit
    sp = standard_plant(plant, p)
    if reduced_order is None:
        sizes = [step_a_size_of(sp, what)]
    else:
        from .reduction import modal_plant

        sp_r = standard_plant(modal_plant(plant, model, p, reduced_order), p)
        h, t = sp.hinf, sp.h2
        shared = t.Bw.shape == h.Bw.shape and np.array_equal(t.Bw, h.Bw)
        sizes = [step_a_size_of(sp_r, f"{what} on {reduced_order} modes")]
        if shared:
            if log:
                log("full-model certificate: stabilising solution of a Riccati equation (no SDP)")
        else:
            sizes.append(analysis_size(sp.A.shape[0] + 2 * reduced_order, h.Bw.shape[1], h.Cz.shape[0],
                                       t.Cz.shape[0], t.Bw.shape[1], "full-model analysis SDP"))
    for size in sizes:
        check_fits(size, memory_limit)
        if log:
            log(f"{size.describe()} (limit {format_bytes(limit)})")
    return max(sizes, key=lambda z: z.memory_bytes)


def _step_a_fn(plant: DescriptorPlant, model: BuildingModel, gamma1: float, solver: str,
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


def design_hybrid(model: BuildingModel, gamma1: float, p0: np.ndarray | None = None, *,
                  solver: str = "CLARABEL", max_iter: int = 200, accelerate: bool = True,
                  rtol: float = 1e-4, window: int = 4, max_scale: float = 4096.0,
                  progress: ProgressFn | None = None, memory_limit: float | None = None,
                  log: LogFn | None = None, gain_threshold: float = 0.01,
                  reduced_order: int | None = None) -> DesignResult:
    """The hybrid iteration (docs/method.md section 6), accelerated, with a bound that never rises.

    Each iteration solves the Step B QP from the current design ``(p^k, K^k, P^k)``, which gives a direction
    ``dp`` and the guaranteed value ``gamma_h^k`` of the plain step.  With ``accelerate`` the step ``p^k + s dp``
    (projected on the box) with a growing scale ``s`` is tried first and kept when Step A there beats
    ``gamma_h^k``; otherwise the plain step ``s = 1`` is taken: the better of Step A at ``p^k + dp`` and the Step B
    design there.  Every candidate is verified on the full model before it is accepted and accepted only if its
    bound is lower (:mod:`hybrid_design.iteration`); rejected candidates are recorded in the history.

    Stopping rule: the QP finds no descent (``dp = 0``); or the relative decrease of the bound over the last
    ``window`` iterations is below ``rtol`` and the next step changes ``p`` by less than ``rtol`` of the box width;
    or (``gain_threshold > 0``) the projected total gain against the start stays below ``gain_threshold``
    (``stop_reason: no_gain``); or Step A cannot beat the Step B design (``solver_accuracy``); or ``max_iter``.

    ``reduced_order = r``: every Step A is the reduced-order synthesis of :mod:`hybrid_design.reduction` (``r``
    modes), certified on the full model; Step B and the verification run on the full model as always.
    """
    t_start = time.perf_counter()
    plant = build_plant(model)
    lo, hi = model.p_lower, model.p_upper
    width = np.where(hi > lo, hi - lo, 1.0)
    p = _default_p(model) if p0 is None else np.asarray(p0, dtype=float)
    check_p_in_box(model, p)
    size = _size_check(plant, p, memory_limit, log, model=model, reduced_order=reduced_order)
    step_a = _step_a_fn(plant, model, gamma1, solver, reduced_order)
    say = log or (lambda _m: None)
    t_it = time.perf_counter()
    a = step_a(p, True)
    v = _checked(verify_design(plant, model, p, a.controller, gamma1, a.h2_bound_sq), "hybrid design at the start p")
    cur = Candidate(p, a.controller, a.P, a.h2_bound_sq, v, "step_a")
    start_bound, start_energy = cur.bound, v.energy_true
    history: list[dict[str, Any]] = []
    bounds = [cur.bound]
    scale = 2.0
    converged = False
    stop_reason = "max_iter"
    notes: list[str] = []
    n_sdp = 1
    plain_streak = 0
    it_times: list[float] = []

    def reject(k: int, kind: str, p_c: np.ndarray, bound: float | None, vc: Verification | None,
               alpha: float, reason: str) -> None:
        e = {"iteration": k, "kind": kind, "accepted": False, "reason": reason, "p": model.p_to_dict(p_c),
             "energy_bound": None if bound is None else float(bound), "step_scale": float(alpha),
             "energy_true": None if vc is None else vc.energy_true, "hinf_true": None if vc is None else vc.hinf_true}
        history.append(e)
        say(f"it {k:3d}  rejected {kind} step x{alpha:g}: {reason}")

    def candidate(p_c: np.ndarray, K: Controller, P: np.ndarray, bound: float, source: str) -> Candidate:
        return Candidate(p_c, K, P, bound, verify_design(plant, model, p_c, K, gamma1, bound), source)

    for k in range(max_iter):
        try:
            b = solve_step_b(plant, cur.p, cur.controller, cur.P, lo, hi, solver=solver)
        except RedesignError as exc:
            raise DesignError(f"hybrid iteration {k}: {exc}") from None
        if k == 0 and b.free_directions == 0:
            notes.append("no passive parameter can take over any part of the controller (the system-equivalent "
                         "class is {p0}: e.g. case A6 with noisy sensors, or devices acting only on unmeasured "
                         "signals), so the hybrid design equals the active design at p0")
        so_far, projected = projected_gain(start_bound, bounds, b.h2_bound_sq)
        per_it = float(np.mean(it_times[-3:])) if it_times else 0.0
        eta = eta_seconds(bounds, b.h2_bound_sq, rtol, window, per_it, max_iter - k)
        entry = _hist_entry(k, cur.p, cur.bound, b.h2_bound_sq, cur.verification, model, time.perf_counter() - t_it,
                            scale if accelerate else 1.0, True)
        entry.update(kind="iterate", source=cur.source, eta_s=eta, sdp_solves=n_sdp,
                     elapsed_s=time.perf_counter() - t_start)
        history.append(entry)
        if progress:
            progress(entry)
        if k > 0:
            it_times.append(time.perf_counter() - t_it)
        t_it = time.perf_counter()
        step_rel = float(np.max(np.abs(b.dp) / width))
        gap = cur.bound - b.h2_bound_sq
        if step_rel <= 1e-9 or gap <= 1e-12 * max(1.0, cur.bound):
            converged, stop_reason = True, "no_descent"
            break
        if len(bounds) > window:
            old = bounds[-1 - window]
            if (old - bounds[-1]) <= rtol * abs(old) and step_rel * scale <= rtol:
                converged, stop_reason = True, "stalled"
                break
        # judge the gain only once acceleration no longer helps (two plain steps in a row: like with like)
        if gain_threshold > 0 and plain_streak >= 2 and projected is not None and projected < gain_threshold:
            stop_reason = "no_gain"
            notes.append(f"stopped early at iteration {k}: the bound fell by {100 * so_far:.3g} % so far and the "
                         f"decrease shrinks geometrically; projected total {100 * projected:.3g} % < threshold "
                         f"{100 * gain_threshold:.3g} %")
            break
        nxt: Candidate | None = None
        plain = False
        if accelerate and scale > 1.0:
            p_try = np.clip(cur.p + scale * b.dp, lo, hi)
            try:
                a_try = step_a(p_try, False)
                n_sdp += 1
                c_try = candidate(p_try, a_try.controller, a_try.P, a_try.h2_bound_sq, "step_a")
                if not c_try.verification.ok:
                    reject(k, "accelerated", p_try, c_try.bound, c_try.verification, scale,
                           "failed verification on the full model")
                elif c_try.bound >= b.h2_bound_sq:
                    reject(k, "accelerated", p_try, c_try.bound, c_try.verification, scale,
                           f"bound {c_try.bound:.6g} not below the plain step's guaranteed {b.h2_bound_sq:.6g}")
                else:
                    nxt = c_try
                    scale = min(2.0 * scale, max_scale)
            except SynthesisError as exc:
                n_sdp += 1
                reject(k, "accelerated", p_try, None, None, scale, f"Step A failed: {exc}")
            if nxt is None:
                scale = max(1.0, scale / 4.0)
        if nxt is None:
            plain = True
            p_new = np.clip(cur.p + b.dp, lo, hi)
            c_b = candidate(p_new, b.controller, cur.P, b.h2_bound_sq, "step_b")
            try:
                a_new = step_a(p_new, True)
                n_sdp += 1
                c_a = candidate(p_new, a_new.controller, a_new.P, a_new.h2_bound_sq, "step_a")
            except SynthesisError as exc:
                n_sdp += 1
                c_a = None
                reject(k, "plain", p_new, None, None, 1.0, f"Step A failed: {exc}")
            if c_a is not None and c_a.verification.ok and c_a.bound <= c_b.bound:
                nxt = c_a
            else:
                if c_a is not None:
                    why = ("failed verification on the full model" if not c_a.verification.ok else
                           f"bound {c_a.bound:.6g} above the {c_b.bound:.6g} the redesigned controller already "
                           f"certifies at this p (+{(c_a.bound - c_b.bound) / c_b.bound:.2g} relative)")
                    reject(k, "plain", p_new, c_a.bound, c_a.verification, 1.0, f"Step A {why}")
                if c_b.verification.ok and c_b.bound < cur.bound:
                    nxt = c_b
                    if c_a is not None and c_a.verification.ok:
                        notes.append(f"iteration {k}: Step A at the new p returned the bound {c_a.bound:.6g}, above "
                                     f"the {c_b.bound:.6g} the redesigned controller certifies there: the SDP "
                                     "solver's accuracy, not the method, limits progress (kept the redesigned "
                                     "controller)")
                else:
                    reject(k, "redesign", p_new, c_b.bound, c_b.verification, 1.0,
                           "the redesigned controller failed verification on the full model")
            if accelerate and scale == 1.0:
                scale = 2.0
        if nxt is None:
            stop_reason = "solver_accuracy"
            notes.append(f"stopped at iteration {k}: no candidate could be verified with a lower bound; the solver's "
                         "accuracy limits progress")
            break
        if nxt.bound > cur.bound:  # cannot happen by the acceptance rules above; guard the invariant
            raise DesignError(f"hybrid iteration {k}: accepted bound {nxt.bound:.6g} above {cur.bound:.6g}")
        limited_by_solver = nxt.source == "step_b"
        plain_streak = plain_streak + 1 if plain else 0
        cur = nxt
        bounds.append(cur.bound)
        if limited_by_solver:
            # the next QP starts from the same P in the same class: it finds nothing new, stop here
            try:
                b2 = solve_step_b(plant, cur.p, cur.controller, cur.P, lo, hi, solver=solver)
            except RedesignError as exc:
                raise DesignError(f"hybrid iteration {k + 1}: {exc}") from None
            e2 = _hist_entry(k + 1, cur.p, cur.bound, b2.h2_bound_sq, cur.verification, model,
                             time.perf_counter() - t_it, 1.0, True)
            e2.update(kind="iterate", source=cur.source, eta_s=0.0, sdp_solves=n_sdp,
                      elapsed_s=time.perf_counter() - t_start)
            history.append(e2)
            if progress:
                progress(e2)
            stop_reason = "solver_accuracy"
            break
    v = _checked(cur.verification, "hybrid design")
    gain = hybrid_gain(start_bound, start_energy, cur.bound, v.energy_true, gain_threshold)
    if gain_threshold > 0 and gain["below_threshold"]:
        notes.append(gain_note(gain))
    n_acc = sum(1 for e in history if e.get("accepted"))
    extra: dict[str, Any] = {"hybrid_gain": gain, "stop_reason": stop_reason, "sdp_solves": n_sdp,
                             "sdp_size": size.as_dict(), "rejected_steps": len(history) - n_acc,
                             "reduced_order": reduced_order}
    if notes:
        extra["notes"] = notes
    return DesignResult(model, "hybrid", gamma1, cur.p, cur.controller, cur.bound, v, n_acc, converged,
                        time.perf_counter() - t_start, history, extra)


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
    hist = [_hist_entry(0, p, 0.0, None, v, model, time.perf_counter() - t0, 1.0, True)]
    return DesignResult(model, "passive", gamma1, p, K, 0.0, v, 1, True, time.perf_counter() - t0, hist, extra)


def _sweep_one(args: tuple[dict[str, Any], float, str, int, float]) -> dict[str, Any]:
    """One point of the trade-off curve (runs in a worker process)."""
    from hybrid_common.model import model_from_dict

    model_data, gamma1, solver, max_iter, memory_limit = args
    model = model_from_dict(model_data)
    try:
        r = design_hybrid(model, gamma1, solver=solver, max_iter=max_iter, memory_limit=memory_limit)
    except (DesignError, SynthesisError, RedesignError) as exc:  # one failed point does not stop the sweep
        return {"gamma1": gamma1, "error": str(exc)}
    v = r.verification
    return {"gamma1": gamma1, "energy_bound": r.energy_bound, "energy_true": v.energy_true,
            "hinf_true": v.hinf_true, "p": model.p_to_dict(r.p), "iterations": r.iterations,
            "converged": r.converged, "wall_s": r.wall_s}


def sweep_gamma1(model: BuildingModel, gammas: list[float] | None = None, points: int = 8,
                 workers: int | None = None, solver: str = "CLARABEL", max_iter: int = 200,
                 progress: ProgressFn | None = None, scheduler: str = "local",
                 memory_limit: float | None = None, log: LogFn | None = None) -> dict[str, Any]:
    """Trade-off curve of control energy against ``gamma1`` (hybrid designs), one case per ``gamma1`` through
    :func:`hybrid_design.parallel.parallel_map` (Dask ``LocalCluster`` by default, ``serial``, or an address).

    Default range: from just above the tightest ``gamma1`` any controller reaches at ``p0`` (x 1.05) to the
    passive threshold ``gamma1_passive_min``, log-spaced.
    """
    from .parallel import parallel_map

    plant = build_plant(model)
    p0 = _default_p(model)
    limit = default_memory_limit() if memory_limit is None else memory_limit
    _size_check(plant, p0, limit, log)
    g_ctrl = min_reachable_gamma1(plant, p0, solver)
    g_pass, p_pass = gamma1_passive_min(model)
    if gammas is None:
        lo_g = 1.05 * g_ctrl
        hi_g = max(g_pass, 1.5 * lo_g)
        gammas = [float(g) for g in np.geomspace(lo_g, hi_g, points)]
    for g in gammas:
        if not np.isfinite(g) or g <= 0:
            raise ValueError(f"gammas: every gamma1 must be a positive number, got {g!r}")
    jobs = [(model.to_dict(), float(g), solver, max_iter, limit) for g in gammas]
    rows = parallel_map(_sweep_one, jobs, scheduler, workers,
                        None if progress is None else (lambda _i, _n, row: progress(row)))
    return {"gamma1_min_reachable": g_ctrl, "gamma1_passive_min": g_pass,
            "p_at_gamma1_passive_min": model.p_to_dict(p_pass), "points": rows}
