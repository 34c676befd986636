"""The hybrid design: the iteration of docs/method.md section 6 (Step B QP, then Step A), accelerated, with a bound
that never rises (:class:`HybridIteration`, run by :func:`design_hybrid`)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from hybrid_common.model import BuildingModel, check_p_in_box
from hybrid_common.plant import Controller, build_plant

from .engine import check_sdp_size, choose_synthesis_order, default_p, step_a_function
from .iteration import Candidate, eta_seconds, gain_note, hybrid_gain, projected_gain
from .order import DEFAULT_ORDER_BUDGET_S, DEFAULT_ORDER_TOL, small_numerics, with_truncation
from .redesign import RedesignError, StepBResult, solve_step_b
from .results import DesignError, DesignResult, LogFn, ProgressFn, history_entry
from .synthesis import SynthesisError
from .verification import Verification, require_verified, verify_design


class HybridIteration:
    """One run of the hybrid iteration; the arguments are those of :func:`design_hybrid`.

    :meth:`run` starts from Step A at ``p0`` and repeats :meth:`_iterate` (redesign, record, stopping rule,
    accelerated step, plain step, acceptance) until a stopping rule holds or ``max_iter`` iterations are done.
    """

    def __init__(self, model: BuildingModel, gamma1: float, p0: np.ndarray | None = None, *,
                 solver: str = "CLARABEL", max_iter: int = 200, accelerate: bool = True,
                 rtol: float = 1e-4, window: int = 4, max_scale: float = 4096.0,
                 progress: ProgressFn | None = None, memory_limit: float | None = None,
                 log: LogFn | None = None, gain_threshold: float = 0.01,
                 reduced_order: int | str | None = None, order_tol: float = DEFAULT_ORDER_TOL,
                 order_budget: float = DEFAULT_ORDER_BUDGET_S) -> None:
        self.model, self.gamma1, self.p0 = model, gamma1, p0
        self.order_tol, self.order_budget = order_tol, order_budget
        self.solver, self.max_iter, self.accelerate = solver, max_iter, accelerate
        self.rtol, self.window, self.max_scale = rtol, window, max_scale
        self.progress, self.memory_limit, self.log = progress, memory_limit, log
        self.gain_threshold, self.reduced_order = gain_threshold, reduced_order

    # --- the run --------------------------------------------------------------------------------

    def run(self) -> DesignResult:
        """The verified hybrid design (see :func:`design_hybrid`)."""
        self._start()
        with small_numerics(self.modes):
            for k in range(self.max_iter):
                if self._iterate(k):
                    break
            return self._result()

    def _start(self) -> None:
        """Step A at the start ``p`` (verified), and the empty bookkeeping of the iteration."""
        model = self.model
        self.started_at = time.perf_counter()
        self.plant = build_plant(model)
        self.lower, self.upper = model.p_lower, model.p_upper
        self.box_width = np.where(self.upper > self.lower, self.upper - self.lower, 1.0)
        p = default_p(model) if self.p0 is None else np.asarray(self.p0, dtype=float)
        check_p_in_box(model, p)
        choice = choose_synthesis_order(self.plant, model, p, self.gamma1, self.solver, self.reduced_order,
                                        self.order_tol, self.order_budget, self.memory_limit, self.log)
        self.sdp_size = check_sdp_size(self.plant, p, self.memory_limit, self.log, model=model,
                                       reduced_order=choice.modes)
        self.step_a = step_a_function(self.plant, model, self.gamma1, self.solver, choice.modes)
        self.say = self.log or (lambda _m: None)
        self.iteration_started_at = time.perf_counter()
        self.modes = choice.modes
        with small_numerics(self.modes):
            first = choice.first if choice.first is not None else self.step_a(p, True)
            verified = require_verified(verify_design(self.plant, model, p, first.controller, self.gamma1,
                                                      first.h2_bound_sq), "hybrid design at the start p")
        self.order_report = with_truncation(choice, first, self.order_tol)
        self.current = Candidate(p, first.controller, first.P, first.h2_bound_sq, verified, "step_a")
        self.start_bound, self.start_energy = self.current.bound, verified.energy_true
        self.history: list[dict[str, Any]] = []
        self.bounds = [self.current.bound]  # accepted bounds, in order
        self.scale = 2.0  # scale of the accelerated step
        self.converged = False
        self.stop_reason = "max_iter"
        self.notes: list[str] = list(choice.notes)
        self.sdp_solves = 1
        self.plain_streak = 0  # plain steps in a row
        self.iteration_times: list[float] = []  # s

    def _iterate(self, k: int) -> bool:
        """Iteration ``k``; True when the iteration stops."""
        redesign = self._redesign(k)
        if k == 0 and redesign.free_directions == 0:
            self.notes.append("no passive parameter can take over any part of the controller (the system-equivalent "
                              "class is {p0}: e.g. case A6 with noisy sensors, or devices acting only on unmeasured "
                              "signals), so the hybrid design equals the active design at p0")
        gain_so_far, projected_gain_total = projected_gain(self.start_bound, self.bounds, redesign.h2_bound_sq)
        self._record_iterate(k, redesign)
        if self._stops_before_step(k, redesign, gain_so_far, projected_gain_total):
            return True
        accepted: Candidate | None = None
        if self.accelerate and self.scale > 1.0:
            accepted = self._accelerated_step(k, redesign)
        plain = accepted is None
        if plain:
            accepted = self._plain_step(k, redesign)
        if accepted is None:
            self.stop_reason = "solver_accuracy"
            self.notes.append(f"stopped at iteration {k}: no candidate could be verified with a lower bound; the "
                              "solver's accuracy limits progress")
            return True
        return self._accept(k, accepted, plain)

    # --- the steps ------------------------------------------------------------------------------

    def _redesign(self, k: int) -> StepBResult:
        """Step B (the QP) from the current design: direction ``dp`` and the guaranteed bound of the plain step."""
        cur = self.current
        try:
            return solve_step_b(self.plant, cur.p, cur.controller, cur.P, self.lower, self.upper, solver=self.solver)
        except RedesignError as exc:
            raise DesignError(f"hybrid iteration {k}: {exc}") from None

    def _record_iterate(self, k: int, redesign: StepBResult) -> None:
        """History row (and progress report) of the current design at iteration ``k``."""
        cur = self.current
        per_iteration = float(np.mean(self.iteration_times[-3:])) if self.iteration_times else 0.0
        eta = eta_seconds(self.bounds, redesign.h2_bound_sq, self.rtol, self.window, per_iteration,
                          self.max_iter - k)
        entry = history_entry(k, cur.p, cur.bound, redesign.h2_bound_sq, cur.verification, self.model,
                              time.perf_counter() - self.iteration_started_at,
                              self.scale if self.accelerate else 1.0, True)
        entry.update(kind="iterate", source=cur.source, eta_s=eta, sdp_solves=self.sdp_solves,
                     elapsed_s=time.perf_counter() - self.started_at)
        self.history.append(entry)
        if self.progress:
            self.progress(entry)
        if k > 0:
            self.iteration_times.append(time.perf_counter() - self.iteration_started_at)
        self.iteration_started_at = time.perf_counter()

    def _stops_before_step(self, k: int, redesign: StepBResult, gain_so_far: float,
                           projected_gain_total: float | None) -> bool:
        """The stopping rules judged before a step: no descent, stalled, no gain (sets ``stop_reason``)."""
        cur = self.current
        step_relative = float(np.max(np.abs(redesign.dp) / self.box_width))
        descent = cur.bound - redesign.h2_bound_sq
        if step_relative <= 1e-9 or descent <= 1e-12 * max(1.0, cur.bound):
            self.converged, self.stop_reason = True, "no_descent"
            return True
        if len(self.bounds) > self.window:
            old = self.bounds[-1 - self.window]
            if (old - self.bounds[-1]) <= self.rtol * abs(old) and step_relative * self.scale <= self.rtol:
                self.converged, self.stop_reason = True, "stalled"
                return True
        # judge the gain only once acceleration no longer helps (two plain steps in a row: like with like)
        if (self.gain_threshold > 0 and self.plain_streak >= 2 and projected_gain_total is not None
                and projected_gain_total < self.gain_threshold):
            self.stop_reason = "no_gain"
            self.notes.append(f"stopped early at iteration {k}: the bound fell by {100 * gain_so_far:.3g} % so far "
                              f"and the decrease shrinks geometrically; projected total "
                              f"{100 * projected_gain_total:.3g} % < threshold {100 * self.gain_threshold:.3g} %")
            return True
        return False

    def _accelerated_step(self, k: int, redesign: StepBResult) -> Candidate | None:
        """Step A at ``p + scale dp`` (projected on the box), kept when it beats the plain step's guaranteed bound;
        the scale doubles on success (up to ``max_scale``) and shrinks four-fold otherwise."""
        p_try = np.clip(self.current.p + self.scale * redesign.dp, self.lower, self.upper)
        accepted: Candidate | None = None
        try:
            design = self.step_a(p_try, False)
            self.sdp_solves += 1
            trial = self._candidate(p_try, design.controller, design.P, design.h2_bound_sq, "step_a")
            if not trial.verification.ok:
                self._reject(k, "accelerated", p_try, trial.bound, trial.verification, self.scale,
                             "failed verification on the full model")
            elif trial.bound >= redesign.h2_bound_sq:
                self._reject(k, "accelerated", p_try, trial.bound, trial.verification, self.scale,
                             f"bound {trial.bound:.6g} not below the plain step's guaranteed "
                             f"{redesign.h2_bound_sq:.6g}")
            else:
                accepted = trial
                self.scale = min(2.0 * self.scale, self.max_scale)
        except SynthesisError as exc:
            self.sdp_solves += 1
            self._reject(k, "accelerated", p_try, None, None, self.scale, f"Step A failed: {exc}")
        if accepted is None:
            self.scale = max(1.0, self.scale / 4.0)
        return accepted

    def _plain_step(self, k: int, redesign: StepBResult) -> Candidate | None:
        """The plain step ``p + dp``: the better of Step A there and the redesigned (Step B) controller."""
        cur = self.current
        p_new = np.clip(cur.p + redesign.dp, self.lower, self.upper)
        redesigned = self._candidate(p_new, redesign.controller, cur.P, redesign.h2_bound_sq, "step_b")
        synthesised: Candidate | None
        try:
            design = self.step_a(p_new, True)
            self.sdp_solves += 1
            synthesised = self._candidate(p_new, design.controller, design.P, design.h2_bound_sq, "step_a")
        except SynthesisError as exc:
            self.sdp_solves += 1
            synthesised = None
            self._reject(k, "plain", p_new, None, None, 1.0, f"Step A failed: {exc}")
        accepted: Candidate | None = None
        if synthesised is not None and synthesised.verification.ok and synthesised.bound <= redesigned.bound:
            accepted = synthesised
        else:
            if synthesised is not None:
                why = ("failed verification on the full model" if not synthesised.verification.ok else
                       f"bound {synthesised.bound:.6g} above the {redesigned.bound:.6g} the redesigned controller "
                       f"already certifies at this p "
                       f"(+{(synthesised.bound - redesigned.bound) / redesigned.bound:.2g} relative)")
                self._reject(k, "plain", p_new, synthesised.bound, synthesised.verification, 1.0, f"Step A {why}")
            if redesigned.verification.ok and redesigned.bound < cur.bound:
                accepted = redesigned
                if synthesised is not None and synthesised.verification.ok:
                    self.notes.append(f"iteration {k}: Step A at the new p returned the bound "
                                      f"{synthesised.bound:.6g}, above the {redesigned.bound:.6g} the redesigned "
                                      "controller certifies there: the SDP solver's accuracy, not the method, limits "
                                      "progress (kept the redesigned controller)")
            else:
                self._reject(k, "redesign", p_new, redesigned.bound, redesigned.verification, 1.0,
                             "the redesigned controller failed verification on the full model")
        if self.accelerate and self.scale == 1.0:
            self.scale = 2.0
        return accepted

    def _accept(self, k: int, accepted: Candidate, plain: bool) -> bool:
        """Make ``accepted`` the current design; True (stop) when it is the redesigned controller: the next QP
        would start from the same ``P`` in the same class and find nothing new."""
        if accepted.bound > self.current.bound:  # cannot happen by the acceptance rules; guard the invariant
            raise DesignError(f"hybrid iteration {k}: accepted bound {accepted.bound:.6g} above "
                              f"{self.current.bound:.6g}")
        limited_by_solver = accepted.source == "step_b"
        self.plain_streak = self.plain_streak + 1 if plain else 0
        self.current = accepted
        self.bounds.append(accepted.bound)
        if not limited_by_solver:
            return False
        redesign = self._redesign(k + 1)
        entry = history_entry(k + 1, accepted.p, accepted.bound, redesign.h2_bound_sq, accepted.verification,
                              self.model, time.perf_counter() - self.iteration_started_at, 1.0, True)
        entry.update(kind="iterate", source=accepted.source, eta_s=0.0, sdp_solves=self.sdp_solves,
                     elapsed_s=time.perf_counter() - self.started_at)
        self.history.append(entry)
        if self.progress:
            self.progress(entry)
        self.stop_reason = "solver_accuracy"
        return True

    def _result(self) -> DesignResult:
        """The current design, verified, with its gain against the start, history and notes."""
        cur = self.current
        verified = require_verified(cur.verification, "hybrid design")
        gain = hybrid_gain(self.start_bound, self.start_energy, cur.bound, verified.energy_true, self.gain_threshold)
        if self.gain_threshold > 0 and gain["below_threshold"]:
            self.notes.append(gain_note(gain))
        n_accepted = sum(1 for e in self.history if e.get("accepted"))
        extra: dict[str, Any] = {"hybrid_gain": gain, "stop_reason": self.stop_reason, "sdp_solves": self.sdp_solves,
                                 "sdp_size": self.sdp_size.as_dict(), "rejected_steps": len(self.history) - n_accepted,
                                 "reduced_order": self.order_report}
        if self.notes:
            extra["notes"] = self.notes
        return DesignResult(self.model, "hybrid", self.gamma1, cur.p, cur.controller, cur.bound, verified, n_accepted,
                            self.converged, time.perf_counter() - self.started_at, self.history, extra)

    # --- helpers --------------------------------------------------------------------------------

    def _candidate(self, p: np.ndarray, K: Controller, P: np.ndarray, bound: float, source: str) -> Candidate:
        """A candidate design at ``p``, verified on the full model."""
        return Candidate(p, K, P, bound, verify_design(self.plant, self.model, p, K, self.gamma1, bound), source)

    def _reject(self, k: int, kind: str, p: np.ndarray, bound: float | None, verification: Verification | None,
                scale: float, reason: str) -> None:
        """History row of a rejected candidate (and a log line)."""
        self.history.append({
            "iteration": k, "kind": kind, "accepted": False, "reason": reason, "p": self.model.p_to_dict(p),
            "energy_bound": None if bound is None else float(bound), "step_scale": float(scale),
            "energy_true": None if verification is None else verification.energy_true,
            "hinf_true": None if verification is None else verification.hinf_true})
        self.say(f"it {k:3d}  rejected {kind} step x{scale:g}: {reason}")


def design_hybrid(model: BuildingModel, gamma1: float, p0: np.ndarray | None = None, *,
                  solver: str = "CLARABEL", max_iter: int = 200, accelerate: bool = True,
                  rtol: float = 1e-4, window: int = 4, max_scale: float = 4096.0,
                  progress: ProgressFn | None = None, memory_limit: float | None = None,
                  log: LogFn | None = None, gain_threshold: float = 0.01,
                  reduced_order: int | str | None = None, order_tol: float = DEFAULT_ORDER_TOL,
                  order_budget: float = DEFAULT_ORDER_BUDGET_S) -> DesignResult:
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

    ``reduced_order`` (:mod:`hybrid_design.order`: ``'full'``, ``R`` modes, ``'auto'``, ``None`` = the default
    rule), ``order_tol``, ``order_budget``: the order is chosen once, at the start ``p`` (the automatic choice's
    design there is the iteration's first design); with ``r`` modes every Step A is the reduced-order synthesis of
    :mod:`hybrid_design.reduction`, certified on the full model; Step B and the verification run on the full
    model as always.
    """
    return HybridIteration(model, gamma1, p0, solver=solver, max_iter=max_iter, accelerate=accelerate, rtol=rtol,
                           window=window, max_scale=max_scale, progress=progress, memory_limit=memory_limit, log=log,
                           gain_threshold=gain_threshold, reduced_order=reduced_order, order_tol=order_tol,
                           order_budget=order_budget).run()
