"""Descriptor plant of docs/method.md section 1-2 and its standard state-space form for synthesis.

``E(p) (xdot - B1 w) = A(p) x + B2 u`` with ``E(p) = E0 + sum p_i E_i``, ``A(p) = A0 + sum p_i A_i``;
``z1 = G1 x + G2 xdot + Gw w`` (drifts and accelerations, H-infinity channel), ``z2 = C2 x + D22 u``
(control energy, H2 channel) and ``y = M1 x + M2 xdot + Dv v`` (measurements).  The state is
``x = [q_1..q_N, qdot_1..qdot_N]`` (floor 1 first).  With a Kanai-Tajimi ground filter the state is
extended by two filter states; the H2 channel is then driven by the filter's white noise while the
H-infinity channel keeps the ground acceleration as its input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import BuildingModel, GroundFilter


@dataclass(frozen=True)
class DescriptorPlant:
    """Affine-in-p descriptor plant.  Shapes: n states, m inputs, ny outputs, nw = 1 disturbance."""

    E0: np.ndarray
    A0: np.ndarray
    E_i: tuple[np.ndarray, ...]
    A_i: tuple[np.ndarray, ...]
    B1: np.ndarray  # (n, nw): w enters as xdot - B1 w
    B2: np.ndarray  # (n, m)
    G1: np.ndarray  # z1 = G1 x + G2 xdot + Gw w
    G2: np.ndarray
    Gw: np.ndarray
    C2: np.ndarray  # z2 = C2 x + D22 u
    D22: np.ndarray
    M1: np.ndarray  # y = M1 x + M2 xdot + Dv v
    M2: np.ndarray
    Dv: np.ndarray
    h2_input: np.ndarray | None = None  # (n, nv2) white noise into the H2 channel (ground filter), else B1
    n_structure: int = 0  # structural states (2N); the rest are ground-filter states

    @property
    def n(self) -> int:
        return self.A0.shape[0]

    @property
    def case(self) -> str:
        """'A5' (noise-free state measurements, Dc allowed) or 'A6' (noisy or rate sensors, Dc = 0)."""
        return "A5" if not self.M2.any() and not self.Dv.any() else "A6"

    def E(self, p: np.ndarray) -> np.ndarray:
        return self.E0 + sum((pi * Ei for pi, Ei in zip(p, self.E_i)), np.zeros_like(self.E0))

    def A(self, p: np.ndarray) -> np.ndarray:
        return self.A0 + sum((pi * Ai for pi, Ai in zip(p, self.A_i)), np.zeros_like(self.A0))


def _story_matrix(n_floors: int, story: int) -> np.ndarray:
    """Stiffness pattern of a unit spring on ``story`` (floor story to floor story-1; story 1 to ground)."""
    S = np.zeros((n_floors, n_floors))
    i = story - 1
    S[i, i] = 1.0
    if story > 1:
        S[i - 1, i - 1] = 1.0
        S[i, i - 1] = S[i - 1, i] = -1.0
    return S


def structural_matrices(model: BuildingModel, p: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Mass, damping and stiffness matrices ``(M, D, K)`` of the building with devices ``p`` added."""
    N = model.n_floors
    M = np.diag(model.masses).astype(float)
    D = sum((c * _story_matrix(N, s + 1) for s, c in enumerate(model.story_damping)), np.zeros((N, N)))
    K = sum((k * _story_matrix(N, s + 1) for s, k in enumerate(model.story_stiffness)), np.zeros((N, N)))
    if p is not None:
        for dev, v in zip(model.devices, p):
            if dev.kind == "stiffness":
                K = K + v * _story_matrix(N, dev.location)
            elif dev.kind == "damping":
                D = D + v * _story_matrix(N, dev.location)
            else:
                M = M.copy()
                M[dev.location - 1, dev.location - 1] += v
    return M, D, K


