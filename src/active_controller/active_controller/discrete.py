"""ROS-free numerics of the active controller: validation, the discrete controller (bumpless switching,
anti-windup).  The discretisation itself is :mod:`hybrid_common.discretisation`.

Nothing here imports rclpy; the node (:mod:`active_controller.node`) only translates messages and parameters.

Conventions are those of :mod:`hybrid_common.model`: the controller input ``y`` is the vector of measured
signals in model order (``model.sensor_names``: floor displacements in m and velocities in m/s relative to
the ground for SI models, normalised units otherwise); the controller output ``u`` is the vector of
equivalent floor forces (N, or normalised) in ``model.input_names`` order.  Times are in seconds (one
normalised time unit is one second, see docs/topic_contract.md).

The continuous design ``K`` is ``xc' = Ac xc + Bc y``, ``u = Cc xc + Dc y``.  The digital controller runs the
discrete system ``xc[k+1] = Ad xc[k] + Bd y[k]``, ``u[k] = Cd xc[k] + Dd y[k]`` obtained from ``K`` at the
sample period ``T`` by zero-order hold (``'zoh'``) or by the Tustin / bilinear transform (``'tustin'``),
docs/method.md section 9.  The command ``u[k]`` answers sample ``y[k]`` and is held constant until the next one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
from hybrid_common.discretisation import DiscreteSystem, check_method, check_period, discretise, sampled_closed_loop
from hybrid_common.model import BuildingModel
from hybrid_common.plant import Controller, build_plant, closed_loop, standard_plant

# ----------------------------------------------------------------------------------------------
# Validation of a controller
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Validation:
    """Outcome of :func:`validate_controller`: ``ok``, a human-readable ``reason`` and numeric ``info``.

    ``info`` keys: ``continuous_cl_max_real`` (largest real part of the continuous closed-loop poles, 1/s),
    ``sampled_cl_spectral_radius``, ``controller_stable`` (the controller's own ``Ac`` Hurwitz; information
    only, an optimal controller may be unstable), ``controller_max_real`` (1/s), ``nyquist_ratio``
    (fastest continuous closed-loop pole magnitude times ``T/pi``; close to or above 1 means the rate is
    too slow for that pole).
    """

    ok: bool
    reason: str
    info: dict[str, Any] = field(default_factory=dict)
    discrete: DiscreteSystem | None = None


def _as_matrix(value: Any, name: str) -> np.ndarray:
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a numeric matrix") from None
    if M.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D matrix, got {M.ndim} dimension(s)")
    return M


class PlantContext:
    """The model at the design's passive parameters ``p``: standard plant used to validate controllers."""

    def __init__(self, model: BuildingModel, p: np.ndarray) -> None:
        self.model = model
        self.p = np.asarray(p, dtype=float)
        self.sp = standard_plant(build_plant(model), self.p)

    @property
    def ny(self) -> int:
        return len(self.model.sensor_names)

    @property
    def nu(self) -> int:
        return len(self.model.input_names)


