"""Step A: mixed H2/H-infinity output-feedback synthesis by LMIs (docs/method.md section 4).

Scherer, Gahinet & Chilali, "Multiobjective output-feedback control via LMI optimization" (IEEE TAC 1997):
with ``Xcl = P^-1`` and the change of variables ``(X, Y, Ahat, Bhat, Chat, Dhat)`` both the H-infinity
condition (in the ``-I``, ``-gamma^2 I`` form of docs/method.md section 3, scaled by ``1/gamma``) and the H2
bound ``trace(C2cl P C2cl') < trace(Z)`` with one common ``P`` become LMIs.  The controller is recovered
from ``N M' = I - X Y`` (docs/method.md's ``M N' = I - XY`` with the roles of X and Y swapped), split by
SVD into balanced factors; the common Lyapunov matrix ``P`` is returned.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from hybrid_common.plant import Controller, StandardPlant, closed_loop

from .results import SynthesisError
from .scaling import scaled_plant, scaling_for
from .sizing import step_a_size_of

STRICT_MARGIN = 1e-7  # strict LMIs as  LMI <= -margin I  (docs/method.md section 4)


@dataclass(frozen=True)
class StepAResult:
    """Controller, common Lyapunov matrix ``P`` (closed loop ``[x; xc]``) and the squared H2 bound."""

    controller: Controller
    P: np.ndarray
    h2_bound_sq: float  # trace(C2cl P C2cl') -- the squared H2 bound
    sdp_value: float  # trace(Z) reported by the solver
    solver: str
    status: str
    solve_s: float


FAER_MIN_KKT = 2500  # KKT dimension from which faer beats qdldl here


def solver_options(solver: str, kkt_dim: int = 0) -> dict[str, object]:
    """Solver settings: for large KKT systems Clarabel factors with the supernodal ``faer`` method when this build
    has it (measured 2.9x faster than the default ``qdldl`` on the 8-story Step A, KKT 3025, same iterates; 5x
    slower on a 5-story analysis SDP, KKT ~500, hence the threshold)."""
    if solver.upper() == "CLARABEL" and kkt_dim >= FAER_MIN_KKT and _clarabel_has_faer():
        return {"direct_solve_method": "faer"}
    return {}


_FAER: list[bool] = []


def _clarabel_has_faer() -> bool:
    if not _FAER:
        try:
            import clarabel
            import scipy.sparse as sps

            s = clarabel.DefaultSettings()
            s.direct_solve_method = "faer"
            s.verbose = False
            clarabel.DefaultSolver(sps.csc_matrix((1, 1)), np.zeros(1), sps.csc_matrix(np.ones((1, 1))), np.ones(1),
                                   [clarabel.NonnegativeConeT(1)], s).solve()
            _FAER.append(True)
        except Exception:  # noqa: BLE001  (any failure: this build lacks faer)
            _FAER.append(False)
    return _FAER[0]


def _sym(M: cp.Expression) -> cp.Expression:
    return 0.5 * (M + M.T)


def solve_step_a(sp: StandardPlant, gamma1: float, solver: str = "CLARABEL",
                 margin: float = STRICT_MARGIN, verbose: bool = False, scale: bool = True,
                 strictly_proper: bool = False) -> StepAResult:
    """``min_K`` H2 bound subject to ``||T1||inf < gamma1`` at fixed ``p`` (one SDP) and controller recovery.

    With ``scale`` the SDP is solved for the diagonally scaled plant of :mod:`hybrid_design.scaling` (forces in
    units of ``1/weight``, balanced states, unit-norm measurements) and ``K``, ``P`` are mapped back; the bound is
    always recomputed in the original units.

    Case A5 (``sp.case == 'A5'``) allows a direct term ``Dc``; case A6 forces ``Dc = 0``.  A nonzero
    ``Dyu`` (rate-of-state sensors) is handled by synthesising for ``y - Dyu u`` and correcting ``Ac``.
    """
    if not np.isfinite(gamma1) or gamma1 <= 0:
        raise ValueError(f"gamma1: must be a positive finite number, got {gamma1!r}")
    sp_orig = sp
    scaling = scaling_for(sp) if scale else None
    if scaling is not None and not scaling.identity:
        sp = scaled_plant(sp, scaling)
    else:
        scaling = None
    A, Bu, Cy = sp.A, sp.Bu, sp.Cy
    n, m, ny = A.shape[0], Bu.shape[1], Cy.shape[0]
    h, t = sp.hinf, sp.h2
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((n, n), symmetric=True)
    Ah = cp.Variable((n, n))
    Bh = cp.Variable((n, ny))
    Ch = cp.Variable((m, n))
    direct = sp.case == "A5" and not strictly_proper
    Dh = cp.Variable((m, ny)) if direct else np.zeros((m, ny))
    nz2 = t.Cz.shape[0]
    Z = cp.Variable((nz2, nz2), symmetric=True)
    I_n = np.eye(n)

    Av = cp.bmat([[A @ Y + Bu @ Ch, A + Bu @ Dh @ Cy], [Ah, X @ A + Bh @ Cy]])

    def Bv(ch):  # noqa: ANN001, ANN202
        return cp.vstack([ch.Bw + Bu @ Dh @ ch.Dyw, X @ ch.Bw + Bh @ ch.Dyw])

    def Cv(ch):  # noqa: ANN001, ANN202
        return cp.hstack([ch.Cz @ Y + ch.Dzu @ Ch, ch.Cz + ch.Dzu @ Dh @ Cy])

    def Dv(ch):  # noqa: ANN001, ANN202
        return ch.Dzw + ch.Dzu @ Dh @ ch.Dyw

    nw1, nz1 = h.Bw.shape[1], h.Cz.shape[0]
    g = float(gamma1)
    lmi_inf = cp.bmat([
        [Av + Av.T, Bv(h), Cv(h).T / g],
        [Bv(h).T, -np.eye(nw1), Dv(h).T / g],
        [Cv(h) / g, Dv(h) / g, -np.eye(nz1)],
    ])
    Xmat = cp.bmat([[Y, I_n], [I_n, X]])
    lmi_h2 = cp.bmat([[Xmat, Cv(t).T], [Cv(t), Z]])
    cons = [
        _sym(lmi_inf) << -margin * np.eye(2 * n + nw1 + nz1),
        _sym(lmi_h2) >> margin * np.eye(2 * n + nz2),
    ]
    if direct:
        d2 = t.Dzw + t.Dzu @ Dh @ t.Dyw
        if t.Dyw.any():
            cons.append(d2 == 0)
    shared_input = t.Bw.shape == h.Bw.shape and np.array_equal(t.Bw, h.Bw) and np.array_equal(t.Dyw, h.Dyw)
    if not shared_input:  # the H2 channel has its own input: its Lyapunov inequality is not implied
        nw2 = t.Bw.shape[1]
        lmi_lyap = cp.bmat([[Av + Av.T, Bv(t)], [Bv(t).T, -np.eye(nw2)]])
        cons.append(_sym(lmi_lyap) << -margin * np.eye(2 * n + nw2))
    prob = cp.Problem(cp.Minimize(cp.trace(Z)), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=solver, verbose=verbose, **solver_options(solver, step_a_size_of(sp).kkt_dim))
    except cp.SolverError as exc:
        raise SynthesisError(f"Step A: solver {solver} failed: {exc}") from None
    solve_s = time.perf_counter() - t0
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or X.value is None:
        raise SynthesisError(
            f"Step A: solver {solver} returned status '{prob.status}' for gamma1 = {gamma1:g} "
            "(infeasible means no controller reaches this gamma1 at this p)")

    Xv, Yv = _symv(_solved(X)), _symv(_solved(Y))
    Dk = _solved(Dh) if isinstance(Dh, cp.Variable) else np.zeros((m, ny))  # a variable when ``direct``
    K, P = recover_controller(sp, Xv, Yv, _solved(Ah), _solved(Bh), _solved(Ch), Dk)
    if scaling is not None:  # back to the original units (module scaling)
        K, P = scaling.controller(K), scaling.lyapunov(P)
    cl = closed_loop(sp_orig, K)
    _, C2cl, _ = cl.h2
    bound = float(np.trace(C2cl @ P @ C2cl.T))
    return StepAResult(K, P, bound, float(prob.value), solver, str(prob.status), solve_s)


def _solved(v: cp.Variable) -> np.ndarray:
    """The value of a variable of a solved problem (an optimal solve sets every variable)."""
    value = v.value
    assert value is not None
    return value


def _symv(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def recover_controller(sp: StandardPlant, X: np.ndarray, Y: np.ndarray, Ah: np.ndarray, Bh: np.ndarray,
                       Ch: np.ndarray, Dh: np.ndarray) -> tuple[Controller, np.ndarray]:
    """Controller and closed-loop Lyapunov matrix ``P`` from the SGC variables.

    ``N M' = I - X Y`` (``U S V'`` by SVD) is split into balanced factors ``N = U S^1/2``, ``M = V S^1/2``; then
    ``Dc = Dh``, ``Cc = (Ch - Dc Cy Y) M'^-1``, ``Bc = N^-1 (Bh - X Bu Dc)``,
    ``Ac = N^-1 (Ah - N Bc Cy Y - X Bu Cc M' - X (A + Bu Dc Cy) Y) M'^-1``, and
    ``P = Xcl^-1 = Pi1 Pi2^-1`` with ``Pi1 = [[Y, I], [M', 0]]``, ``Pi2 = [[I, X], [0, N']]``.
    """
    A, Bu, Cy = sp.A, sp.Bu, sp.Cy
    n = A.shape[0]
    U, s, Vt = np.linalg.svd(np.eye(n) - X @ Y)
    if s.min() <= 0:
        raise SynthesisError("Step A: I - XY is singular; controller recovery impossible")
    r = np.sqrt(s)
    N = U * r  # N M' = I - X Y  (from Xcl Pi1 = Pi2), balanced: N = U S^1/2, M = V S^1/2
    M = Vt.T * r
    Minv_T = Vt.T / r  # (M')^-1 = V S^-1/2
    Ninv = (U / r).T  # N^-1 = S^-1/2 U'
    Dc = Dh
    Cc = (Ch - Dc @ Cy @ Y) @ Minv_T
    Bc = Ninv @ (Bh - X @ Bu @ Dc)
    Ac = Ninv @ (Ah - N @ Bc @ Cy @ Y - X @ Bu @ Cc @ M.T - X @ (A + Bu @ Dc @ Cy) @ Y) @ Minv_T
    if sp.Dyu.any():  # synthesised for y - Dyu u: undo it (Dc = 0 in this case)
        Ac = Ac - Bc @ sp.Dyu @ Cc
    Pi1 = np.block([[Y, np.eye(n)], [M.T, np.zeros((n, n))]])
    Pi2 = np.block([[np.eye(n), X], [np.zeros((n, n)), N.T]])
    P = np.linalg.solve(Pi2.T, Pi1.T).T  # Pi1 @ inv(Pi2)
    P = 0.5 * (P + P.T)
    return Controller(Ac, Bc, Cc, Dc), P
