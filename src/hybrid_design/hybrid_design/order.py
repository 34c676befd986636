"""The model order of the synthesis (issue 20): the full order, a given number of modes, or chosen automatically.

One meaning of every value of the engine option ``reduced_order`` (``hybrid-design --reduced-order`` and the
design node's parameter of the same name, :func:`parse_order`):

* ``'full'``: Step A on the full model;
* an integer ``R`` in ``[1, N]`` (``N`` floors): Step A on the lowest ``R`` modes (:mod:`hybrid_design.reduction`),
  every design checked and certified on the full model; ``0`` and anything else are errors;
* ``'auto'``: the order is chosen (:func:`choose_order`): starting from :data:`AUTO_START_MODES` modes, modes are
  added until the **certified full-model bound** changes by less than ``order_tol`` (relative) from the previous
  order (``reason: converged``), or the size estimate of the next order's SDPs exceeds ``order_budget`` (estimated
  seconds of one solve) or the memory limit (``reason: budget``), or every mode is kept (``reason: all_modes``);
  the order with the lowest certified bound among those tried is chosen;
* not given (``None`` or ``''``): ``'auto'`` when the full-order Step A's estimated time exceeds ``order_budget``
  or its memory the limit, else ``'full'`` (:func:`resolve_default`): small buildings (the paper's) keep the
  full order and exactly its results.

**Close modes are kept in pairs.**  When the last kept mode and the next one are closer than
:data:`CLOSE_MODE_GAP` (relative gap of their undamped natural frequencies at the start ``p``), the next one is
kept too (repeatedly), for a given ``R`` as for the automatic choice: a truncation between them leaves a
controller that looks valid on the modal model and is far off on the full one.

The report (``reduced_order`` in the design summary): ``{chosen: 'full' | R, tried: [{R, bound, modal_bound,
wall_s[, error]}], reason, detail[, modal_bound, certified_bound]}``; ``modal_bound`` is the modal model's own
Step A bound, ``bound``/``certified_bound`` the full model's certificate.  When the two differ by more than
``order_tol`` the design carries a note (the truncation loss is visible).
"""

from __future__ import annotations

import math
import time
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg as sla
from hybrid_common.blas_threads import numeric_blas_threads
from hybrid_common.model import BuildingModel
from hybrid_common.plant import DescriptorPlant, standard_plant, structural_matrices

from .compression import compress
from .engine_options import ORDER_BUDGET, ORDER_TOL, REDUCED_ORDER, EngineOptionError
from .results import LogFn, SynthesisError
from .sizing import SdpSize, analysis_size, check_fits, default_memory_limit, format_seconds, step_a_size_of

if TYPE_CHECKING:
    from .reduction import ReducedStepAResult

AUTO, FULL = "auto", "full"
DEFAULT_ORDER_TOL = 0.005  # relative change of the certified bound between orders that stops the automatic choice
#: Estimated time of one solve (s, :class:`hybrid_design.sizing.SdpSize`) above which an order "does not fit":
#: the full order is then not the default, and the automatic choice adds no mode past it.
DEFAULT_ORDER_BUDGET_S = 10.0
CLOSE_MODE_GAP = 0.06  # relative gap of natural frequencies below which two neighbouring modes are kept together
AUTO_START_MODES = 2


def small_numerics(modes: int | None) -> AbstractContextManager[None]:
    """The numerics of a reduced-order design (``modes`` not ``None``) with one BLAS thread
    (:func:`hybrid_common.blas_threads.numeric_blas_threads`): its matrices are small (the full plant, order
    ``2 N``, and the modal SDP), and OpenBLAS's threads on a loaded 2-core machine made them many times slower
    (a thin SVD of Step B's 1840 x 40 constraint matrix of a 20-story building: 0.39 s with 2 threads against
    0.024 s with 1, measured at load average 12).  The full order keeps the process's threads (unchanged
    results for the paper's building)."""
    return nullcontext() if modes is None else numeric_blas_threads()


@dataclass(frozen=True)
class OrderSpec:
    """A parsed ``reduced_order``: ``kind`` is ``'default'``, ``'auto'``, ``'full'`` or ``'modes'`` (``modes``)."""

    kind: str
    modes: int | None = None


