"""Exact sampled simulation of the shear building with passive devices (ROS-free).

Continuous dynamics (conventions of ``hybrid_common.model``)::

    M qddot + D qdot + K q = f - M 1 a_g          (f: forces on all N floors, a_g: ground acceleration)

with ``(M, D, K) = hybrid_common.plant.structural_matrices(model, p)``.  In state form ``x = [q; qdot]``::

    xdot = A x + Bf f + Bg a_g,   A = [[0, I], [-M^-1 K, -M^-1 D]],  Bf = [0; M^-1],  Bg = [0; -1]

Discretisation over one sample period ``h`` is **exact** (matrix exponential of an augmented matrix,
:func:`hybrid_common.sampled_delay.hold_integrals`):

* the floor force ``f`` is held constant over ``[t_k, t_{k+1})`` (zero-order hold);
* the ground acceleration is **first-order hold** (linear between ``a_g(t_k)`` and ``a_g(t_{k+1})``) when the next
  value is given to :meth:`StructureSimulator.step`, else zero-order hold.

Hence for a piecewise-linear ground motion sampled at ``h`` (what :meth:`GroundMotion.resample` gives) the sampled
states are exact up to round-off.  Units: those of the model (SI: m, m/s, m/s^2, N, s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hybrid_common.model import BuildingModel, check_p_in_box
from hybrid_common.plant import structural_matrices
from hybrid_common.sampled_delay import hold_integrals


@dataclass(frozen=True)
class Response:
    """True (noise-free) response at one sample: ``q`` relative displacements (m), ``qdot`` relative velocities
    (m/s), ``abs_acc`` absolute floor accelerations ``qddot + a_g`` (m/s^2), floor 1 first."""

    q: np.ndarray
    qdot: np.ndarray
    abs_acc: np.ndarray


def continuous_matrices(model: BuildingModel, p: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, Bf, Bg)`` of ``xdot = A x + Bf f + Bg a_g`` (``f`` on all N floors, ``a_g`` scalar)."""
    M, D, K = structural_matrices(model, p)
    N = model.n_floors
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((N, N)), np.eye(N)], [-Minv @ K, -Minv @ D]])
    Bf = np.vstack([np.zeros((N, N)), Minv])
    Bg = np.concatenate([np.zeros(N), -np.ones(N)])[:, None]
    return A, Bf, Bg