def validate_controller(K: Controller, plant: PlantContext, T: float, method: str = "zoh",
                        inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
                        stability_margin: float = 0.0, require_stable_controller: bool = False) -> Validation:
    """Check a continuous controller ``K`` before it is run digitally at period ``T`` (s) with ``method``.

    Hard checks (any failure gives ``ok=False`` and the reason): ``T`` and ``method`` valid; matrices 2-D
    and finite; shapes ``Ac (nc, nc)``, ``Bc (nc, ny)``, ``Cc (nu, nc)``, ``Dc (nu, ny)`` with ``ny`` / ``nu``
    the model's sensor / input counts; ``inputs`` / ``outputs`` (if given) equal the model's sensor and input
    names; the continuous closed loop with the model at ``p`` is stable (``hybrid_common.plant.closed_loop``;
    largest real part below ``-stability_margin``); the sampled closed loop (ZOH plant at ``T`` with the
    discretised controller) has spectral radius < 1.  The controller's own stability is reported in ``info``
    only (an optimal H2/H-infinity controller may itself be unstable).
    """
    info: dict[str, Any] = {}
    stability_margin = abs(float(stability_margin))
    try:
        method = check_method(method)
        T = check_period(T)
    except ValueError as exc:
        return Validation(False, str(exc), info)
    model = plant.model
    if inputs is not None and list(inputs) != model.sensor_names:
        return Validation(False, f"controller inputs {list(inputs)} differ from the model's sensors "
                                 f"{model.sensor_names}", info)
    if outputs is not None and list(outputs) != model.input_names:
        return Validation(False, f"controller outputs {list(outputs)} differ from the model's inputs "
                                 f"{model.input_names}", info)
    try:
        Ac, Bc, Cc, Dc = (_as_matrix(getattr(K, k), k) for k in ("Ac", "Bc", "Cc", "Dc"))
    except ValueError as exc:
        return Validation(False, str(exc), info)
    for name, M in (("Ac", Ac), ("Bc", Bc), ("Cc", Cc), ("Dc", Dc)):
        if not np.all(np.isfinite(M)):
            return Validation(False, f"{name}: contains NaN or inf", info)
    ny, nu, nc = plant.ny, plant.nu, Ac.shape[0]
    expected = {"Ac": (nc, nc), "Bc": (nc, ny), "Cc": (nu, nc), "Dc": (nu, ny)}
    for name, M in (("Dc", Dc), ("Ac", Ac), ("Bc", Bc), ("Cc", Cc)):
        if M.shape != expected[name]:
            return Validation(False, f"{name}: shape {M.shape} but {expected[name]} expected "
                                     f"(ny={ny} sensors {model.sensor_names}, nu={nu} inputs "
                                     f"{model.input_names}, nc={nc} controller states)", info)
    K = Controller(Ac, Bc, Cc, Dc)
    ctrl_max_real = float(np.max(np.linalg.eigvals(Ac).real)) if nc else -math.inf
    info["controller_stable"] = bool(ctrl_max_real < 0)
    info["controller_max_real"] = ctrl_max_real
    if require_stable_controller and not info["controller_stable"]:
        return Validation(False, f"the controller itself is unstable (largest pole real part {ctrl_max_real:.6g} 1/s): "
                                 "it would diverge whenever the loop opens (set require_stable_controller false to "
                                 "allow it)", info)
    try:
        cl = closed_loop(plant.sp, K)
    except ValueError as exc:
        return Validation(False, str(exc), info)
    eig_c = np.linalg.eigvals(cl.A)
    max_real = float(np.max(eig_c.real))
    info["continuous_cl_max_real"] = max_real
    info["nyquist_ratio"] = float(np.max(np.abs(eig_c)) * T / math.pi)
    if not max_real < -stability_margin:
        return Validation(False, f"continuous closed loop with the model at the design's p is unstable: largest "
                                 f"pole real part {max_real:.6g} 1/s (must be below {0.0 - stability_margin:g})", info)
    try:
        Kd = discretise(K, T, method)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return Validation(False, f"discretisation ({method}, T={T:g} s) failed: {exc}", info)
    if not all(np.all(np.isfinite(M)) for M in (Kd.Ad, Kd.Bd, Kd.Cd, Kd.Dd)):
        return Validation(False, f"discretisation ({method}, T={T:g} s) gave non-finite matrices", info)
    rho = float(np.max(np.abs(np.linalg.eigvals(sampled_closed_loop(plant.sp, Kd)))))
    info["sampled_cl_spectral_radius"] = rho
    if not rho < 1.0:
        return Validation(False, f"sampled closed loop ({method}, T={T:g} s) is unstable: spectral radius "
                                 f"{rho:.6g} >= 1 (sample faster or use another discretisation)", info, Kd)
    stable_txt = "stable" if info["controller_stable"] else "unstable (allowed)"
    return Validation(True, f"ok: continuous closed loop max Re {max_real:.4g} 1/s, sampled closed loop "
                            f"spectral radius {rho:.6f}, controller itself {stable_txt}", info, Kd)


# ----------------------------------------------------------------------------------------------
# Discrete controller with bumpless initialisation and anti-windup
# ----------------------------------------------------------------------------------------------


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
