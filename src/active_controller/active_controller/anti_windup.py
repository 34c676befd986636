"""Anti-windup of the discrete controller: the back-calculation (conditioning) gain (ROS-free).

The controller state is fed the applied (saturated) floor forces through this gain (N in, controller state out),
see :class:`active_controller.discrete_controller.DiscreteController`.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from hybrid_common.discretisation import DiscreteSystem

#: Weight of the conditioning gain's dual Riccati equation relative to ``||Cd||^2`` (see :func:`conditioning_gain`).
CONDITIONING_RELATIVE_WEIGHT = 0.1


def conditioning_gain(system: DiscreteSystem, relative_weight: float = CONDITIONING_RELATIVE_WEIGHT) -> np.ndarray:
    """Back-calculation gain ``L`` (``nc x nu``) of the conditioned (Hanus / observer-form) controller.

    The controller state is updated with the applied floor forces ``u_a`` (after saturation):
    ``xc[k+1] = Ad xc[k] + Bd y[k] + L (u_a[k] - u[k])``, identical to the linear controller while nothing
    saturates.  ``L`` is the steady Kalman-like gain of the dual discrete Riccati equation for ``(Ad, Cd)`` with
    ``Q = I`` and ``R = relative_weight * ||Cd||_2^2 I``, so ``Ad - L Cd`` is Schur stable whenever ``(Ad, Cd)`` is
    detectable: the state then stays bounded under saturation even for an unstable controller.  The weight is
    moderate (0.1): a near-deadbeat gain (``1e-6``) is high-gain and, for strong designs of the lab building, drove
    the requested forces beyond 100 times the actuators' capacity once they saturated.  Returns a zero gain (no
    conditioning) for a static gain or when the Riccati equation has no stabilising solution.
    """
    nc, nu = system.n_states, system.n_outputs
    L = np.zeros((nc, nu))
    if nc == 0 or not system.Cd.any():
        return L
    Ad, Cd = system.Ad, system.Cd
    R = relative_weight * float(np.linalg.norm(Cd, 2)) ** 2 * np.eye(nu)
    try:
        P = sla.solve_discrete_are(Ad.T, Cd.T, np.eye(nc), R)
        gain = Ad @ P @ Cd.T @ np.linalg.inv(Cd @ P @ Cd.T + R)
    except (np.linalg.LinAlgError, ValueError):
        return L
    if not np.all(np.isfinite(gain)) or np.max(np.abs(np.linalg.eigvals(Ad - gain @ Cd))) >= 1.0:
        return L
    return gain
