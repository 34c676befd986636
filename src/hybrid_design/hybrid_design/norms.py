"""System norms computed independently of any SDP: H2 from a Lyapunov equation, H-infinity by the
Hamiltonian method of Boyd, Balakrishnan & Bruinsma (quadratically convergent bisection), and frequency
responses for plots and cross-checks."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def is_stable(A: np.ndarray, margin: float = 0.0) -> bool:
    """True if every eigenvalue of ``A`` has real part below ``-margin``."""
    return A.size == 0 or bool(np.max(np.linalg.eigvals(A).real) < -margin)


def h2_norm_squared(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray | None = None) -> float:
    """``||C (sI - A)^-1 B||_2^2 = trace(C P C')`` with ``A P + P A' + B B' = 0`` (inf if unstable or D != 0)."""
    if D is not None and np.abs(D).max(initial=0.0) > 0:
        return float("inf")
    if not is_stable(A):
        return float("inf")
    P = sla.solve_continuous_lyapunov(A, -B @ B.T)
    return float(np.trace(C @ P @ C.T))


def freqresp(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Complex frequency response ``G(j w)`` of shape (len(omega), ny, nu)."""
    n = A.shape[0]
    # Hessenberg form makes each solve cheap and well conditioned.
    H, Q = sla.hessenberg(A, calc_q=True)
    Bq, Cq = Q.T @ B, C @ Q
    out = np.empty((len(omega), C.shape[0], B.shape[1]), dtype=complex)
    eye = np.eye(n)
    for k, w in enumerate(omega):
        out[k] = D + Cq @ np.linalg.solve(1j * w * eye - H, Bq)
    return out


def sigma_max(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Largest singular value of ``G(j w)`` at each frequency."""
    G = freqresp(A, B, C, D, np.atleast_1d(omega))
    return np.array([np.linalg.norm(g, 2) for g in G])


def hinf_norm(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray,
              rtol: float = 1e-8, max_iter: int = 100) -> tuple[float, float]:
    """``(||G||_inf, peak frequency)`` of a stable system by the Boyd-Balakrishnan-Bruinsma algorithm.

    Raises ``ValueError`` for an unstable ``A`` (its H-infinity norm is infinite).
    """
    if A.size == 0:
        return float(np.linalg.norm(D, 2)), 0.0
    if not is_stable(A):
        raise ValueError("hinf_norm: the system is unstable")
    eig = np.linalg.eigvals(A)
    # Initial lower bound: D, DC gain and the peaks near every lightly damped pole.
    cand = np.concatenate([[0.0], np.abs(eig.imag), np.abs(eig)])
    cand = np.unique(cand[np.isfinite(cand)])
    s = sigma_max(A, B, C, D, cand)
    k = int(np.argmax(s))
    glb, wpeak = float(s[k]), float(cand[k])
    glb = max(glb, float(np.linalg.norm(D, 2)))
    for _ in range(max_iter):
        g = (1.0 + 2.0 * rtol) * glb
        R = g * g * np.eye(D.shape[1]) - D.T @ D
        Ri = np.linalg.inv(R)
        Ah = A + B @ Ri @ D.T @ C
        H = np.block([[Ah, B @ Ri @ B.T],
                      [-C.T @ (np.eye(C.shape[0]) + D @ Ri @ D.T) @ C, -Ah.T]])
        lam = np.linalg.eigvals(H)
        scale = max(1.0, np.abs(lam).max())
        imag = np.sort(lam[np.abs(lam.real) < 1e-9 * scale].imag)
        imag = imag[imag >= 0]
        if len(imag) == 0:
            return g, wpeak
        if len(imag) == 1:
            mids = imag
        else:
            mids = 0.5 * (imag[:-1] + imag[1:])
        s = sigma_max(A, B, C, D, mids)
        k = int(np.argmax(s))
        if s[k] <= glb:  # round-off: no progress possible
            return g, wpeak
        glb, wpeak = float(s[k]), float(mids[k])
    return glb, wpeak


def hinf_norm_sweep(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray,
                    n_points: int = 4000) -> tuple[float, float]:
    """Dense frequency sweep (log grid plus a fine grid around every pole): an independent H-inf estimate."""
    eig = np.linalg.eigvals(A)
    wmax = 10 * max(1.0, np.abs(eig).max())
    wmin = 1e-3 * max(1e-6, np.abs(eig).min())
    grids: list[np.ndarray] = [np.logspace(np.log10(wmin), np.log10(wmax), n_points), np.zeros(1)]
    for lam in eig:
        wn, sig = abs(lam), max(abs(lam.real), 1e-12)
        grids.append(abs(lam.imag) + sig * np.linspace(-5, 5, 201))
        grids.append(wn + sig * np.linspace(-5, 5, 201))
    w = np.unique(np.abs(np.concatenate(grids)))
    s = sigma_max(A, B, C, D, w)
    k = int(np.argmax(s))
    return float(s[k]), float(w[k])