class StructureSimulator:
    """Sampled building simulator with a step API.

    ``dt`` sample period (s); ``p`` passive parameters in device order (model units, checked against the box);
    ``noise_std`` sensor-noise standard deviation (default ``model.sensor_noise``, in the measured signal's unit);
    ``seed`` for the noise generator.  The state starts at rest (``x = 0``, ``t = 0``).
    """

    def __init__(self, model: BuildingModel, dt: float, p: np.ndarray | None = None,
                 noise_std: float | None = None, seed: int = 0) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: sample period must be a finite number > 0 (s), got {dt!r}")
        self.model = model
        self.dt = float(dt)
        self.N = model.n_floors
        self.noise_std = model.sensor_noise if noise_std is None else float(noise_std)
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"noise_std: must be >= 0, got {noise_std!r}")
        self._rng = np.random.default_rng([int(seed), 1])
        self.C = np.zeros((len(model.sensors), 2 * self.N))
        for r, s in enumerate(model.sensors):
            self.C[r, (s.floor - 1) + (self.N if s.quantity == "velocity" else 0)] = 1.0
        self.x = np.zeros(2 * self.N)
        self.k = 0
        self.set_p(np.zeros(len(model.devices)) if p is None else p)

    # -- parameters ------------------------------------------------------------------------------
    def set_p(self, p: np.ndarray) -> None:
        """Change the passive devices (keeps the state): rebuilds ``M, D, K`` and the discretisation."""
        p = np.asarray(p, dtype=float)
        check_p_in_box(self.model, p)
        self.p = p.copy()
        self.M, self.D, self.K = structural_matrices(self.model, self.p)
        self.A, self.Bf, self.Bg = continuous_matrices(self.model, self.p)
        B = np.hstack([self.Bf, self.Bg])
        self.Phi, G0, G1 = hold_integrals(self.A, B, self.dt)
        self.Gf = G0[:, :self.N]        # ZOH on the floor forces
        self.Gg0 = G0[:, self.N]        # ground acceleration at t_k
        self.Gg1 = G1[:, self.N]        # ... and its slope term (FOH)
        self._Minv = np.linalg.inv(self.M)

    # -- time stepping ---------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Current sample time ``k dt`` (s)."""
        return self.k * self.dt

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Back to ``t = 0`` with state ``x0`` (default rest)."""
        self.x = np.zeros(2 * self.N) if x0 is None else np.asarray(x0, dtype=float).copy()
        self.k = 0

    def _forces(self, floor_forces: np.ndarray | list[float] | None) -> np.ndarray:
        if floor_forces is None:
            return np.zeros(self.N)
        f = np.asarray(floor_forces, dtype=float).reshape(-1)
        if f.shape != (self.N,):
            raise ValueError(f"floor_forces: expected {self.N} values (floors 1..{self.N}), got {f.shape[0]}")
        if not np.all(np.isfinite(f)):
            raise ValueError("floor_forces: contains NaN or inf")
        return f

    def step(self, floor_forces: np.ndarray | list[float] | None, ground_accel: float,
             ground_accel_next: float | None = None) -> np.ndarray:
        """Integrate exactly over ``[t_k, t_{k+1})``: floor forces (N, all floors) held, ground acceleration
        ``a_g(t_k)`` (m/s^2) held (ZOH) or ramped to ``ground_accel_next`` (FOH).  Returns the new state."""
        f = self._forces(floor_forces)
        ag = float(ground_accel)
        dag = 0.0 if ground_accel_next is None else float(ground_accel_next) - ag
        if not (np.isfinite(ag) and np.isfinite(dag)):
            raise ValueError("ground_accel: must be finite")
        self.x = self.Phi @ self.x + self.Gf @ f + self.Gg0 * ag + self.Gg1 * dag
        self.k += 1
        return self.x.copy()

    # -- outputs ---------------------------------------------------------------------------------
    def measure(self, noisy: bool = True) -> np.ndarray:
        """Measured signals at the current sample in ``model.sensors`` order (m, m/s), plus Gaussian noise of
        std ``noise_std`` when ``noisy``."""
        y = self.C @ self.x
        if noisy and self.noise_std > 0:
            y = y + self.noise_std * self._rng.standard_normal(y.shape)
        return y

    def response(self, floor_forces: np.ndarray | list[float] | None = None, x: np.ndarray | None = None
                 ) -> Response:
        """True response at the current sample (or at state ``x``, e.g. one kept from before a :meth:`step`);
        ``abs_acc = qddot + a_g = M^-1 (f - D qdot - K q)`` uses the floor force ``f`` (N) acting at that instant
        (the one applied over ``[t_k, t_{k+1})``)."""
        f = self._forces(floor_forces)
        x = self.x if x is None else x
        q, qd = x[:self.N], x[self.N:]
        acc = self._Minv @ (f - self.D @ qd - self.K @ q)
        return Response(q.copy(), qd.copy(), acc)


def simulate(model: BuildingModel, ground_accel: np.ndarray, dt: float, p: np.ndarray | None = None,
             floor_forces: np.ndarray | None = None, x0: np.ndarray | None = None, foh: bool = True
             ) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop run: ground accelerations ``a_k`` at ``t_k = k dt`` (m/s^2), optional forces ``(K, N)`` (N).

    Returns ``(x, abs_acc)`` of shapes ``(K, 2N)`` and ``(K, N)``, sample ``k`` being the state at ``t_k``.
    """
    ag = np.asarray(ground_accel, dtype=float)
    sim = StructureSimulator(model, dt, p, noise_std=0.0)
    sim.reset(x0)
    n = ag.size
    F = np.zeros((n, model.n_floors)) if floor_forces is None else np.asarray(floor_forces, dtype=float)
    X = np.empty((n, 2 * model.n_floors))
    ACC = np.empty((n, model.n_floors))
    for k in range(n):
        X[k] = sim.x
        ACC[k] = sim.response(F[k]).abs_acc
        if k + 1 < n:
            sim.step(F[k], ag[k], ag[k + 1] if foh else None)
    return X, ACC