def build_plant(model: BuildingModel) -> DescriptorPlant:
    """The descriptor plant of ``model`` (docs/method.md sections 1 and 2)."""
    N = model.n_floors
    n = 2 * N
    Z, I = np.zeros((N, N)), np.eye(N)
    M0, D0, K0 = structural_matrices(model)
    E0 = np.block([[I, Z], [Z, M0]])
    A0 = np.block([[Z, I], [-K0, -D0]])
    E_i, A_i = [], []
    for dev in model.devices:
        Ei, Ai = np.zeros((n, n)), np.zeros((n, n))
        if dev.kind == "stiffness":
            Ai[N:, :N] = -_story_matrix(N, dev.location)
        elif dev.kind == "damping":
            Ai[N:, N:] = -_story_matrix(N, dev.location)
        else:
            Ei[N + dev.location - 1, N + dev.location - 1] = 1.0
        E_i.append(Ei)
        A_i.append(Ai)
    B1 = np.concatenate([np.zeros(N), np.ones(N)])[:, None]
    m = len(model.control_floors)
    B2 = np.zeros((n, m))
    for j, f in enumerate(model.control_floors):
        B2[N + f - 1, j] = 1.0

    nz = len(model.performance)
    G1, G2, Gw = np.zeros((nz, n)), np.zeros((nz, n)), np.zeros((nz, 1))
    for r, z in enumerate(model.performance):
        if z.kind == "drift":
            G1[r, z.location - 1] = z.weight
            if z.location > 1:
                G1[r, z.location - 2] = -z.weight
        else:
            G2[r, N + z.location - 1] = z.weight
            if z.reading == "absolute":  # qddot + a_g = qddot - w  (w = -a_g)
                Gw[r, 0] = -z.weight

    C2 = np.zeros((m, n))
    D22 = model.control_weight * np.eye(m)
    ny = len(model.sensors)
    M1, M2 = np.zeros((ny, n)), np.zeros((ny, n))
    for r, s in enumerate(model.sensors):
        M1[r, (s.floor - 1) + (N if s.quantity == "velocity" else 0)] = 1.0
    Dv = model.sensor_noise * np.eye(ny) if model.sensor_noise > 0 else np.zeros((ny, 0))

    plant = DescriptorPlant(E0, A0, tuple(E_i), tuple(A_i), B1, B2, G1, G2, Gw, C2, D22, M1, M2, Dv,
                            None, n)
    if model.ground_filter is not None:
        plant = _with_ground_filter(plant, model.ground_filter)
    return plant


def kanai_tajimi_filter(omega_g: float, zeta_g: float, intensity: float = 1.0) -> tuple[np.ndarray, ...]:
    """State space ``(Af, Bf, Cf)`` of the Kanai-Tajimi filter from white noise to ground acceleration.

    ``a_g = sqrt(S0) (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2) n`` (strictly proper, no feed-through).
    """
    wg, zg = omega_g, zeta_g
    Af = np.array([[0.0, 1.0], [-wg**2, -2 * zg * wg]])
    Bf = np.array([[0.0], [np.sqrt(intensity)]])
    Cf = np.array([[wg**2, 2 * zg * wg]])
    return Af, Bf, Cf


def _with_ground_filter(plant: DescriptorPlant, g: GroundFilter) -> DescriptorPlant:
    """Append the Kanai-Tajimi states: ``a_g = Cf xf``, ``xf' = Af xf + Bf n`` drives the H2 channel.

    The structure row ``E(xs' - B1 w) = A xs + B2 u`` with ``w = -a_g = -Cf xf`` becomes
    ``E xs' = A xs - E B1 Cf xf + B2 u``, affine in ``p`` (the ``E_i`` part goes into ``A_i``).
    """
    Af, Bf, Cf = kanai_tajimi_filter(g.omega_g, g.zeta_g, g.intensity)
    n, nf = plant.n, 2

    def grow(Mx: np.ndarray, fill: np.ndarray | None = None) -> np.ndarray:
        out = np.zeros((n + nf, n + nf))
        out[:n, :n] = Mx
        if fill is not None:
            out[n:, n:] = fill
        return out

    E0 = grow(plant.E0, np.eye(nf))
    A0 = grow(plant.A0, Af)
    A0[:n, n:] = -plant.E0 @ plant.B1 @ Cf
    A_i = []
    for Ei, Ai in zip(plant.E_i, plant.A_i):
        Ag = grow(Ai)
        Ag[:n, n:] = -Ei @ plant.B1 @ Cf
        A_i.append(Ag)
    E_i = tuple(grow(Ei) for Ei in plant.E_i)
    pad = np.zeros((nf, plant.B1.shape[1]))
    B1 = np.vstack([plant.B1, pad])
    B2 = np.vstack([plant.B2, np.zeros((nf, plant.B2.shape[1]))])
    G1 = np.hstack([plant.G1, np.zeros((plant.G1.shape[0], nf))])
    G2 = np.hstack([plant.G2, np.zeros((plant.G2.shape[0], nf))])
    C2 = np.hstack([plant.C2, np.zeros((plant.C2.shape[0], nf))])
    M1 = np.hstack([plant.M1, np.zeros((plant.M1.shape[0], nf))])
    M2 = np.hstack([plant.M2, np.zeros((plant.M2.shape[0], nf))])
    h2_input = np.vstack([np.zeros((n, 1)), Bf])
    return DescriptorPlant(E0, A0, E_i, tuple(A_i), B1, B2, G1, G2, plant.Gw, C2, plant.D22, M1, M2,
                           plant.Dv, h2_input, plant.n_structure)


