"""The hybrid iteration's bookkeeping (docs/method.md section 6): monotone acceptance, stopping, gain, ETA.

Rules implemented here (issue 10):

* **A bound that never rises.**  Every candidate design (the accelerated step, the plain step's Step A, the
  redesigned controller of Step B at the new ``p``) is verified on the full model (stability, true
  ``||T1||inf <= gamma1``, true energy below its bound) before it can be accepted, and it is accepted only if its
  verified bound is below the current one.  The plain step keeps the better of Step A at the new ``p`` and the
  Step B design there (same ``p``; its bound ``gamma_h`` is certified by the previous ``P``): by the method Step A
  can only be lower, so when it is higher the solver's accuracy, not the method, limits progress, and the run
  says so with the numbers.  Rejected candidates are kept in the history with ``accepted: false`` and a reason.
* **An honest answer.**  ``hybrid_gain`` compares the final design with the active design at the start ``p``
  (bounds and true energies); the iteration stops early (``stop_reason: no_gain``) when the gain so far plus a
  geometric extrapolation of the guaranteed decreases stays below ``gain_threshold``.
* **ETA.**  From the same extrapolation and the measured time per iteration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Candidate:
    """A design at one ``p``: controller, closed-loop Lyapunov matrix and its verified bound."""

    p: np.ndarray
    controller: Any
    P: np.ndarray
    bound: float
    verification: Any
    source: str  # 'step_a' | 'step_b' (redesigned controller of the previous iterate)


def projected_gain(start_bound: float, bounds: list[float], next_bound: float) -> tuple[float, float | None]:
    """Gain so far and a geometric projection of the total gain, relative to ``start_bound``.

    ``bounds`` are the accepted iterates' bounds (first = start), ``next_bound`` the bound the next plain step is
    guaranteed to reach (Step B).  With the last accepted decrease ``d1`` and the guaranteed next one ``d2`` the
    ratio ``r = d2 / d1`` projects the remaining decrease as ``d2 / (1 - r)``; ``None`` while fewer than two
    decreases are known or ``r >= 0.9`` (no reliable projection).
    """
    so_far = (start_bound - bounds[-1]) / start_bound if start_bound > 0 else 0.0
    if len(bounds) < 2:
        return so_far, None
    d1 = (bounds[-2] - bounds[-1]) / start_bound
    d2 = (bounds[-1] - next_bound) / start_bound
    if d1 <= 0 or d2 < 0:
        return so_far, None
    r = d2 / d1
    if r >= 0.9:
        return so_far, None
    return so_far, so_far + d2 / (1.0 - r)


def eta_seconds(bounds: list[float], next_bound: float, rtol: float, window: int, seconds_per_iteration: float,
                iterations_left: int) -> float | None:
    """Time left until the window rule would stop the iteration, extrapolating geometrically decreasing steps
    (``None`` when the decrease is not yet seen to shrink)."""
    if len(bounds) < 2 or seconds_per_iteration <= 0:
        return None
    cur = bounds[-1]
    d1 = (bounds[-2] - cur) / max(abs(cur), 1e-300)
    d2 = (cur - next_bound) / max(abs(cur), 1e-300)
    if d2 <= 0:
        return 0.0
    if d1 <= 0 or d2 >= 0.9 * d1:
        return None
    r = d2 / d1
    # window decrease after j more steps ~ d2 r^j (1 - r^window) / (1 - r) <= rtol
    target = rtol * (1.0 - r) / (1.0 - r**window)
    j = 0 if d2 <= target else math.ceil(math.log(target / d2) / math.log(r))
    return float(min(j + window, iterations_left) * seconds_per_iteration)


def hybrid_gain(start_bound: float, start_energy: float, bound: float, energy: float,
                threshold: float) -> dict[str, Any]:
    """``hybrid_gain`` of the summary: relative reductions of the bound and of the true energy against the active
    design at the start ``p`` (both energies given)."""
    rb = (start_bound - bound) / start_bound if start_bound > 0 else 0.0
    re_ = (start_energy - energy) / start_energy if start_energy > 0 else 0.0
    return {"active_energy_bound": float(start_bound), "active_energy_true": float(start_energy),
            "hybrid_energy_bound": float(bound), "hybrid_energy_true": float(energy),
            "bound_reduction": float(rb), "energy_reduction": float(re_), "threshold": float(threshold),
            "below_threshold": bool(rb < threshold or re_ < threshold)}


def gain_note(g: dict[str, Any]) -> str:
    return (f"hybrid gains little here: against the active design at the start p the bound falls by "
            f"{100 * g['bound_reduction']:.3g} % ({g['active_energy_bound']:.6g} -> {g['hybrid_energy_bound']:.6g}) "
            f"and the true energy by {100 * g['energy_reduction']:.3g} % ({g['active_energy_true']:.6g} -> "
            f"{g['hybrid_energy_true']:.6g}), below the threshold of {100 * g['threshold']:.3g} %; the active design "
            "at the start p is practically as good")
