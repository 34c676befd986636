"""Independent verification of a design (no SDP): stability, true norms, the bound above the truth, the box."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybrid_common.model import BuildingModel, check_p_in_box
from hybrid_common.plant import Controller, DescriptorPlant, closed_loop, standard_plant

from .norms import h2_norm_squared, hinf_norm, is_stable
from .results import DesignError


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


def require_verified(v: Verification, what: str) -> Verification:
    """``v`` when every check passed; otherwise ``DesignError`` naming ``what`` and each failed check."""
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
