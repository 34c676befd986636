"""The running discrete controller, with bumpless transfer and anti-windup (ROS-free).

The signals, units and the discretisation of ``K`` are those of :mod:`hybrid_common.discretisation`
(``y`` the measured signals in model order, ``u`` the equivalent floor forces, times in s).
"""

from __future__ import annotations

import numpy as np
from hybrid_common.discretisation import DiscreteSystem

from active_controller.anti_windup import conditioning_gain


class DiscreteController:
    """Runs a :class:`DiscreteSystem`: ``u[k] = Cd xc[k] + Dd y[k]``, ``xc[k+1] = Ad xc[k] + Bd y[k]``.

    ``y`` in the model's sensor units (m, m/s), ``u`` in the model's force units (N).  A bumpless start
    (:meth:`initialise_bumpless`) may add a transfer offset that fades out linearly over ``blend_steps``
    samples.  With ``anti_windup`` the state update of :meth:`advance` feeds the applied (saturated) floor forces
    back through :func:`conditioning_gain`.
    """

    def __init__(self, system: DiscreteSystem, anti_windup: bool = False) -> None:
        self.system = system
        self.xc = np.zeros(system.n_states)
        self._offset = np.zeros(system.n_outputs)
        self._blend_left = 0
        self._blend_steps = 0
        self.aw_gain = conditioning_gain(system) if anti_windup else np.zeros((system.n_states, system.n_outputs))
        self._aw = bool(anti_windup and self.aw_gain.any())

    def set_anti_windup(self, on: bool) -> None:
        """Switch the saturation feedback on or off (the gain is computed once)."""
        if on and not self.aw_gain.any():
            self.aw_gain = conditioning_gain(self.system)
        self._aw = bool(on and self.aw_gain.any())

    def reset(self) -> None:
        """Zero the controller state and drop any transfer offset."""
        self.xc = np.zeros(self.system.n_states)
        self._offset = np.zeros(self.system.n_outputs)
        self._blend_left = 0

    def output(self, y: np.ndarray) -> np.ndarray:
        """Command ``u[k]`` for sample ``y`` without advancing the state (includes any fading offset)."""
        s = self.system
        u = s.Cd @ self.xc + s.Dd @ np.asarray(y, dtype=float)
        if self._blend_left > 0:
            u = u + self._offset * (self._blend_left / self._blend_steps)
        return u

    def advance(self, y: np.ndarray, u: np.ndarray | None = None, u_applied: np.ndarray | None = None) -> None:
        """``xc[k+1] = Ad xc[k] + Bd y[k]`` (+ ``L (u_applied - u)`` with anti-windup, ``u`` = :meth:`output`)."""
        s = self.system
        xc = s.Ad @ self.xc + s.Bd @ y
        if self._aw and u is not None and u_applied is not None:
            xc += self.aw_gain @ (u_applied - u)
        self.xc = xc
        if self._blend_left > 0:
            self._blend_left -= 1

    def update(self, y: np.ndarray) -> np.ndarray:
        """Command ``u[k]`` for sample ``y[k]``, then advance ``xc[k+1] = Ad xc[k] + Bd y[k]`` (no saturation)."""
        y = np.asarray(y, dtype=float)
        u = self.output(y)
        self.advance(y)
        return u

    def initialise_bumpless(self, y: np.ndarray, u_target: np.ndarray, blend_steps: int = 50,
                            rcond: float = 1e-4) -> float:
        """Choose ``xc`` so that the next command for sample ``y`` equals ``u_target`` (bumpless transfer).

        ``xc`` is the minimum-norm least-squares solution of ``Cd xc = u_target - Dd y`` over the directions
        whose singular values of ``Cd`` exceed ``rcond`` times the largest (optimal controllers often have a
        numerically rank-deficient ``Cd``; matching through the weak directions needs a huge ``xc`` whose free
        response is a far larger bump later).  Whatever is not matched (also for a static gain, ``nc = 0``)
        is added as an offset fading out linearly over ``blend_steps`` samples, so the first command is
        ``u_target`` in every case.  Returns the norm of that residual offset (force units).
        """
        s = self.system
        y = np.asarray(y, dtype=float)
        rhs = np.asarray(u_target, dtype=float) - s.Dd @ y
        if s.n_states:
            self.xc = np.linalg.lstsq(s.Cd, rhs, rcond=rcond)[0]
        else:
            self.xc = np.zeros(0)
        residual = rhs - s.Cd @ self.xc
        scale = max(1.0, float(np.linalg.norm(u_target)))
        if np.linalg.norm(residual) > 1e-12 * scale and blend_steps > 0:
            self._offset = residual
            self._blend_steps = self._blend_left = int(blend_steps)
        else:
            self._offset = np.zeros(s.n_outputs)
            self._blend_left = 0
        return float(np.linalg.norm(residual))
