"""Sensor plausibility: per-signal value and rate-of-change limits derived from the model (ROS-free).

**The rule.**  A signal's limit is ``margin`` (default 3) times its expected peak response to the design ground
motion: the closed loop the controller runs (the model at the design's passive parameters ``p`` with the controller
``K``) under stationary Kanai-Tajimi ground acceleration (the model's ``ground_filter``, else
``hybrid_common.constants.KANAI_TAJIMI_DEFAULTS``) scaled so that its peak is ``pga``:
``limit_i = margin * pga * rms(y_i) / rms(a_g)`` from the closed-loop covariance (a Lyapunov equation,
:func:`response_ratios`; the peak factors of the response and of the ground motion are taken equal).  ``pga`` is
the design PGA of the run (``plausibility_pga``; the testbed launcher sets it to the run's ground-motion PGA).
For the lab building at 0.15 g the limits are centimetres where the response is millimetres, so an offset or a
drifting channel is caught at millimetres; a ground motion well beyond the design PGA is refused too (raise
``plausibility_pga`` or ``plausibility_margin`` for it).  The rate-of-change limit bounds the change of a signal
between two consecutive valid samples by ``margin * pga * rms(dy_i/dt) / rms(a_g)`` times their stamp
difference.  Sensor noise of the model (standard deviation, model units) widens both by ``10 * noise``.  Every
limit can be overridden (one value for all signals of a kind).

Units: the model's (m, m/s, m/s^2 for SI models).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybrid_common.constants import KANAI_TAJIMI_DEFAULTS
from hybrid_common.model import BuildingModel
from hybrid_common.plant import (
    Controller,
    StandardPlant,
    build_plant,
    closed_loop,
    kanai_tajimi_filter,
    standard_plant,
    structural_matrices,
)
from scipy.linalg import solve_continuous_lyapunov

FAULT_IMPLAUSIBLE_VALUE = "implausible_value"
FAULT_IMPLAUSIBLE_RATE = "implausible_rate"
#: Default multiple of the expected peak response a plausibility limit allows (``plausibility_margin``).
DEFAULT_MARGIN = 3.0


def peak_gains(model: BuildingModel, p: np.ndarray, n_grid: int = 1500) -> dict[str, np.ndarray]:
    """Peak over frequency of ``|G(jw)|`` from ground acceleration to every floor's ``q``, ``qdot``, ``qddot``.

    Evaluated on a logarithmic grid from a hundredth of the lowest to a hundred times the highest natural
    frequency, refined around every natural frequency (``+-10 %`` in 401 points) where lightly damped peaks lie.
    Returns ``{"position": (N,), "velocity": (N,), "acceleration": (N,)}`` (s^2, s, 1).
    """
    M, D, K = structural_matrices(model, np.asarray(p, dtype=float))
    w_n = np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(M, K))).real)
    w_n = w_n[w_n > 0]
    lo, hi = (w_n.min(), w_n.max()) if w_n.size else (1e-3, 1e3)
    grid = [np.logspace(np.log10(lo / 100.0), np.log10(hi * 100.0), n_grid)]
    grid += [w * np.linspace(0.9, 1.1, 401) for w in w_n]
    w_all = np.unique(np.concatenate(grid))
    rhs = M @ np.ones(M.shape[0])
    peak = {"position": np.zeros(M.shape[0]), "velocity": np.zeros(M.shape[0]), "acceleration": np.zeros(M.shape[0])}
    for w in w_all:
        g = np.abs(np.linalg.solve(K - w * w * M + 1j * w * D, rhs))
        np.maximum(peak["position"], g, out=peak["position"])
        np.maximum(peak["velocity"], w * g, out=peak["velocity"])
        np.maximum(peak["acceleration"], w * w * g, out=peak["acceleration"])
    return peak


def response_ratios(sp: StandardPlant, K: Controller, ground: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Stationary RMS of every measured signal ``y_i`` and of its rate ``dy_i/dt`` per unit RMS ground acceleration,
    for the closed loop of ``sp`` with ``K`` (``K`` zero: the structure alone) under Kanai-Tajimi ground motion of
    ``ground = (omega_g rad/s, zeta_g)`` (the ratio does not depend on the intensity).

    The Lyapunov equation ``Aa P + P Aa' + Ba Ba' = 0`` of the closed loop driven by the filter gives the
    covariance; ``y = Cy x + Dyu Cc xc + Dyw a_g`` (``Dc Dyu = 0``, :func:`hybrid_common.plant.closed_loop`; the
    ground acceleration is the first disturbance), ``dy/dt = C (A x + B a_g)`` (signals with ``Dyw = 0``: floor
    displacements and velocities; a signal fed through from ``a_g`` has no finite rate RMS under this filter and
    gets ``inf``).  Returns ``(value, rate)`` (model sensor order; s^2 and s for a displacement)."""
    cl = closed_loop(sp, K)
    A, B = cl.A, cl.hinf[0][:, :1]
    C = np.hstack([sp.Cy, sp.Dyu @ K.Cc])
    D = sp.hinf.Dyw[:, :1]
    Af, Bf, Cf = kanai_tajimi_filter(ground[0], ground[1], 1.0)
    n = A.shape[0]
    Aa = np.block([[A, B @ Cf], [np.zeros((2, n)), Af]])
    Ba = np.vstack([np.zeros((n, 1)), Bf])
    P = solve_continuous_lyapunov(Aa, -Ba @ Ba.T)
    ag_rms = math.sqrt(float((Cf @ P[n:, n:] @ Cf.T)[0, 0]))
    Cv = np.hstack([C, D @ Cf])
    Cr = np.hstack([C @ A, C @ B @ Cf])
    value = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", Cv, P, Cv), 0.0)) / ag_rms
    rate = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", Cr, P, Cr), 0.0)) / ag_rms
    rate[np.abs(D[:, 0]) > 0] = math.inf
    return value, rate


