"""Exact sampling of a continuous LTI system with a held input, a ramped input and a transport delay (ROS-free).

The continuous system is ``x' = A x + Bu u + Bw w``.  The command ``u`` is issued at the sample instants
``t_k = k T`` (``u_k``), held constant for one period (zero-order hold) and reaches the system after a transport
delay ``tau = (d + f) T`` with ``d`` a whole number of samples and ``0 <= f < 1`` (fractional samples allowed).
Over ``[t_k, t_{k+1})`` the system therefore sees ``u_{k-d-1}`` on ``[t_k, t_k + f T)`` and ``u_{k-d}`` on
``[t_k + f T, t_{k+1})`` (the modified z-transform: the period splits at the fraction ``f``).  The second input
``w`` (the ground acceleration) is linear between its samples (first-order hold) and is not delayed.  Both
sub-intervals are integrated exactly with one matrix exponential each (:func:`hold_integrals`), so::

    x_{k+1} = Phi x_k + G_old u_{k-d-1} + G_new u_{k-d} + Gw0 w_k + Gw1 (w_{k+1} - w_k)

holds exactly.  :func:`delay_augmented` turns this into an ordinary discrete-time system whose state carries the
``d + 1`` past commands (a shift register: the delay as a discrete-time augmentation, not a Pade guess).
Units: ``T`` and the delay in seconds (or the model's time unit); the others are those of the system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

#: A delay within this fraction of a sample of a whole number of samples is taken as that whole number (so that
#: ``2 T`` does not become ``1 T + 0.9999999 T`` through round-off).
WHOLE_SAMPLE_TOLERANCE = 1e-9


def hold_integrals(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact integrals over one interval of length ``h``: ``(Phi, Gamma0, Gamma1)`` such that, for
    ``u(t) = u_0 + (u_1 - u_0)(t - t_0)/h``, ``x(t_0 + h) = Phi x(t_0) + Gamma0 u_0 + Gamma1 (u_1 - u_0)``.

    ``Phi = e^{A h}``, ``Gamma0 = int_0^h e^{A s} ds B`` (the ZOH input matrix),
    ``Gamma1 = int_0^h e^{A (h-s)} (s/h) ds B``; all three come from one ``expm`` of
    ``[[A, B, 0], [0, 0, I/h], [0, 0, 0]] h``.  ``h = 0`` gives ``(I, 0, 0)``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    if h == 0.0:
        return np.eye(n), np.zeros((n, m)), np.zeros((n, m))
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"interval: must be a finite number >= 0 (s), got {h!r}")
    big = np.zeros((n + 2 * m, n + 2 * m))
    big[:n, :n] = A * h
    big[:n, n:n + m] = B * h
    big[n:n + m, n + m:] = np.eye(m)
    E = scipy.linalg.expm(big)
    return E[:n, :n], E[:n, n:n + m], E[:n, n + m:]


def split_delay(delay: float, T: float) -> tuple[int, float]:
    """``(d, f)`` with ``delay = (d + f) T``, ``d >= 0`` whole samples and ``0 <= f < 1``.

    Raises ``ValueError`` naming the field for a negative or non-finite delay or a bad period.
    """
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"sample period: must be a finite number > 0 (s), got {T!r}")
    if not (math.isfinite(delay) and delay >= 0):
        raise ValueError(f"delay: must be a finite number >= 0 (s), got {delay!r}")
    ratio = delay / T
    d = int(math.floor(ratio))
    f = ratio - d
    if f > 1.0 - WHOLE_SAMPLE_TOLERANCE:
        d, f = d + 1, 0.0
    elif f < WHOLE_SAMPLE_TOLERANCE:
        f = 0.0
    return d, f


@dataclass(frozen=True)
class DelayedSampling:
    """The exact one-period map ``x_{k+1} = Phi x_k + G_old u_{k-d-1} + G_new u_{k-d} + Gw0 w_k + Gw1 dw_k``.

    ``T`` period (s), ``delay`` = ``(d + frac) T`` (s).  ``G_old`` is zero when ``frac = 0``.  ``Gw0``/``Gw1`` have
    zero columns when the system has no second input.
    """

    Phi: np.ndarray
    G_old: np.ndarray
    G_new: np.ndarray
    Gw0: np.ndarray
    Gw1: np.ndarray
    T: float
    d: int
    frac: float

    @property
    def delay(self) -> float:
        """Transport delay (s)."""
        return (self.d + self.frac) * self.T


def sample_with_delay(A: np.ndarray, Bu: np.ndarray, T: float, delay: float = 0.0,
                      Bw: np.ndarray | None = None) -> DelayedSampling:
    """Exact sampling of ``x' = A x + Bu u(t - delay) + Bw w`` at period ``T`` (module docstring)."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    Bu = np.asarray(Bu, dtype=float).reshape(n, -1)
    Bw = np.zeros((n, 0)) if Bw is None else np.asarray(Bw, dtype=float).reshape(n, -1)
    m = Bu.shape[1]
    d, f = split_delay(float(delay), float(T))
    B = np.hstack([Bu, Bw])
    h1, h2 = f * T, (1.0 - f) * T
    P1, G01, G11 = hold_integrals(A, B, h1)
    P2, G02, G12 = hold_integrals(A, B, h2)
    # first sub-interval: u_{k-d-1}, w from w_k with slope; second: u_{k-d}, w from w_k + f dw to w_{k+1}
    Phi = P2 @ P1
    G_old = P2 @ G01[:, :m]
    G_new = G02[:, :m]
    Gw0 = P2 @ G01[:, m:] + G02[:, m:]
    Gw1 = f * (P2 @ G11[:, m:]) + f * G02[:, m:] + (1.0 - f) * G12[:, m:]
    return DelayedSampling(Phi, G_old, G_new, Gw0, Gw1, float(T), d, f)