def parse_order(value: object) -> OrderSpec:
    """``reduced_order`` from a front end: ``None``/``''`` (the default rule), ``'auto'``, ``'full'``, or a positive
    integer (an ``int`` or its decimal text).  Anything else is an :class:`EngineOptionError` naming the values."""
    allowed = "'auto', 'full' or a number of modes >= 1"
    if value is None or (isinstance(value, str) and value.strip() == ""):
        return OrderSpec("default")
    if isinstance(value, str):
        text = value.strip().lower()
        if text in (AUTO, FULL):
            return OrderSpec(text)
        try:
            value = int(text)
        except ValueError:
            raise EngineOptionError(REDUCED_ORDER, f"must be {allowed}, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise EngineOptionError(REDUCED_ORDER, f"must be {allowed}, got {value!r}")
    if int(value) < 1:
        raise EngineOptionError(REDUCED_ORDER, f"must be {allowed}, got {int(value)}", 1.0,
                                hint="'full' is the full order")
    return OrderSpec("modes", int(value))


def check_order_options(order_tol: float, order_budget: float) -> None:
    """Refuse an ``order_tol`` outside ``(0, 1)`` or an ``order_budget`` that is not a positive number of seconds."""
    if not (math.isfinite(order_tol) and 0 < order_tol < 1):
        raise EngineOptionError(ORDER_TOL, f"must be in (0, 1) (relative change of the bound), got {order_tol}")
    if not (math.isfinite(order_budget) and order_budget > 0):
        raise EngineOptionError(ORDER_BUDGET, f"must be > 0 s (estimated time of one solve), got {order_budget}")


def check_passive_order(value: object) -> None:
    """A passive design synthesises no controller: only the default or ``'full'`` apply; ``'auto'`` or a number
    of modes is refused (never silently ignored)."""
    spec = parse_order(value)
    if spec.kind not in ("default", FULL):
        raise EngineOptionError(REDUCED_ORDER, f"does not apply to a passive design (no controller is synthesised), "
                                f"got {value!r}", hint="leave it out or give 'full'")


def natural_frequencies(model: BuildingModel, p: np.ndarray) -> np.ndarray:
    """Undamped natural frequencies (rad/s, ascending) of the building at ``p``: ``K(p) phi = w^2 M phi``."""
    M, _, K = structural_matrices(model, p)
    return np.sqrt(np.clip(sla.eigh(K, M, eigvals_only=True), 0.0, None))


def keep_close_pairs(freqs: np.ndarray, r: int, gap: float = CLOSE_MODE_GAP) -> int:
    """``r`` raised until mode ``r + 1`` is at least ``gap`` (relative) above mode ``r`` (or every mode is kept)."""
    while r < len(freqs) and freqs[r] - freqs[r - 1] < gap * max(freqs[r - 1], 1e-300):
        r += 1
    return r


def synthesis_sizes(plant: DescriptorPlant, model: BuildingModel, p: np.ndarray, reduced_order: int | None,
                    what: str = "Step A SDP") -> list[SdpSize]:
    """The SDPs a Step A at ``p`` builds: the full-order Step A, or (``reduced_order = r``) Step A on ``r`` modes
    (signals compressed, :mod:`hybrid_design.compression`) and, when the Riccati certificate does not apply (own
    H2 input), the full-model analysis SDP."""
    sp = standard_plant(plant, p)
    if reduced_order is None:
        return [step_a_size_of(sp, what)]
    from .reduction import modal_plant  # cvxpy: imported only when a design is computed

    sp_r, _ = compress(standard_plant(modal_plant(plant, model, p, reduced_order), p))
    h, t = sp.hinf, sp.h2
    sizes = [step_a_size_of(sp_r, f"{what} on {reduced_order} modes")]
    if not (t.Bw.shape == h.Bw.shape and np.array_equal(t.Bw, h.Bw)):
        sizes.append(analysis_size(sp.A.shape[0] + 2 * reduced_order, h.Bw.shape[1], h.Cz.shape[0],
                                   t.Cz.shape[0], t.Bw.shape[1], "full-model analysis SDP"))
    return sizes


def _fits(sizes: list[SdpSize], budget_s: float, limit: float) -> str | None:
    """``None`` when every SDP fits ``budget_s`` and ``limit``; else why not."""
    for s in sizes:
        if s.time_s > budget_s:
            return f"{s.what} is estimated at ~{format_seconds(s.time_s)}, over order_budget {budget_s:g} s"
        if s.memory_bytes > limit:
            return f"{s.what} needs an estimated {s.memory_bytes / 2**20:.0f} MiB, over the memory limit"
    return None


def reference_order(spec: OrderSpec, plant: DescriptorPlant, model: BuildingModel, p: np.ndarray,
                    order_budget: float, limit: float) -> int | None:
    """One order standing for ``spec`` before any design (the sweep's reachable ``gamma1``): ``None`` (full), the
    given ``R`` (close pairs kept), or for ``'auto'`` the most modes whose SDPs fit ``order_budget`` and
    ``limit``."""
    if spec.kind in (FULL, "default"):
        return None
    freqs = natural_frequencies(model, p)
    if spec.kind == "modes":
        assert spec.modes is not None
        if not 1 <= spec.modes <= model.n_floors:
            raise EngineOptionError(REDUCED_ORDER, f"must be an integer in [1, {model.n_floors}] (modes kept), 'auto' "
                                    f"or 'full', got {spec.modes}", model.n_floors)
        return keep_close_pairs(freqs, spec.modes)
    r = keep_close_pairs(freqs, min(AUTO_START_MODES, model.n_floors))
    while r < model.n_floors:
        nxt = keep_close_pairs(freqs, r + 1)
        if _fits(synthesis_sizes(plant, model, p, nxt), order_budget, limit) is not None:
            break
        r = nxt
    return r


@dataclass
class OrderChoice:
    """The order to synthesise at (``modes``: ``None`` = full), the report, and the design at the start ``p``
    the automatic choice already computed (``None`` otherwise)."""

    modes: int | None
    report: dict[str, Any]
    first: ReducedStepAResult | None = None
    notes: list[str] = field(default_factory=list)


def resolve_default(spec: OrderSpec, plant: DescriptorPlant, model: BuildingModel, p: np.ndarray,
                    order_budget: float, memory_limit: float | None) -> tuple[OrderSpec, str]:
    """The default rule: ``auto`` when the full-order Step A does not fit the budget or the memory limit, else
    ``full``; a given spec is returned unchanged.  Also the text saying why."""
    if spec.kind != "default":
        return spec, "given"
    limit = default_memory_limit() if memory_limit is None else memory_limit
    why = _fits(synthesis_sizes(plant, model, p, None, "full-order Step A SDP"), order_budget, limit)
    if why is None:
        return OrderSpec(FULL), "default: the full-order Step A fits order_budget and the memory limit"
    return OrderSpec(AUTO), f"default: {why}"


def resolve_order(spec: OrderSpec, plant: DescriptorPlant, model: BuildingModel, p: np.ndarray, gamma1: float,
                  solver: str, *, order_tol: float = DEFAULT_ORDER_TOL, order_budget: float = DEFAULT_ORDER_BUDGET_S,
                  memory_limit: float | None = None, log: LogFn | None = None) -> OrderChoice:
    """The order a design at start ``p`` synthesises at (module docstring), with its report."""
    check_order_options(order_tol, order_budget)
    spec, why = resolve_default(spec, plant, model, p, order_budget, memory_limit)
    if spec.kind == FULL:
        return OrderChoice(None, {"chosen": FULL, "tried": [], "reason": "given" if why == "given" else
                                  "default_full", "detail": why})
    if spec.kind == AUTO:
        return choose_order(plant, model, p, gamma1, solver, order_tol=order_tol, order_budget=order_budget,
                            memory_limit=memory_limit, log=log, detail=why)
    r = spec.modes
    assert r is not None
    kept = reference_order(spec, plant, model, p, order_budget, 0.0)
    assert kept is not None
    notes = [] if kept == r else [_pair_note(model, p, r, kept)]
    return OrderChoice(kept, {"chosen": kept, "tried": [], "reason": "given",
                              "detail": "given" if kept == r else notes[0]}, None, notes)


def _pair_note(model: BuildingModel, p: np.ndarray, r: int, kept: int) -> str:
    w = natural_frequencies(model, p)
    gap = (w[r] - w[r - 1]) / w[r - 1]
    return (f"reduced_order {r} would separate the close modes {r} and {r + 1} (natural frequencies "
            f"{100 * gap:.2g} % apart, under {100 * CLOSE_MODE_GAP:g} %): kept {kept} modes")


def choose_order(plant: DescriptorPlant, model: BuildingModel, p: np.ndarray, gamma1: float, solver: str, *,
                 order_tol: float = DEFAULT_ORDER_TOL, order_budget: float = DEFAULT_ORDER_BUDGET_S,
                 memory_limit: float | None = None, log: LogFn | None = None, detail: str = "given",
                 start: int = AUTO_START_MODES) -> OrderChoice:
    """The automatic order (module docstring): Step A on ``R, R+1, ...`` modes at ``p`` (close pairs kept), each
    certified on the full model; stops on convergence of the certified bound, the budget or all modes.  The
    chosen design (lowest certified bound) is returned as ``first``: the design at ``p``, not computed again."""
    with numeric_blas_threads():  # small matrices only (small_numerics)
        return _choose_order(plant, model, p, gamma1, solver, order_tol, order_budget, memory_limit, log, detail,
                             start)


def _choose_order(plant: DescriptorPlant, model: BuildingModel, p: np.ndarray, gamma1: float, solver: str,
                  order_tol: float, order_budget: float, memory_limit: float | None, log: LogFn | None, detail: str,
                  start: int) -> OrderChoice:
    from .reduction import solve_step_a_reduced  # cvxpy: imported only when a design is computed

    check_order_options(order_tol, order_budget)
    say = log or (lambda _m: None)
    N = model.n_floors
    limit = default_memory_limit() if memory_limit is None else memory_limit
    freqs = natural_frequencies(model, p)
    r = keep_close_pairs(freqs, min(start, N))
    tried: list[dict[str, Any]] = []
    designs: dict[int, ReducedStepAResult] = {}
    notes: list[str] = []
    previous: float | None = None
    reason, text = "all_modes", f"every mode ({N}) kept"
    while True:
        sizes = synthesis_sizes(plant, model, p, r)
        too_big = _fits(sizes, order_budget, limit)
        if too_big is not None and designs:
            reason, text = "budget", f"{r} modes not tried: {too_big}"
            break
        if too_big is not None:  # not even the first order fits: the memory limit refuses it (with its hint)
            for s in sizes:
                check_fits(s, memory_limit)
        t0 = time.perf_counter()
        try:
            a = solve_step_a_reduced(plant, model, p, gamma1, r, solver)
        except SynthesisError as exc:
            tried.append({"R": r, "bound": None, "modal_bound": None, "wall_s": time.perf_counter() - t0,
                          "error": str(exc)})
            say(f"auto order: {r} modes failed: {exc}")
        else:
            wall = time.perf_counter() - t0
            designs[r] = a
            tried.append({"R": r, "bound": a.h2_bound_sq, "modal_bound": a.modal_bound_sq, "wall_s": wall})
            say(f"auto order: {r} modes: certified bound {a.h2_bound_sq:.6g} (modal model {a.modal_bound_sq:.6g}), "
                f"{wall:.1f} s")
            change = None if previous is None else abs(a.h2_bound_sq - previous) / abs(previous)
            if change is not None and change <= order_tol:
                reason, text = "converged", (f"the certified bound changed by {100 * change:.3g} % from the previous "
                                             f"order, under order_tol {100 * order_tol:g} %")
                break
            previous = a.h2_bound_sq
        if r >= N:
            break
        nxt = keep_close_pairs(freqs, r + 1)
        if nxt > r + 1:
            notes.append(_pair_note(model, p, r + 1, nxt))
        r = nxt
    if not designs:
        raise SynthesisError("automatic order: every order tried failed (" + "; ".join(
            f"{t['R']} modes: {t['error']}" for t in tried) + "); try the full order (reduced_order 'full')")
    chosen = min(designs, key=lambda k: designs[k].h2_bound_sq)
    best = designs[chosen]
    report = {"chosen": chosen, "tried": tried, "reason": reason, "detail": f"{detail}; {text}" if detail != "given"
              else text}
    say(f"auto order: chose {chosen} modes ({reason}: {text})")
    return OrderChoice(chosen, report, best, notes)


def truncation_note(modal_bound: float, certified_bound: float, modes: int, order_tol: float) -> str | None:
    """A note when the modal model's bound and the full model's certificate differ by more than ``order_tol``."""
    if not (math.isfinite(modal_bound) and certified_bound > 0):
        return None
    rel = abs(certified_bound - modal_bound) / certified_bound
    if rel <= order_tol:
        return None
    return (f"truncation loss: on {modes} modes the modal model's bound is {modal_bound:.6g}, the full model "
            f"certifies {certified_bound:.6g} ({100 * rel:.3g} % apart, over order_tol {100 * order_tol:g} %); more "
            "modes or the full order may do better")


def with_truncation(choice: OrderChoice, design: Any, order_tol: float) -> dict[str, Any]:  # noqa: ANN401
    """The report of ``choice`` with the modal and certified bounds of ``design`` (a Step A result at the start
    ``p``) and, beyond ``order_tol``, the truncation note added to ``choice.notes``."""
    report = dict(choice.report)
    modal = getattr(design, "modal_bound_sq", None)
    if choice.modes is None or modal is None:
        return report
    report.update(modal_bound=float(modal), certified_bound=float(design.h2_bound_sq))
    if not report["tried"]:  # a given order: its one design
        report["tried"] = [{"R": choice.modes, "bound": float(design.h2_bound_sq), "modal_bound": float(modal),
                            "wall_s": float(design.solve_s)}]
    note = truncation_note(float(modal), float(design.h2_bound_sq), choice.modes, order_tol)
    if note and note not in choice.notes:
        choice.notes.append(note)
    return report
