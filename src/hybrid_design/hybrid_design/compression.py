"""Exact compression of a standard plant's signals before Step A (issue 20 item 2: work at the size it needs).

A modal model of ``r`` modes (:mod:`hybrid_design.reduction`) keeps every input, measurement and output of the
full plant: 20 forces, 30 measurements and 40 performance outputs on 6 modes of a 20-story building, while
its state has ``2 r`` entries.  The Step A SDP grows with all of them (its variables ``Bh``, ``Ch``, ``Dh`` and the
sides of its LMIs), not only with the state.  Three orthonormal changes of signal coordinates remove what the
plant cannot see, without changing the optimum:

* **Measurements.** ``y = Cy x + Dyu u + Dyw w`` lies in the range of ``[Cy, Dyu, Dyw]``; with ``U`` an orthonormal
  basis of it, ``y = U U' y``: a controller of ``y~ = U' y`` is ``K = K~ U'`` and every controller of ``y`` is one of
  ``y~`` (``K = K U U'``).
* **Inputs** (when ``z2 = Dzu2 u`` with ``Dzu2 = Q R`` of full column rank, the control-energy output of this
  project's models).  With ``v = R u`` the cost is ``||v||^2``; the part of ``v`` in the null space of
  ``[Bu; Dzu1; Dyu] R^-1`` moves nothing and only costs, so the optimum has none of it: ``u = R^-1 Vr u~`` with ``Vr``
  an orthonormal basis of that matrix's row space, and ``z2~ = u~`` (``||z2~|| = ||z2||`` for every controller of the
  compressed plant).
* **Performance outputs.** ``z1`` lies in the range of ``[Cz1, Dzw1, Dzu1]``; ``z1~ = Q1' z1`` with an orthonormal
  basis ``Q1`` has the same norm, hence the same ``||T1||inf``.

For 6 modes of the 20-story building: 6 inputs, 12 measurements, 12 H-inf outputs, 6 H2 outputs (instead of
20, 30, 40 and 20).  The controller maps back as ``Ac``, ``Bc U'``, ``Su Cc``, ``Su Dc U'`` (``Su = R^-1 Vr``);
the reduced-order synthesis then checks and certifies it on the full model as before.  Not used for the
full-order Step A (the paper's building keeps exactly its results).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hybrid_common.plant import Channel, Controller, StandardPlant

RANK_RTOL = 1e-10  # singular values below this fraction of the largest one count as zero


def _range_basis(M: np.ndarray) -> np.ndarray:
    """Orthonormal basis (columns) of the range of ``M``."""
    if M.size == 0:
        return np.zeros((M.shape[0], 0))
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    return U[:, : int(np.sum(s > RANK_RTOL * max(float(s.max(initial=0.0)), 1e-300)))]


@dataclass(frozen=True)
class Compression:
    """``y~ = Ty y`` (orthonormal rows) and ``u = Su u~``; the output maps are not needed to map back."""

    Ty: np.ndarray
    Su: np.ndarray

    def controller(self, K: Controller) -> Controller:
        """The controller of the original signals from the one of the compressed plant."""
        return Controller(K.Ac, K.Bc @ self.Ty, self.Su @ K.Cc, self.Su @ K.Dc @ self.Ty)


def compress(sp: StandardPlant) -> tuple[StandardPlant, Compression]:
    """The compressed plant (module docstring) and the maps back; sizes never grow."""
    h, t = sp.hinf, sp.h2
    m = sp.Bu.shape[1]
    Ty = _range_basis(np.hstack([sp.Cy, sp.Dyu, h.Dyw, t.Dyw])).T
    if Ty.shape[0] >= sp.Cy.shape[0]:
        Ty = np.eye(sp.Cy.shape[0])
    Su = np.eye(m)
    if not t.Cz.any() and not t.Dzw.any() and t.Dzu.shape[0] >= m and np.linalg.matrix_rank(t.Dzu) == m:
        _, R = np.linalg.qr(t.Dzu)
        Ri = np.linalg.inv(R)
        Vr = _range_basis((np.vstack([sp.Bu, h.Dzu, sp.Dyu]) @ Ri).T)
        if Vr.shape[1] < m:
            Su = Ri @ Vr

    def channel(c: Channel) -> Channel:
        Dzu = c.Dzu @ Su
        Q = _range_basis(np.hstack([c.Cz, c.Dzw, Dzu]))
        if Q.shape[1] >= c.Cz.shape[0]:
            Q = np.eye(c.Cz.shape[0])
        return Channel(c.Bw, Q.T @ c.Cz, Q.T @ c.Dzw, Q.T @ Dzu, Ty @ c.Dyw)

    out = StandardPlant(sp.A, sp.Bu @ Su, Ty @ sp.Cy, Ty @ sp.Dyu @ Su, channel(h), channel(t), sp.case)
    return out, Compression(Ty, Su)