@dataclass(frozen=True)
class Limits:
    """Per-signal limits in model sensor order: ``|y_i| <= value_i`` and
    ``|y_i[k] - y_i[k-1]| <= rate_i * dt + allowance_i`` (``dt`` the stamp difference, s)."""

    names: tuple[str, ...]
    value: np.ndarray
    rate: np.ndarray
    allowance: np.ndarray
    rule: str


def derive_limits(model: BuildingModel, p: np.ndarray, pga: float, position_limit: float = 0.0,
                  velocity_limit: float = 0.0, position_rate_limit: float = 0.0, velocity_rate_limit: float = 0.0,
                  *, controller: Controller | None = None, margin: float = DEFAULT_MARGIN,
                  sp: StandardPlant | None = None) -> Limits:
    """Limits for every sensor of ``model`` by the rule of the module docstring: the closed loop with ``controller``
    (None: the structure alone) at passive parameters ``p`` (``sp``: its standard plant, if already built), design
    ground motion of peak ``pga`` (model acceleration units), ``margin`` times the expected peak response; a
    nonzero override replaces the derived value of every signal of its kind (value or rate, position or
    velocity).  Raises ``ValueError`` naming ``plausibility_pga`` / ``plausibility_margin``."""
    pga, margin = float(pga), float(margin)
    if not math.isfinite(pga) or pga <= 0:
        raise ValueError(f"plausibility_pga: must be a positive number, got {pga!r}")
    if not math.isfinite(margin) or margin < 1.0:
        raise ValueError(f"plausibility_margin: must be a number >= 1, got {margin!r}")
    p = np.asarray(p, dtype=float)
    if sp is None:
        sp = standard_plant(build_plant(model), p)
    K = controller if controller is not None else Controller.zero(len(model.input_names), len(model.sensor_names))
    gf = model.ground_filter
    ground = (gf.omega_g, gf.zeta_g) if gf is not None else KANAI_TAJIMI_DEFAULTS[:2]
    ratio_value, ratio_rate = response_ratios(sp, K, ground)
    scale = margin * pga
    value, rate = [], []
    for i, s in enumerate(model.sensors):
        override_value = position_limit if s.quantity == "position" else velocity_limit
        override_rate = position_rate_limit if s.quantity == "position" else velocity_rate_limit
        value.append(override_value or scale * ratio_value[i])
        rate.append(override_rate or scale * ratio_rate[i])
    noise = 10.0 * float(model.sensor_noise)
    n = len(model.sensors)
    rule = (f"{margin:g} x the expected peak response of the {'closed loop' if controller is not None else 'structure'}"
            f" at the design's p to Kanai-Tajimi ground motion (omega_g {ground[0]:g} rad/s, zeta_g {ground[1]:g}) "
            f"of peak {pga:g} (model acceleration units)"
            + (f", overrides: {position_limit=:g} {velocity_limit=:g} {position_rate_limit=:g} "
               f"{velocity_rate_limit=:g}" if any((position_limit, velocity_limit, position_rate_limit,
                                                    velocity_rate_limit)) else ""))
    return Limits(tuple(model.sensor_names), np.array(value, float) + noise, np.array(rate, float),
                  np.full(n, noise), rule)