@dataclass(frozen=True)
class AugmentedSampled:
    """Discrete-time system with the delay as states: ``xi = [x; u_{k-1}; ...; u_{k-d-1}]``.

    ``xi_{k+1} = F xi_k + Gu u_k + Gw0 w_k + Gw1 (w_{k+1} - w_k)``; ``n_plant`` rows/columns of ``xi`` are ``x``,
    then ``d + 1`` blocks of ``m`` past commands (newest first).
    """

    F: np.ndarray
    Gu: np.ndarray
    Gw0: np.ndarray
    Gw1: np.ndarray
    n_plant: int
    n_inputs: int
    blocks: int

    def plant_state(self, xi: np.ndarray) -> np.ndarray:
        """The plant part ``x`` of an augmented state."""
        return xi[:self.n_plant]

    def past_command(self, xi: np.ndarray, age: int) -> np.ndarray:
        """``u_{k-age}`` stored in ``xi`` (``1 <= age <= blocks``)."""
        if not 1 <= age <= self.blocks:
            raise ValueError(f"age: must be in [1, {self.blocks}], got {age}")
        start = self.n_plant + (age - 1) * self.n_inputs
        return xi[start:start + self.n_inputs]


def delay_augmented(s: DelayedSampling) -> AugmentedSampled:
    """The shift-register form of ``s`` (``d + 1`` stored commands; the oldest feeds ``G_old``)."""
    n, m = s.G_new.shape
    blocks = s.d + 1
    N = n + blocks * m
    F = np.zeros((N, N))
    Gu = np.zeros((N, m))
    F[:n, :n] = s.Phi
    old = n + s.d * m  # u_{k-d-1}: the last block
    F[:n, old:old + m] += s.G_old
    if s.d == 0:
        Gu[:n] += s.G_new
    else:
        new = n + (s.d - 1) * m  # u_{k-d}
        F[:n, new:new + m] += s.G_new
    Gu[n:n + m] = np.eye(m)  # newest block <- u_k
    for b in range(1, blocks):  # block b <- block b-1
        F[n + b * m:n + (b + 1) * m, n + (b - 1) * m:n + b * m] = np.eye(m)
    mw = s.Gw0.shape[1]
    Gw0 = np.vstack([s.Gw0, np.zeros((blocks * m, mw))])
    Gw1 = np.vstack([s.Gw1, np.zeros((blocks * m, mw))])
    return AugmentedSampled(F, Gu, Gw0, Gw1, n, m, blocks)
