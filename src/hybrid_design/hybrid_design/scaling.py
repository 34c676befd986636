"""Diagonal scaling of the standard plant before an SDP (issue 10 item 3: SI data spans 1e-6 .. 1e8).

``x = T x~``, ``u = Su u~``, ``y = Sy y~`` with diagonal powers of two (exact in floating point; ``w`` and ``z``
are not scaled, so ``||T1||inf``, ``gamma1`` and the H2 bound are unchanged):

* ``Su``: each force in units of ``1 / (its H2 weight)`` (``z2 = weight u = u~``): the control weight becomes 1;
* ``T``: the balancing of ``A`` (``scipy.linalg.matrix_balance``, LAPACK ``gebal`` without permutation);
* ``Sy``: each measurement row of ``Cy T`` scaled to unit norm.

The controller ``K~`` of the scaled plant maps ``y~ -> u~``; in the original units ``Ac = Ac~``, ``Bc = Bc~ Sy^-1``,
``Cc = Su Cc~``, ``Dc = Su Dc~ Sy^-1``, and the closed-loop Lyapunov matrix is ``P = diag(T, I) P~ diag(T, I)``.
On the paper's (normalised) building every factor is 1: its results are bit-for-bit those without scaling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from hybrid_common.plant import Channel, Controller, StandardPlant


@dataclass(frozen=True)
class Scaling:
    """Diagonals of ``T`` (states), ``Su`` (inputs), ``Sy`` (measurements)."""

    t: np.ndarray
    su: np.ndarray
    sy: np.ndarray

    @property
    def identity(self) -> bool:
        return bool(np.all(self.t == 1.0) and np.all(self.su == 1.0) and np.all(self.sy == 1.0))

    def controller(self, K: Controller) -> Controller:
        """Controller in the original units from the one of the scaled plant."""
        return Controller(K.Ac, K.Bc / self.sy[None, :], self.su[:, None] * K.Cc,
                          self.su[:, None] * K.Dc / self.sy[None, :])

    def lyapunov(self, P: np.ndarray) -> np.ndarray:
        """Closed-loop ``P`` on ``[x; xc]`` in the original units from the scaled ``P~``."""
        d = np.concatenate([self.t, np.ones(P.shape[0] - len(self.t))])
        return d[:, None] * P * d[None, :]


def _pow2(v: np.ndarray) -> np.ndarray:
    """Nearest power of two of each positive entry (1 for zero or non-finite entries)."""
    v = np.asarray(v, dtype=float)
    out = np.ones_like(v)
    ok = np.isfinite(v) & (v > 0)
    out[ok] = 2.0 ** np.round(np.log2(v[ok]))
    return out


def scaling_for(sp: StandardPlant) -> Scaling:
    """The diagonal scaling described in the module docstring."""
    n, m = sp.A.shape[0], sp.Bu.shape[1]
    weights = np.linalg.norm(sp.h2.Dzu, axis=0) if sp.h2.Dzu.size else np.ones(m)
    su = _pow2(np.where(weights > 0, 1.0 / np.where(weights > 0, weights, 1.0), 1.0))
    try:
        _, (t, _) = sla.matrix_balance(sp.A, permute=False, separate=True)
        t = np.asarray(t, dtype=float)
    except (ValueError, np.linalg.LinAlgError):
        t = np.ones(n)
    rows = np.linalg.norm(sp.Cy * t[None, :], axis=1)
    sy = _pow2(rows)
    return Scaling(t, su, sy)


def scaled_plant(sp: StandardPlant, s: Scaling) -> StandardPlant:
    """The standard plant in the scaled variables ``x~, u~, y~`` (``w``, ``z`` unchanged)."""
    ti, t = 1.0 / s.t, s.t
    syi = 1.0 / s.sy

    def chan(c: Channel) -> Channel:
        return Channel(ti[:, None] * c.Bw, c.Cz * t[None, :], c.Dzw, c.Dzu * s.su[None, :], syi[:, None] * c.Dyw)

    return StandardPlant(ti[:, None] * sp.A * t[None, :], ti[:, None] * sp.Bu * s.su[None, :],
                         syi[:, None] * sp.Cy * t[None, :], syi[:, None] * sp.Dyu * s.su[None, :],
                         chan(sp.hinf), chan(sp.h2), sp.case)