@dataclass(frozen=True)
class Channel:
    """One performance channel of the standard plant: ``xdot = ... + Bw w``, ``z = Cz x + Dzw w + Dzu u``,
    ``y = ... + Dyw w``."""

    Bw: np.ndarray
    Cz: np.ndarray
    Dzw: np.ndarray
    Dzu: np.ndarray
    Dyw: np.ndarray


@dataclass(frozen=True)
class StandardPlant:
    """``xdot = A x + Bu u + Bw w``; ``y = Cy x + Dyu u + Dyw w``; channels ``hinf`` (z1) and ``h2`` (z2)."""

    A: np.ndarray
    Bu: np.ndarray
    Cy: np.ndarray
    Dyu: np.ndarray
    hinf: Channel
    h2: Channel
    case: str


def standard_plant(plant: DescriptorPlant, p: np.ndarray) -> StandardPlant:
    """Standard state-space form at ``p``: ``xdot = E^-1 (A x + B2 u) + B1 w`` (docs/method.md section 2).

    In case A6 the sensor noise ``v`` is appended to the disturbance of both channels.
    """
    Ep = plant.E(p)
    Ap = np.linalg.solve(Ep, plant.A(p))
    Bu = np.linalg.solve(Ep, plant.B2)
    nv = plant.Dv.shape[1]
    Cy = plant.M1 + plant.M2 @ Ap
    Dyu = plant.M2 @ Bu
    # H-infinity channel: input [w; v]
    Dyw1 = np.hstack([plant.M2 @ plant.B1, plant.Dv])
    Bw1 = np.hstack([plant.B1, np.zeros((plant.n, nv))])
    Cz1 = plant.G1 + plant.G2 @ Ap
    Dzw1 = np.hstack([plant.G2 @ plant.B1 + plant.Gw, np.zeros((plant.G1.shape[0], nv))])
    Dzu1 = plant.G2 @ Bu
    hinf = Channel(Bw1, Cz1, Dzw1, Dzu1, Dyw1)
    # H2 channel: input [w; v] or, with a ground filter, [white noise; v]
    if plant.h2_input is None:
        Bw2, Dyw2 = Bw1, Dyw1
    else:
        Bw2 = np.hstack([plant.h2_input, np.zeros((plant.n, nv))])
        Dyw2 = np.hstack([plant.M2 @ plant.h2_input, plant.Dv])
    h2 = Channel(Bw2, plant.C2, np.zeros((plant.C2.shape[0], Bw2.shape[1])), plant.D22, Dyw2)
    return StandardPlant(Ap, Bu, Cy, Dyu, hinf, h2, plant.case)


@dataclass(frozen=True)
class Controller:
    """Dynamic output feedback ``xc' = Ac xc + Bc y``, ``u = Cc xc + Dc y`` (continuous time)."""

    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray

    @classmethod
    def zero(cls, n_inputs: int, n_outputs: int) -> Controller:
        """The zero controller (a purely passive design), with no states."""
        return cls(np.zeros((0, 0)), np.zeros((0, n_outputs)), np.zeros((n_inputs, 0)),
                   np.zeros((n_inputs, n_outputs)))


@dataclass(frozen=True)
class ClosedLoop:
    """Closed loop ``[x; xc]``; ``hinf`` = (Bcl, Ccl, Dcl) of T1, ``h2`` = (Bcl, Ccl, Dcl) of T2."""

    A: np.ndarray
    hinf: tuple[np.ndarray, np.ndarray, np.ndarray]
    h2: tuple[np.ndarray, np.ndarray, np.ndarray]


def closed_loop(sp: StandardPlant, K: Controller) -> ClosedLoop:
    """Closed loop of the standard plant with ``K`` (needs ``Dc Dyu = 0``: cases A5/A6)."""
    if K.Dc.any() and sp.Dyu.any():
        raise ValueError("controller: Dc must be 0 when measurements have feed-through from u (case A6)")
    A = np.block([[sp.A + sp.Bu @ K.Dc @ sp.Cy, sp.Bu @ K.Cc],
                  [K.Bc @ sp.Cy, K.Ac + K.Bc @ sp.Dyu @ K.Cc]])

    def chan(ch: Channel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        B = np.vstack([ch.Bw + sp.Bu @ K.Dc @ ch.Dyw, K.Bc @ ch.Dyw])
        C = np.hstack([ch.Cz + ch.Dzu @ K.Dc @ sp.Cy, ch.Dzu @ K.Cc])
        D = ch.Dzw + ch.Dzu @ K.Dc @ ch.Dyw
        return B, C, D

    return ClosedLoop(A, chan(sp.hinf), chan(sp.h2))
