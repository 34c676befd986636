"""Model-free cross-check: input-output subspace identification (PO-MOESP) of a record (ROS-free).

Past-output MOESP (Verhaegen 1994; Katayama, *Subspace Methods for System Identification*, 2005, ch. 9) on the
record's inputs ``u = [a_g, f_j ...]`` (the ground acceleration and every floor force that is not identically
zero) and its measured channels ``y``:

1. Block Hankel matrices of ``s`` block rows of the past (``U_p``, ``Y_p``) and future (``U_f``, ``Y_f``) data;
   the instrument ``Z = [U_p; Y_p]`` removes the measurement noise.
2. LQ factorisation ``[U_f; Z; Y_f] = L Q'``; the extended observability matrix ``Gamma_s`` spans the first ``n``
   left singular vectors of ``L_32`` (the part of ``Y_f`` explained by ``Z`` orthogonal to ``U_f``).
3. ``C`` is the first block row of ``Gamma_s``; ``A`` solves the shift equation ``Gamma_s[:-l] A = Gamma_s[l:]``
   in least squares.

The discrete eigenvalues ``mu`` of ``A`` give the continuous ones ``lambda = ln(mu) / h``: natural frequency
``|lambda| / 2 pi`` (Hz), damping ratio ``-Re(lambda) / |lambda|``; the mode shapes are the displacement rows (or
else the velocity rows) of ``C`` times the eigenvectors.  The record is first decimated (zero-phase filter on
inputs and outputs alike, which leaves their relation unchanged) to about ``OVERSAMPLING`` samples per period of
the highest expected mode: at 500 Hz a 1.5 Hz mode sits at ``|mu| - 1 ~ 1e-4`` and its angle is poorly
resolved.  The order ``n`` is ``2 N`` (the model's state dimension) unless given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from .identification_model import normalise_shapes
from .identification_record import IdentificationRecord

#: samples per period of the highest expected mode after decimation
OVERSAMPLING = 10.0
#: block rows of the past and future Hankel matrices
BLOCK_ROWS = 15


@dataclass(frozen=True)
class SubspaceResult:
    """Modes of the identified ``(A, C)``, lowest frequency first: frequencies (Hz), damping ratios, real mode
    shapes ``(N, n/2)`` (floor 1 first, largest entry +1), the normalised singular values of ``L_32`` (the order's
    evidence), the sample period used (s) and the decimation factor."""

    frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    shapes: np.ndarray
    singular_values: np.ndarray
    dt: float
    decimation: int


def _hankel(x: np.ndarray, start: int, rows: int, cols: int) -> np.ndarray:
    """Block Hankel matrix of ``x`` (samples x channels): block row ``i`` is ``x[start+i : start+i+cols].T``."""
    return np.vstack([x[start + i:start + i + cols].T for i in range(rows)])


def po_moesp(u: np.ndarray, y: np.ndarray, order: int, block_rows: int = BLOCK_ROWS) -> tuple[np.ndarray, ...]:
    """``(A, C, normalised singular values)`` of PO-MOESP for inputs ``u`` ``(K, m)`` and outputs ``y`` ``(K, l)``."""
    K, m = u.shape
    ly = y.shape[1]
    s = block_rows
    cols = K - 2 * s + 1
    if cols < 4 * s * (m + ly):
        raise ValueError(f"subspace: the record is too short ({K} samples) for {s} block rows")
    Up, Uf = _hankel(u, 0, s, cols), _hankel(u, s, s, cols)
    Yp, Yf = _hankel(y, 0, s, cols), _hankel(y, s, s, cols)
    H = np.vstack([Uf, Up, Yp, Yf]) / np.sqrt(cols)
    R = np.asarray(np.linalg.qr(H.T, mode="r"))  # mode "r": R alone (the stub types it as the (Q, R) pair)
    L = R.T
    a, b = s * m, s * m + s * (m + ly)
    L32 = L[b:, a:b]
    Us, sv, _ = np.linalg.svd(L32, full_matrices=False)
    if not sv[0] > 0:
        raise ValueError("subspace: the outputs hold nothing the past data explains (no excitation)")
    G = Us[:, :order] * np.sqrt(sv[:order])
    C = G[:ly]
    A = np.linalg.lstsq(G[:-ly], G[ly:], rcond=None)[0]
    return A, C, sv / sv[0]


def identify_subspace(rec: IdentificationRecord, order: int, f_max_hz: float,
                      block_rows: int = BLOCK_ROWS) -> SubspaceResult:
    """Modes of ``rec`` by PO-MOESP of order ``order``; ``f_max_hz``: the highest expected natural frequency (Hz,
    e.g. 1.5 times the nominal model's), which sets the decimation."""
    factor = max(1, int(np.floor(1.0 / (rec.dt * OVERSAMPLING * f_max_hz))))
    cols = [rec.a_g[:, None]] + [rec.floor_forces[:, [j]] for j in range(rec.floor_forces.shape[1])
                                   if np.any(rec.floor_forces[:, j] != 0)]
    u = np.hstack(cols)
    y = rec.stacked_outputs()
    if not np.any(u != 0) or not np.any(y != 0):
        raise ValueError("subspace: the record has no excitation or no response")
    scale_u = np.where(u.std(axis=0) > 0, u.std(axis=0), 1.0)
    scale_y = np.where(y.std(axis=0) > 0, y.std(axis=0), 1.0)
    u, y = u / scale_u, y / scale_y
    if factor > 1:
        u = scipy.signal.decimate(u, factor, axis=0, ftype="fir", zero_phase=True)
        y = scipy.signal.decimate(y, factor, axis=0, ftype="fir", zero_phase=True)
    h = rec.dt * factor
    A, C, sv = po_moesp(u, y, order, block_rows)
    mu, V = np.linalg.eig(A)
    lam = np.log(mu.astype(complex)) / h
    keep = np.flatnonzero(lam.imag > 0)
    keep = keep[np.argsort(np.abs(lam[keep]))]
    n_floors = rec.floor_forces.shape[1]
    channels = list(rec.outputs)
    first = channels.index("q") if "q" in channels else (channels.index("qdot") if "qdot" in channels else 0)
    rows = slice(first * n_floors, (first + 1) * n_floors)
    shapes = (C[rows] * scale_y[rows, None]) @ V[:, keep]
    return SubspaceResult(np.abs(lam[keep]) / (2 * np.pi), -lam[keep].real / np.abs(lam[keep]),
                          normalise_shapes(shapes), sv[:2 * order], h, factor)
