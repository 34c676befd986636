"""Step B: redesign inside the "system-equivalent" class, a convex QP (docs/method.md section 5).

Given ``K``, ``P0`` from Step A at ``p^k``, find ``dp`` and ``K~`` such that the closed-loop matrices of
``T1`` are exactly unchanged (so ``P0`` still certifies ``gamma1``) and ``trace(C2cl(dp) P0 C2cl(dp)')``
is minimal.  The equality ``sum_i dp_i N_i = 0`` is eliminated through an orthonormal basis of its null
space (SVD), leaving a small box-constrained QP solved with cvxpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from hybrid_common.plant import Controller, DescriptorPlant, closed_loop, standard_plant

from .results import RedesignError


@dataclass(frozen=True)
class StepBResult:
    dp: np.ndarray
    controller: Controller
    h2_bound_sq: float  # trace(C2cl(dp) P0 C2cl(dp)')
    invariance_error: float  # max relative change of (Acl, Bcl, C1cl, D1cl)
    free_directions: int  # dimension of the null space of sum dp_i N_i = 0


@dataclass(frozen=True)
class StepBMatrices:
    """The data of Step B at ``p`` for one controller (docs/method.md section 5): one ``U_i, V_i, N_i, W_i`` per
    passive parameter, ``W0``, and the pseudo-inverses ``B2+`` and ``M1+``."""

    U: list[np.ndarray]
    V: list[np.ndarray]
    N: list[np.ndarray]  # each flattened: its two blocks' entries in one vector
    W: list[np.ndarray]
    W0: np.ndarray
    B2p: np.ndarray
    M1p: np.ndarray


def step_b_matrices(plant: DescriptorPlant, p: np.ndarray, K: Controller) -> StepBMatrices:
    """``U_i, V_i, N_i, W_i, W0`` of docs/method.md section 5 at ``p`` for controller ``K`` (cases A5 and A6); each
    ``N_i`` is returned flattened (its two blocks' entries in one vector)."""
    Ek = plant.E(p)
    Ak = plant.A(p)
    B2, M1 = plant.B2, plant.M1
    B2p = np.linalg.pinv(B2)
    M1p = np.linalg.pinv(M1)
    PB = B2 @ B2p
    PM = M1p @ M1
    In = np.eye(plant.n)
    D22, C2 = plant.D22, plant.C2
    Ek_inv_B2Cc = np.linalg.solve(Ek, B2 @ K.Cc)
    a5 = plant.case == "A5"
    Ek_inv_Acl = np.linalg.solve(Ek, Ak + (B2 @ K.Dc @ M1 if a5 else 0.0))
    U: list[np.ndarray] = []
    V: list[np.ndarray] = []
    N: list[np.ndarray] = []
    W: list[np.ndarray] = []
    for Ei, Ai in zip(plant.E_i, plant.A_i):
        Ui = Ei @ Ek_inv_B2Cc
        Vi = Ei @ Ek_inv_Acl - Ai
        # N_i holds both conditions (of shapes n x nc and n x n: the controller order nc may differ from n, e.g.
        # a reduced-order controller), flattened into one vector
        if a5:
            Ni = np.concatenate([((In - PB) @ Ui).ravel(), (PB @ Vi @ PM - Vi).ravel()])
            Wi = np.hstack([D22 @ B2p @ Vi @ PM, D22 @ B2p @ Ui])
        else:
            Ni = np.concatenate([((In - PB) @ Ui).ravel(), Vi.ravel()])
            Wi = np.hstack([np.zeros_like(C2), D22 @ B2p @ Ui])
        U.append(Ui)
        V.append(Vi)
        N.append(Ni)
        W.append(Wi)
    W0 = np.hstack([C2 + (D22 @ K.Dc @ M1 if a5 else 0.0), D22 @ K.Cc])
    return StepBMatrices(U, V, N, W, W0, B2p, M1p)


def redesigned_controller(plant: DescriptorPlant, K: Controller, mats: StepBMatrices,
                          dp: np.ndarray) -> Controller:
    """``Cc~ = Cc + B2+ sum U_i dp_i``, ``Dc~ = Dc + B2+ sum V_i M1+ dp_i`` (A5; ``Dc~ = 0`` in A6)."""
    B2p, M1p = mats.B2p, mats.M1p
    dU = sum((d * Ui for d, Ui in zip(dp, mats.U)), np.zeros_like(mats.U[0]))
    Cc = K.Cc + B2p @ dU
    if plant.case == "A5":
        dV = sum((d * Vi for d, Vi in zip(dp, mats.V)), np.zeros_like(mats.V[0]))
        Dc = K.Dc + B2p @ dV @ M1p
    else:
        Dc = K.Dc
    return Controller(K.Ac, K.Bc, Cc, Dc)


def null_space(Nhat: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis of ``{dp : Nhat dp = 0}`` (columns)."""
    if Nhat.size == 0:
        return np.eye(Nhat.shape[1])
    # the right singular vectors are all there with the thin SVD when Nhat has at least as many rows as columns
    # (it has n x (n + nc) per parameter: the full U would be a square of that side)
    _, s, Vt = np.linalg.svd(Nhat, full_matrices=Nhat.shape[0] < Nhat.shape[1])
    tol = rtol * max(1.0, s.max(initial=0.0))
    rank = int(np.sum(s > tol))
    return Vt[rank:].T


def t1_invariance_error(plant: DescriptorPlant, p0: np.ndarray, K0: Controller, p1: np.ndarray,
                        K1: Controller) -> float:
    """Largest relative change of ``(Acl, Bcl, C1cl, D1cl)`` of ``T1`` between two designs."""
    c0 = closed_loop(standard_plant(plant, p0), K0)
    c1 = closed_loop(standard_plant(plant, p1), K1)
    err = 0.0
    for a, b in zip((c0.A, *c0.hinf), (c1.A, *c1.hinf)):
        err = max(err, float(np.abs(a - b).max(initial=0.0) / max(1.0, np.abs(a).max(initial=0.0))))
    return err


def solve_step_b(plant: DescriptorPlant, p: np.ndarray, K: Controller, P0: np.ndarray,
                 p_lower: np.ndarray, p_upper: np.ndarray, solver: str = "CLARABEL",
                 invariance_tol: float = 1e-8) -> StepBResult:
    """The system-equivalent QP from ``(p, K, P0)``; verifies that T1's closed loop is unchanged."""
    mats = step_b_matrices(plant, p, K)
    # work in box-normalised increments ds = dp / width: stiffness and damping may differ by 1e3 in SI
    width = np.where(p_upper > p_lower, p_upper - p_lower, 1.0)
    Nhat = np.column_stack([Ni.ravel() for Ni in mats.N]) if mats.N else np.zeros((0, 0))
    Zb = width[:, None] * null_space(Nhat * width[None, :] if Nhat.size else Nhat)
    n_free = Zb.shape[1]
    W0 = mats.W0
    P0 = 0.5 * (P0 + P0.T)
    w_, V_ = np.linalg.eigh(P0)
    L = V_ * np.sqrt(np.clip(w_, 0.0, None))  # P0 = L L'
    base = float(np.sum((W0 @ L) ** 2))
    if n_free == 0:
        dp = np.zeros(len(p))
    else:
        # C2cl(dp) L = W0 L + sum_i dp_i W_i L, dp = Zb t
        G = np.column_stack([(Wi @ L).ravel() for Wi in mats.W]) @ Zb
        g0 = (W0 @ L).ravel()
        t = cp.Variable(n_free)
        norm = 1.0 / np.sqrt(base) if base > 0 else 1.0  # objective scaled to O(1)
        obj = cp.Minimize(cp.sum_squares(norm * g0 + (norm * G) @ t))
        s_now = (p - p_lower) / width
        ds_expr = (Zb / width[:, None]) @ t
        cons = [s_now + ds_expr >= 0.0, s_now + ds_expr <= (p_upper - p_lower) / width]
        prob = cp.Problem(obj, cons)
        try:
            prob.solve(solver=solver)
        except cp.SolverError as exc:
            raise RedesignError(f"Step B: solver {solver} failed: {exc}") from None
        if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or t.value is None:
            raise RedesignError(f"Step B: solver {solver} returned status '{prob.status}'")
        dp = Zb @ t.value
        # remove round-off outside the box and in directions that must stay fixed
        p_new = np.clip(p + dp, p_lower, p_upper)
        snap = 1e-7 * np.maximum(p_upper - p_lower, 1e-300)
        # snap onto a bound only parameters that the equality constraint leaves individually free
        free = np.array([not np.any(Ni) for Ni in mats.N])
        snapped = np.where(p_new - p_lower < snap, p_lower, np.where(p_upper - p_new < snap, p_upper, p_new))
        p_new = np.where(free, snapped, p_new)
        dp = p_new - p
        dp[np.abs(dp) < 1e-12 * np.maximum(1.0, p_upper - p_lower)] = 0.0
        tol = 1e-9 * max(1.0, float(np.linalg.norm(Nhat))) * max(1.0, float(np.linalg.norm(dp)))
        if Nhat.size and np.linalg.norm(Nhat @ dp) > tol:
            dp = Zb @ np.linalg.lstsq(Zb, dp, rcond=None)[0]
    K1 = redesigned_controller(plant, K, mats, dp)
    C2cl = mats.W0 + sum((d * Wi for d, Wi in zip(dp, mats.W)), np.zeros_like(W0))
    bound = float(np.trace(C2cl @ P0 @ C2cl.T))
    if bound > base:  # the QP never does worse than dp = 0
        dp, K1, bound = np.zeros(len(p)), K, base
    err = t1_invariance_error(plant, p, K, p + dp, K1)
    if err > invariance_tol:
        raise RedesignError(f"Step B: the closed loop of T1 changed by {err:.3g} (tolerance {invariance_tol:g})")
    return StepBResult(dp, K1, bound, err, n_free)
