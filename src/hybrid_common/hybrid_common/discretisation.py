"""Discretisation of a continuous controller and of the sampled closed loop (ROS-free).

The continuous design ``K`` is ``xc' = Ac xc + Bc y``, ``u = Cc xc + Dc y`` (:class:`hybrid_common.plant.Controller`;
``y`` the measured signals in model order, ``u`` the equivalent floor forces, see :mod:`hybrid_common.model`).  The
digital controller runs the discrete system ``xc[k+1] = Ad xc[k] + Bd y[k]``, ``u[k] = Cd xc[k] + Dd y[k]`` obtained
from ``K`` at the sample period ``T`` (s) by zero-order hold (``'zoh'``) or by the Tustin / bilinear transform
(``'tustin'``), docs/method.md section 9.  The command ``u[k]`` answers sample ``y[k]`` and is held constant until
the next one.  Used by the controller (to run ``K``), the testbed (to simulate it) and the design tool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .plant import Controller, StandardPlant

DISCRETISATIONS = ("zoh", "tustin")


@dataclass(frozen=True)
class DiscreteSystem:
    """Discrete controller ``xc[k+1] = Ad xc[k] + Bd y[k]``, ``u[k] = Cd xc[k] + Dd y[k]`` at period ``T`` (s).

    ``method`` is ``'zoh'`` or ``'tustin'``; ``source`` is the continuous controller it came from.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    T: float
    method: str
    source: Controller | None = None

    @property
    def n_states(self) -> int:
        return int(self.Ad.shape[0])

    @property
    def n_inputs(self) -> int:
        """Number of measured signals ``y`` (controller inputs)."""
        return int(self.Bd.shape[1])

    @property
    def n_outputs(self) -> int:
        """Number of floor forces ``u`` (controller outputs)."""
        return int(self.Cd.shape[0])


def check_method(method: str) -> str:
    """``method`` in lower case; ``ValueError`` naming the field and the allowed values otherwise."""
    m = str(method).lower()
    if m not in DISCRETISATIONS:
        raise ValueError(f"discretisation: must be one of {list(DISCRETISATIONS)}, got {method!r}")
    return m


def check_period(T: float) -> float:
    """``T`` (s) as a float; ``ValueError`` unless it is positive and finite."""
    T = float(T)
    if not math.isfinite(T) or T <= 0:
        raise ValueError(f"sample period: must be a positive finite number of seconds, got {T!r}")
    return T


def discretise(K: Controller, T: float, method: str = "zoh") -> DiscreteSystem:
    """Discretise the continuous controller ``K`` at sample period ``T`` (s).

    * ``'zoh'``: zero-order hold on the controller input ``y`` (``Ad = expm(Ac T)``,
      ``Bd = int_0^T expm(Ac s) ds Bc``, ``Cd = Cc``, ``Dd = Dc``), from the augmented-matrix exponential
      ``expm([[Ac, Bc], [0, 0]] T) = [[Ad, Bd], [0, I]]``.
    * ``'tustin'``: bilinear transform ``s = (2/T)(z-1)/(z+1)``: with ``E = I - Ac T/2``,
      ``Ad = E^-1 (I + Ac T/2)``, ``Bd = E^-1 Bc T``, ``Cd = Cc E^-1``, ``Dd = Dc + Cc E^-1 Bc T/2``
      (linear solves, no explicit inverse).

    Both are the computations ``scipy.signal.cont2discrete`` makes (``'zoh'``; ``'bilinear'`` = ``'gbt'`` with
    ``alpha = 1/2``), written with :mod:`scipy.linalg` here so that a process discretising a controller does not
    import :mod:`scipy.signal` (it pulls in scipy.stats, scipy.interpolate, ...: about half of a node's start-up).
    """
    method = check_method(method)
    T = check_period(T)
    Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (K.Ac, K.Bc, K.Cc, K.Dc))
    nc, nu, ny = K.Ac.shape[0], K.Dc.shape[0], K.Dc.shape[1]
    if nc == 0:
        return DiscreteSystem(np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((nu, 0)), np.array(K.Dc, float),
                              T, method, K)
    if method == "zoh":
        M = np.zeros((nc + ny, nc + ny))
        M[:nc, :nc], M[:nc, nc:] = Ac, Bc
        E = sla.expm(M * T)
        Ad, Bd, Cd, Dd = E[:nc, :nc], E[:nc, nc:], Cc, Dc
    else:
        ima = np.eye(nc) - (T / 2) * Ac
        Ad = sla.solve(ima, np.eye(nc) + (T / 2) * Ac)
        Bd = sla.solve(ima, T * Bc)
        Cd = sla.solve(ima.T, Cc.T).T
        Dd = Dc + 0.5 * (Cc @ Bd)
    return DiscreteSystem(np.array(Ad), np.array(Bd), np.array(Cd), np.array(Dd), T, method, K)


def zoh_plant(sp: StandardPlant, T: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation ``(Phi, Gamma)`` of the plant ``x' = A x + Bu u`` at period ``T`` (s).

    Uses the augmented-matrix exponential ``expm([[A, Bu], [0, 0]] T) = [[Phi, Gamma], [0, I]]``.
    """
    n, m = sp.Bu.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = sp.A
    M[:n, n:] = sp.Bu
    E = sla.expm(M * check_period(T))
    return E[:n, :n], E[:n, n:]


def sampled_closed_loop(sp: StandardPlant, Kd: DiscreteSystem) -> np.ndarray:
    """State matrix of the sampled closed loop: ZOH plant at ``Kd.T`` with the discrete controller ``Kd``.

    Sample ``k`` measures ``y[k] = Cy x[k] + Dyu u(t_k-)`` and the command ``u[k]`` is held over
    ``[t_k, t_{k+1})`` (the lock-step timing of docs/topic_contract.md).  State ``[x; xc]``; if ``Dyu != 0``
    the held input ``u[k-1]`` is appended to the state.
    """
    Phi, Gam = zoh_plant(sp, Kd.T)
    Ad, Bd, Cd, Dd = Kd.Ad, Kd.Bd, Kd.Cd, Kd.Dd
    Cy, Dyu = sp.Cy, sp.Dyu
    n, nc, m = Phi.shape[0], Ad.shape[0], Gam.shape[1]
    if not Dyu.any():
        return np.block([[Phi + Gam @ Dd @ Cy, Gam @ Cd],
                         [Bd @ Cy, Ad]])
    # u[k] = Dd Cy x + Cd xc + Dd Dyu u_prev
    U = np.hstack([Dd @ Cy, Cd, Dd @ Dyu])
    Acl = np.zeros((n + nc + m, n + nc + m))
    Acl[:n] = np.hstack([Phi, np.zeros((n, nc)), np.zeros((n, m))]) + Gam @ U
    Acl[n:n + nc] = np.hstack([Bd @ Cy, Ad, Bd @ Dyu])
    Acl[n + nc:] = U
    return Acl
