"""What a design run returns, and how it fails: :class:`DesignResult`, its history rows, :class:`DesignError`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from hybrid_common.model import BuildingModel
from hybrid_common.plant import Controller

if TYPE_CHECKING:
    from .verification import Verification

ProgressFn = Callable[[dict[str, Any]], None]
LogFn = Callable[[str], None]



class DesignError(RuntimeError):
    """A design could not be computed or failed its own verification."""


class SynthesisError(RuntimeError):
    """The SDP failed or is infeasible; the message names the solver and its status.

    Defined here, without :mod:`cvxpy` (imported by :mod:`hybrid_design.synthesis`, which raises it), so that a
    process that only reads a design file (``hybrid-design-node`` with ``design_file``) need not import the solver.
    """


class RedesignError(RuntimeError):
    """The QP failed, or the redesigned closed loop of T1 differs from the original (raised by
    :mod:`hybrid_design.redesign`; defined here, without cvxpy, like :class:`SynthesisError`)."""


class InfeasibleGammaError(DesignError):
    """``gamma1`` is below what any controller reaches; ``gamma1_min`` says what is reachable."""

    def __init__(self, message: str, gamma1_min: float) -> None:
        super().__init__(message)
        self.gamma1_min = gamma1_min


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


def history_entry(k: int, p: np.ndarray, bound: float, gh: float | None, v: Verification, model: BuildingModel,
                  dt: float, alpha: float, accepted: bool) -> dict[str, Any]:
    """One row of a design's history (``dt`` and ``time_s`` in s, ``alpha`` the step scale)."""
    return {"iteration": k, "energy_bound": float(bound), "energy_bound_redesign": None if gh is None else float(gh),
            "energy_true": v.energy_true, "hinf_true": v.hinf_true, "p": model.p_to_dict(p),
            "step_scale": float(alpha), "accepted": bool(accepted), "time_s": float(dt)}