def story_force_capacity(model: BuildingModel, p: np.ndarray, max_story_force: np.ndarray,
                         pga: float = 2.0 * 9.80665) -> np.ndarray:
    """Capacity of each actuator's story force (N) for the controller's overload test: the device limit, or for
    an unlimited device the elastic force of its story (stiffness with the design's added stiffness) at the
    largest plausible displacement (``pga`` times the largest peak displacement gain of any floor)."""
    p = np.asarray(p, dtype=float)
    q_max = float(pga) * float(peak_gains(model, p)["position"].max())
    k_story = np.array(model.story_stiffness, dtype=float)
    for dev, v in zip(model.devices, p):
        if dev.kind == "stiffness":
            k_story[dev.location - 1] += v
    cap = np.asarray(max_story_force, dtype=float).copy()
    for a, act in enumerate(model.actuators):
        if not np.isfinite(cap[a]):
            cap[a] = k_story[act.story - 1] * q_max
    return cap


class PlausibilityCheck:
    """Checks a sample against :class:`Limits`; the bounds kept as Python floats (a few small NumPy operations
    per sample cost more than the comparisons themselves), no allocation beyond the sample's list."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self._value = [float(v) for v in limits.value]
        self._rate = [float(v) for v in limits.rate]
        self._allowance = [float(v) for v in limits.allowance]

    def check(self, y: np.ndarray, y_prev: np.ndarray | None, dt: float) -> tuple[str, str] | None:
        """``None`` if plausible, else ``(fault kind, detail naming the signal, value and limit)``.

        ``y_prev`` is the previous valid sample (``None``: no rate check) and ``dt`` the stamp difference (s).
        """
        lim = self.limits
        yl: list[float] = y.tolist()
        for i, (v, bound) in enumerate(zip(yl, self._value)):
            if abs(v) > bound:
                return FAULT_IMPLAUSIBLE_VALUE, (f"{lim.names[i]} = {y[i]:.6g} beyond the plausible "
                                                 f"+-{lim.value[i]:.6g}")
        if y_prev is None:
            return None
        return self._rate_check(yl, y, y_prev, dt)

    def check_rate(self, y: np.ndarray, y_prev: np.ndarray, dt: float) -> tuple[str, str] | None:
        """The rate part of :meth:`check` alone, for a sample whose values passed it already (``check(y, None,
        0.0)``): ``check(y, y_prev, dt)`` is then exactly this."""
        return self._rate_check(y.tolist(), y, y_prev, dt)

    def _rate_check(self, yl: list[float], y: np.ndarray, y_prev: np.ndarray, dt: float) -> tuple[str, str] | None:
        lim = self.limits
        for i, (v, vp, rate, allowance) in enumerate(zip(yl, y_prev.tolist(), self._rate, self._allowance)):
            if abs(v - vp) > rate * dt + allowance:
                return FAULT_IMPLAUSIBLE_RATE, (f"{lim.names[i]} changed by {y[i] - y_prev[i]:.6g} in {dt:.6g} s, "
                                                f"beyond the plausible {lim.rate[i]:.6g}/s")
        return None
