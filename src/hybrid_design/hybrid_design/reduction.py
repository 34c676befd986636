"""Reduced-order synthesis (issue 10 item 3): Step A on a modal model, every design verified on the full one.

Structural-control practice for tall buildings: design the controller on the lowest ``r`` modes and check it on
the full model.  Here:

1. **Modal model** (:func:`modal_plant`): the modes of the building at ``p`` (``K(p) phi = w^2 M phi``), the
   lowest ``r`` kept, each scaled to a largest entry of 1 (modal masses ``mu = diag(Phi' M Phi)``).  The
   descriptor plant is projected with ``x = V xi``, ``V = diag(Phi_r, Phi_r)`` and the left factor
   ``W' = diag(mu^-1 Phi_r' M, mu^-1 Phi_r')`` (Galerkin), so ``E_r = I``, ``A_r(p) = W' A(p) V`` stays affine in
   ``p``, the ground input becomes the participation factors ``mu^-1 Phi_r' M 1``, and drifts,
   accelerations (``G2 V xi'``) and measurements are those of the retained modes.  Mass devices would make the
   ground input depend on ``p`` and are not supported.
2. **Step A** on the modal model, its signals compressed exactly (:mod:`hybrid_design.compression`: only the
   measurement, input and output directions the ``r`` modes see), gives a controller of order ``2 r`` with the
   same inputs and outputs.
3. **Full-model check**: the closed loop with the full plant must be stable with true ``||T1||inf <= gamma1``;
   if not, Step A is repeated at ``gamma1 * (gamma1 / ||T1||inf) * 0.995`` (at most 3 times).  A Riccati
   certificate (step 4) that satisfies the H-inf LMI proves ``||T1||inf < gamma1`` (bounded-real lemma), so the
   norm is computed (Hamiltonian) only when there is none; the design's verification computes it anyway.
4. **Certified bound on the full model**: the smallest ``trace(Ccl2 P Ccl2')`` over the ``P`` satisfying the
   H-inf LMI of docs/method.md section 3 on the full closed loop.  When both channels share their input (no ground
   filter) that ``P`` is the stabilising solution of the LMI's Riccati equation (:func:`riccati_bound`,
   milliseconds, checked on the LMI); otherwise, or if that check fails, the analysis SDP
   (:func:`analysis_bound`, normalised by ``1/gamma1`` as in Step A).  Its ``P`` is what Step B needs, so the
   hybrid iteration runs unchanged on the full plant.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.linalg as sla
from hybrid_common.model import BuildingModel
from hybrid_common.plant import ClosedLoop, DescriptorPlant, closed_loop, standard_plant, structural_matrices

from .compression import compress
from .engine_options import REDUCED_ORDER, EngineOptionError
from .norms import hinf_norm, is_stable
from .sizing import analysis_size
from .synthesis import STRICT_MARGIN, StepAResult, SynthesisError, solve_step_a, solver_options

#: What to try when a reduced-order synthesis fails (options named by their engine names).
MORE_MODES_HINT = "try more modes (a larger reduced_order, or 'auto') or the full order (reduced_order 'full')"


@dataclass(frozen=True)
class ReducedStepAResult(StepAResult):
    """A reduced-order Step A: ``h2_bound_sq`` is the full model's certificate, ``modal_bound_sq`` the modal model's
    own Step A bound (their difference is the truncation loss), ``modes`` the modes kept."""

    modal_bound_sq: float = math.nan
    modes: int = 0


def modal_plant(plant: DescriptorPlant, model: BuildingModel, p: np.ndarray, r: int) -> DescriptorPlant:
    """The descriptor plant projected on the lowest ``r`` modes of the building at ``p`` (module docstring)."""
    N = model.n_floors
    if any(d.kind == "mass" for d in model.devices):
        raise EngineOptionError(REDUCED_ORDER, "models with mass devices are not supported (the ground input "
                                "would depend on p)", hint="use the full-order synthesis")
    if not 1 <= r <= N:
        raise EngineOptionError(REDUCED_ORDER, f"must be an integer in [1, {N}] (modes kept), got {r}", N)
    M, _, K = structural_matrices(model, p)
    _, Phi = sla.eigh(K, M)
    Phi = Phi[:, :r]
    # modal coordinates in the units of a floor displacement: each mode scaled to a largest entry of 1 (mass-
    # normalised modes would carry sqrt(kg) and leave the SDP data badly scaled in SI)
    Phi = Phi / np.abs(Phi).max(axis=0)[None, :]
    mu = np.einsum("ij,ik,kj->j", Phi, M, Phi)  # modal masses
    nf = plant.n - 2 * N  # ground-filter states, kept as they are
    V = sla.block_diag(Phi, Phi, np.eye(nf))
    Wt = sla.block_diag((Phi.T @ M) / mu[:, None], Phi.T / mu[:, None], np.eye(nf))
    E0 = Wt @ plant.E0 @ V
    B1 = np.linalg.solve(E0, Wt @ plant.E0 @ plant.B1)
    h2_input = None if plant.h2_input is None else np.linalg.solve(E0, Wt @ plant.h2_input)
    return DescriptorPlant(
        E0, Wt @ plant.A0 @ V, tuple(Wt @ Ei @ V for Ei in plant.E_i), tuple(Wt @ Ai @ V for Ai in plant.A_i),
        B1, Wt @ plant.B2, plant.G1 @ V, plant.G2 @ V, plant.Gw, plant.C2 @ V, plant.D22, plant.M1 @ V,
        plant.M2 @ V, plant.Dv, h2_input, 2 * r)


def riccati_bound(cl: ClosedLoop, gamma1: float, margin: float = STRICT_MARGIN) -> tuple[np.ndarray, float]:
    """:func:`analysis_bound` without an SDP, for the shared-input case: the smallest ``P`` satisfying the H-inf
    LMI of docs/method.md section 3 is the stabilising solution of its Riccati equation.

    With ``R = I - D'D/g^2 > 0`` the LMI is (Schur complement) ``F P + P F' + P G P + H < 0``,
    ``F = A + B R^-1 D' C / g^2``, ``G = C' (I/g^2 + D R^-1 D'/g^4) C``, ``H = B R^-1 B'``.  ``H + margin * I`` in
    place of ``H`` gives a strictly feasible ``P`` (the LMI equals ``-margin I`` in its Schur form), from the stable
    invariant subspace of ``[[F', G], [-(H + margin I), -F]]``.  The result is checked on the LMI itself (numpy
    eigenvalues); :class:`SynthesisError` if it fails (the caller falls back to the SDP)."""
    A = cl.A
    n = A.shape[0]
    B, C, D = cl.hinf
    g2 = float(gamma1) ** 2
    R = np.eye(B.shape[1]) - D.T @ D / g2
    if np.linalg.eigvalsh(R).min() <= 0:
        raise SynthesisError("analysis: the feed-through alone reaches gamma1")
    Ri = np.linalg.inv(R)
    F = A + B @ Ri @ D.T @ C / g2
    G = C.T @ (np.eye(C.shape[0]) / g2 + D @ Ri @ D.T / g2**2) @ C
    H = B @ Ri @ B.T + margin * np.eye(n)
    ham = np.block([[F.T, G], [-H, -F]])
    T, Z, k = sla.schur(ham, output="real", sort="lhp")
    if k != n:
        raise SynthesisError("analysis: the Riccati equation has no stabilising solution (||T1||inf >= gamma1?)")
    P = np.linalg.solve(Z[:n, :n].T, Z[n:, :n].T).T
    P = 0.5 * (P + P.T)
    L = np.block([[A @ P + P @ A.T, B, P @ C.T], [B.T, -np.eye(B.shape[1]), D.T],
                  [C @ P, D, -g2 * np.eye(C.shape[0])]])
    scale = max(1.0, np.abs(L).max())
    if np.linalg.eigvalsh(P).min() <= 0 or np.linalg.eigvalsh(0.5 * (L + L.T)).max() > 1e-12 * scale:
        raise SynthesisError("analysis: the Riccati solution does not satisfy the LMI to working precision")
    _, C2, _ = cl.h2
    return P, float(np.trace(C2 @ P @ C2.T))


def analysis_bound(cl: ClosedLoop, gamma1: float, solver: str = "CLARABEL",
                   margin: float = STRICT_MARGIN) -> tuple[np.ndarray, float]:
    """``(P, trace(Ccl2 P Ccl2'))``: the smallest H2 bound of the closed loop ``cl`` certified by a ``P`` that also
    certifies ``||T1||inf < gamma1`` (docs/method.md section 3).  Raises :class:`SynthesisError` when infeasible."""
    A = cl.A
    n = A.shape[0]
    B1, C1, D1 = cl.hinf
    B2, C2, _ = cl.h2
    g = float(gamma1)
    P = cp.Variable((n, n), symmetric=True)
    nw1, nz1 = B1.shape[1], C1.shape[0]
    # no state scaling here: the strictness margin would be scaled with it (a balanced P~ >= eps I is P >= eps T^2)
    L = cp.bmat([[A @ P + P @ A.T, B1, P @ C1.T / g], [B1.T, -np.eye(nw1), D1.T / g],
                 [C1 @ P / g, D1 / g, -np.eye(nz1)]])
    cons = [0.5 * (L + L.T) << -margin * np.eye(n + nw1 + nz1), P >> margin * np.eye(n)]
    if not (B2.shape == B1.shape and np.array_equal(B2, B1)):  # own H2 input (ground filter)
        L2 = cp.bmat([[A @ P + P @ A.T, B2], [B2.T, -np.eye(B2.shape[1])]])
        cons.append(0.5 * (L2 + L2.T) << -margin * np.eye(n + B2.shape[1]))
    prob = cp.Problem(cp.Minimize(cp.trace(C2 @ P @ C2.T)), cons)
    size = analysis_size(n, nw1, nz1, C2.shape[0])
    try:
        prob.solve(solver=solver, **solver_options(solver, size.kkt_dim))
    except cp.SolverError as exc:
        raise SynthesisError(f"analysis SDP: solver {solver} failed: {exc}") from None
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or P.value is None:
        raise SynthesisError(f"analysis SDP: solver {solver} returned status '{prob.status}'")
    Pv = 0.5 * (P.value + P.value.T)
    return Pv, float(np.trace(C2 @ Pv @ C2.T))


def solve_step_a_reduced(plant: DescriptorPlant, model: BuildingModel, p: np.ndarray, gamma1: float, r: int,
                         solver: str = "CLARABEL", retries: int = 3) -> ReducedStepAResult:
    """Step A on the ``r``-mode model, checked and certified on the full model (module docstring).

    The result's ``P`` is the full closed loop's Lyapunov matrix (order ``n + 2 r``) and ``h2_bound_sq`` its
    certified bound, so it can replace a full-order Step A anywhere (Step B, verification)."""
    t0 = time.perf_counter()
    sp_modal, signals = compress(standard_plant(modal_plant(plant, model, p, r), p))
    sp_full = standard_plant(plant, p)
    g_r = float(gamma1)
    last = ""
    for _ in range(retries + 1):
        try:
            a = solve_step_a(sp_modal, g_r, solver=solver)
        except SynthesisError as exc:
            raise SynthesisError(f"reduced-order Step A ({r} modes): {exc}; {MORE_MODES_HINT}") from None
        controller = signals.controller(a.controller)
        cl = closed_loop(sp_full, controller)
        if not is_stable(cl.A):
            last = "the full closed loop is unstable"
            g_r *= 0.9
            continue
        B1, B2 = cl.hinf[0], cl.h2[0]
        P = None
        if B1.shape == B2.shape and np.array_equal(B1, B2):  # shared input: the Riccati certificate, no SDP
            try:  # its P satisfies the H-inf LMI (checked there): ||T1||inf < gamma1 without a norm computation
                P, bound = riccati_bound(cl, gamma1)
            except SynthesisError:
                P = None
        if P is None:
            h, _ = hinf_norm(cl.A, *cl.hinf)
            if h > gamma1 * (1 - 1e-6):
                last = f"true ||T1||inf {h:.6g} on the full model"
                g_r *= (gamma1 / h) * 0.995
                continue
            try:
                P, bound = analysis_bound(cl, gamma1, solver)
            except SynthesisError as exc:
                raise SynthesisError(f"reduced-order Step A ({r} modes), full-model certificate: {exc}; "
                                     f"{MORE_MODES_HINT}") from None
        return ReducedStepAResult(controller, P, bound, a.sdp_value, solver, a.status, time.perf_counter() - t0,
                                  a.h2_bound_sq, r)
    raise SynthesisError(f"reduced-order Step A ({r} modes): no controller designed on the modal model meets "
                         f"gamma1 = {gamma1:g} on the full model ({last}); {MORE_MODES_HINT}")
