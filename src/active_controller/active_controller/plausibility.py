"""Sensor plausibility: per-signal value and rate-of-change limits derived from the model (ROS-free).

**The rule.**  The default limit of a signal is the largest steady response of the *uncontrolled* structure (the
model at the design's passive parameters ``p``, no active control) to a resonant sine of ground acceleration of
amplitude ``pga`` (default 2 g): ``limit_i = pga * max_w |G_i(jw)|`` with ``G_i`` the transfer from the ground
acceleration to floor displacement ``q_i`` (m per m/s^2), velocity ``qdot_i`` or acceleration ``qddot_i``
(relative to the ground) of ``M qddot + D qdot + K q = -M 1 a_g``.  The lightly damped open-loop resonance makes
these limits generous (a lab building at 2 g: metres, not centimetres); they catch glitches, overflowed and forged
values, not large but real motion.  The rate-of-change limit bounds the change of a signal between two
consecutive valid samples by its rate limit times their stamp difference: a displacement by the velocity limit of
its floor, a velocity by the acceleration limit of its floor.  Sensor noise of the model (standard deviation, model
units) widens both by ``10 * noise``.  Every limit can be overridden (one value for all signals of a kind).

Units: the model's (m, m/s, m/s^2 for SI models).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybrid_common.model import BuildingModel
from hybrid_common.plant import structural_matrices

FAULT_IMPLAUSIBLE_VALUE = "implausible_value"
FAULT_IMPLAUSIBLE_RATE = "implausible_rate"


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
                  velocity_limit: float = 0.0, position_rate_limit: float = 0.0,
                  velocity_rate_limit: float = 0.0) -> Limits:
    """Limits for every sensor of ``model`` by the rule of the module docstring; a nonzero override replaces the
    derived value of every signal of its kind (value or rate, position or velocity)."""
    pga = float(pga)
    if not math.isfinite(pga) or pga <= 0:
        raise ValueError(f"plausibility_pga: must be a positive number, got {pga!r}")
    peak = peak_gains(model, p)
    value, rate = [], []
    for s in model.sensors:
        i = s.floor - 1
        if s.quantity == "position":
            value.append(position_limit or pga * peak["position"][i])
            rate.append(position_rate_limit or pga * peak["velocity"][i])
        else:
            value.append(velocity_limit or pga * peak["velocity"][i])
            rate.append(velocity_rate_limit or pga * peak["acceleration"][i])
    noise = 10.0 * float(model.sensor_noise)
    n = len(model.sensors)
    rule = (f"uncontrolled structure at the design's p, resonant ground sine of {pga:g} (model acceleration units)"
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
    """Checks a sample against :class:`Limits`; preallocated buffers, no allocation on the good path."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        n = len(limits.names)
        self._abs = np.zeros(n)
        self._bad = np.zeros(n, dtype=bool)
        self._bound = np.zeros(n)

    def check(self, y: np.ndarray, y_prev: np.ndarray | None, dt: float) -> tuple[str, str] | None:
        """``None`` if plausible, else ``(fault kind, detail naming the signal, value and limit)``.

        ``y_prev`` is the previous valid sample (``None``: no rate check) and ``dt`` the stamp difference (s).
        """
        lim = self.limits
        np.abs(y, out=self._abs)
        np.greater(self._abs, lim.value, out=self._bad)
        if self._bad.any():
            i = int(np.argmax(self._bad))
            return FAULT_IMPLAUSIBLE_VALUE, (f"{lim.names[i]} = {y[i]:.6g} beyond the plausible +-{lim.value[i]:.6g}")
        if y_prev is None:
            return None
        np.subtract(y, y_prev, out=self._abs)
        np.abs(self._abs, out=self._abs)
        np.multiply(lim.rate, dt, out=self._bound)
        self._bound += lim.allowance
        np.greater(self._abs, self._bound, out=self._bad)
        if self._bad.any():
            i = int(np.argmax(self._bad))
            return FAULT_IMPLAUSIBLE_RATE, (f"{lim.names[i]} changed by {y[i] - y_prev[i]:.6g} in {dt:.6g} s, "
                                            f"beyond the plausible {lim.rate[i]:.6g}/s")
        return None
