"""The sampled closed loop of a design with actuator dynamics and a transport delay (ROS-free).

Shared by the design margins (``hybrid_design.margins``), the controller node's validation of a new ``K``
(``active_controller.validation``) and the evaluation plant (``structure_sim.evaluation_plant``, which uses
:func:`lowpass_filter` for its actuators and table).

The plant is the standard plant of a design (:class:`hybrid_common.plant.StandardPlant`, inputs ``u`` the design
floor forces) with, on every input channel, the same actuator (:class:`hybrid_common.evaluation_model.ActuatorSpec`:
ideal, first order ``tau s' + s = c`` or second order ``s'' + 2 zeta omega_n s' + omega_n^2 s = omega_n^2 c``).
Identical linear filters on every channel commute with the static maps between floor forces and actuator story
forces, so a lag on ``u`` is exactly a lag on each actuator.  The command ``u_k`` is held over one period and reaches
the actuators after the delay ``(d + f) T`` (:mod:`hybrid_common.sampled_delay`: exact, the delay as a discrete-time
augmentation with ``d + 1`` stored commands, not a Pade guess); the controller is the discretised ``K``
(:class:`hybrid_common.discretisation.DiscreteSystem`), ``u_k = Cd xc_k + Dd y_k``.  Units: s, rad/s, the model's.
"""

from __future__ import annotations

import math

import numpy as np

from .discretisation import DiscreteSystem
from .evaluation_model import ActuatorSpec
from .plant import StandardPlant
from .sampled_delay import delay_augmented, sample_with_delay

#: The ideal actuator (force = command).
IDEAL_ACTUATOR = ActuatorSpec()


def lowpass_filter(order: int, tau: float, omega_n: float, zeta: float, n_channels: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of ``n_channels`` identical unit-gain low-pass filters (output = first state of each):
    ``order`` 0 (none: empty matrices), 1 (``tau`` s) or 2 (``omega_n`` rad/s, ``zeta``)."""
    if order == 0:
        return np.zeros((0, 0)), np.zeros((0, n_channels)), np.zeros((n_channels, 0))
    eye = np.eye(n_channels)
    if order == 1:
        return -eye / tau, eye / tau, eye
    Z = np.zeros((n_channels, n_channels))
    A = np.block([[Z, eye], [-omega_n**2 * eye, -2.0 * zeta * omega_n * eye]])
    B = np.vstack([Z, omega_n**2 * eye])
    C = np.hstack([eye, Z])
    return A, B, C


def first_order_actuator(tau: float) -> ActuatorSpec:
    """A first-order actuator of time constant ``tau`` (s; 0 = ideal), bandwidth ``1 / (2 pi tau)`` Hz."""
    return ActuatorSpec(tau=float(tau)) if tau > 0 else IDEAL_ACTUATOR


def sampled_loop(sp: StandardPlant, Kd: DiscreteSystem, delay: float = 0.0,
                 actuator: ActuatorSpec = IDEAL_ACTUATOR) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of the sampled closed loop from the H-infinity input (held) to ``z1`` at the samples.

    State ``[x (, actuator states); u_{k-1} .. u_{k-d-1}; xc]``; ``y_k = Cy x_k + Dyw w_k``;
    ``u_k = Cd xc_k + Dd y_k``; ``delay`` in s (``Kd.T`` is the period).
    """
    if sp.Dyu.any():
        raise ValueError("sampled loop: measurements with feed-through from u (Dyu != 0) are not supported")
    h = sp.hinf
    n, m = sp.Bu.shape
    Aa, Ba, Ca = lowpass_filter(actuator.order, actuator.tau, actuator.omega_n, actuator.zeta, m)
    na = Aa.shape[0]
    if na:  # the actuator force s = Ca xa drives the plant; z1 sees it through Dzu
        A = np.block([[sp.A, sp.Bu @ Ca], [np.zeros((na, n)), Aa]])
        Bu = np.vstack([np.zeros((n, m)), Ba])
        Bw = np.vstack([h.Bw, np.zeros((na, h.Bw.shape[1]))])
        Cy = np.hstack([sp.Cy, np.zeros((sp.Cy.shape[0], na))])
        Cz = np.hstack([h.Cz, h.Dzu @ Ca])
        Dzu = np.zeros_like(h.Dzu)
    else:
        A, Bu, Bw, Cy, Cz, Dzu = sp.A, sp.Bu, h.Bw, sp.Cy, h.Cz, h.Dzu
    ds = sample_with_delay(A, Bu, Kd.T, delay, Bw)
    aug = delay_augmented(ds)
    N, nx = aug.F.shape[0], A.shape[0]
    Cy_x = np.hstack([Cy, np.zeros((Cy.shape[0], N - nx))])
    Cz_x = np.hstack([Cz, np.zeros((Cz.shape[0], N - nx))])
    # force acting at t_k+ (ideal actuator): u_{k-d-1} if f > 0, u_{k-d} if d > 0, else u_k itself
    now_is_input = False
    if Dzu.any():
        if ds.frac > 0 or ds.d > 0:
            age = ds.d + 1 if ds.frac > 0 else ds.d
            start = nx + (age - 1) * m
            Cz_x[:, start:start + m] += Dzu
        else:
            now_is_input = True
    Ad, Bd, Cd, Dd = Kd.Ad, Kd.Bd, Kd.Cd, Kd.Dd
    Dyw = h.Dyw
    Acl = np.block([[aug.F + aug.Gu @ Dd @ Cy_x, aug.Gu @ Cd], [Bd @ Cy_x, Ad]])
    Bcl = np.vstack([aug.Gw0 + aug.Gu @ Dd @ Dyw, Bd @ Dyw])
    Ccl = np.hstack([Cz_x, np.zeros((Cz.shape[0], Ad.shape[0]))])
    Dcl = h.Dzw.copy()
    if now_is_input:
        Ccl = Ccl + Dzu @ np.hstack([Dd @ Cy_x, Cd])
        Dcl = Dcl + Dzu @ Dd @ Dyw
    return Acl, Bcl, Ccl, Dcl


def spectral_radius(A: np.ndarray) -> float:
    """Largest eigenvalue magnitude (0 for an empty matrix)."""
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def loop_radius(sp: StandardPlant, Kd: DiscreteSystem, delay: float = 0.0,
                actuator: ActuatorSpec = IDEAL_ACTUATOR) -> float:
    """Spectral radius of :func:`sampled_loop`'s state matrix (stable below 1)."""
    return spectral_radius(sampled_loop(sp, Kd, delay, actuator)[0])


def largest_stable_delay(sp: StandardPlant, Kd: DiscreteSystem, up_to: float,
                         actuator: ActuatorSpec = IDEAL_ACTUATOR, resolution: float = 1e-2) -> float | None:
    """The largest delay in ``[0, up_to]`` (s) up to which the loop is stable on a quarter-sample grid, refined by
    bisection to ``resolution`` of a period at the first unstable grid point; ``None`` when it is unstable without
    a delay, ``up_to`` when every grid point up to it is stable."""
    T = Kd.T
    if not loop_radius(sp, Kd, 0.0, actuator) < 1.0:
        return None
    grid = [min(up_to, 0.25 * T * i) for i in range(1, int(math.ceil(up_to / (0.25 * T))) + 1)]
    good = 0.0
    for bad in grid:
        if loop_radius(sp, Kd, bad, actuator) < 1.0:
            good = bad
            continue
        while bad - good > resolution * T:
            mid = 0.5 * (good + bad)
            if loop_radius(sp, Kd, mid, actuator) < 1.0:
                good = mid
            else:
                bad = mid
        return good
    return float(up_to)
