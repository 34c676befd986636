"""The building as a function of its physical parameters, and its exact sampled response to a record (ROS-free).

Parameters are per-story stiffness ``story_<i>.stiffness`` (N/m), per-story damping ``story_<i>.damping``
(N s/m) and per-floor mass ``floor_<i>.mass`` (kg) of the *bare* building (the model's ``floors``; no passive
devices).  The fit works on ``theta = ln(value / nominal)``.

The sampled response is that of :mod:`structure_sim.simulation` (same ``continuous_matrices``; floor forces
zero-order hold, ground acceleration first-order hold, starting at rest), discretised exactly in the modal
coordinates of ``A = W diag(lambda) W^-1``, ``x = W z``: per mode, over one sample period ``h``::

    z_{k+1} = mu z_k + g0 b' u_k + g1 b_g (a_{k+1} - a_k),   mu = e^{lambda h},
    g0 = int_0^h e^{lambda s} ds = (e^{lambda h} - 1) / lambda,
    g1 = int_0^h e^{lambda (h - s)} s/h ds = (e^{lambda h} - 1 - lambda h) / (lambda^2 h)

(``u_k = [f_k, a_k]``, ``b'`` the mode's row of ``W^-1 [Bf, Bg]``), the same ``Phi, Gamma0, Gamma1`` as
``structure_sim.simulation.discretise`` without the matrix exponential.  Each mode's recursion runs in
:func:`scipy.signal.lfilter`, so one response of 30 000 samples takes a few milliseconds.

The channels are ``q`` (m), ``qdot`` (m/s) and ``accel_abs = M^-1 (f - D qdot - K q)``
(m/s^2), as the plant record stores them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal
from hybrid_common.model import BuildingModel, parameter_name
from hybrid_common.plant import structural_matrices
from structure_sim.simulation import continuous_matrices

from .identification_record import IdentificationRecord

FIT_KINDS = ("stiffness", "damping", "mass")


@dataclass(frozen=True)
class PhysicalParameter:
    """One fitted parameter: ``kind`` (stiffness/damping/mass), ``location`` (story or floor, from 1) and the
    ``nominal`` value (model units)."""

    kind: str
    location: int
    nominal: float

    @property
    def name(self) -> str:
        return parameter_name(self.kind, self.location)


def parameter_layout(model: BuildingModel, kinds: tuple[str, ...]) -> list[PhysicalParameter]:
    """The fitted parameters of ``model``: every story (floor for ``mass``) of each kind in ``kinds``."""
    values = {"stiffness": model.story_stiffness, "damping": model.story_damping, "mass": model.masses}
    out = []
    for kind in FIT_KINDS:
        if kind in kinds:
            out += [PhysicalParameter(kind, i + 1, float(v)) for i, v in enumerate(values[kind])]
    return out


def model_with(model: BuildingModel, params: list[PhysicalParameter], values: np.ndarray) -> BuildingModel:
    """``model`` with the parameters ``params`` set to ``values`` (the others as in ``model``)."""
    k, d, m = list(model.story_stiffness), list(model.story_damping), list(model.masses)
    target = {"stiffness": k, "damping": d, "mass": m}
    for par, v in zip(params, values):
        target[par.kind][par.location - 1] = float(v)
    return dataclasses.replace(model, story_stiffness=tuple(k), story_damping=tuple(d), masses=tuple(m))


#: rows per block of :func:`times_transpose`
ROW_BLOCK = 4096


def times_transpose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b.T`` for a tall ``a`` (samples x few) in blocks of :data:`ROW_BLOCK` rows: each block is below
    OpenBLAS's threading threshold, which on a busy 2-core machine makes it ~10x faster than one threaded product."""
    out = np.empty((a.shape[0], b.shape[0]), dtype=np.result_type(a, b))
    for i in range(0, a.shape[0], ROW_BLOCK):
        np.matmul(a[i:i + ROW_BLOCK], b.T, out=out[i:i + ROW_BLOCK])
    return out


def simulate_record(model: BuildingModel, rec: IdentificationRecord) -> dict[str, np.ndarray]:
    """The bare building's exact sampled response to the record's inputs, for the channels the record holds."""
    N = model.n_floors
    A, Bf, Bg = continuous_matrices(model)
    lam, W = scipy.linalg.eig(A)
    # one mode of each conjugate pair (weight 2), real modes once (weight 1)
    pos = lam.imag > 0
    modes = np.flatnonzero(pos | (lam.imag == 0))
    weight = np.where(pos[modes], 2.0, 1.0)
    lam_m = lam[modes]
    WiB = np.linalg.solve(W, np.hstack([Bf, Bg]))[modes]
    x_h = lam_m * rec.dt
    mu = np.exp(x_h)
    hold0 = np.expm1(x_h) / lam_m                            # int_0^h e^{lambda s} ds
    hold1 = (np.expm1(x_h) - x_h) / (lam_m ** 2 * rec.dt)    # int_0^h e^{lambda (h-s)} s/h ds
    Bz_all = np.hstack([hold0[:, None] * WiB, hold1[:, None] * WiB[:, N:]])
    # inputs u_k = [f_k, a_k, a_{k+1} - a_k]; identically zero columns dropped
    ag = rec.a_g
    U = np.hstack([rec.floor_forces, ag[:, None], np.append(np.diff(ag), 0.0)[:, None]])
    used = np.flatnonzero(np.any(U != 0.0, axis=0))
    Bz = Bz_all[:, used]
    Uu = np.ascontiguousarray(U[:, used])
    zd = times_transpose(Uu, Bz.real) + 1j * times_transpose(Uu, Bz.imag)
    z = np.empty_like(zd)
    for j, m_j in enumerate(mu):
        z[:, j] = scipy.signal.lfilter([0.0, 1.0], [1.0, -m_j], zd[:, j])
    Vm = W[:, modes] * weight
    x = times_transpose(np.ascontiguousarray(z.real), Vm.real) - times_transpose(np.ascontiguousarray(z.imag), Vm.imag)
    q, qdot = np.ascontiguousarray(x[:, :N]), np.ascontiguousarray(x[:, N:])
    out: dict[str, np.ndarray] = {}
    for name in rec.outputs:
        if name == "q":
            out[name] = q
        elif name == "qdot":
            out[name] = qdot
        else:
            M, D, K = structural_matrices(model)
            Minv = np.linalg.inv(M)
            out[name] = times_transpose(rec.floor_forces, Minv) - times_transpose(qdot, Minv @ D) - times_transpose(
                q, Minv @ K)
    return out


@dataclass(frozen=True)
class Modes:
    """Modes of a model, lowest first: natural frequencies (Hz, ``|lambda| / 2 pi`` of the damped eigenvalues),
    damping ratios ``-Re(lambda)/|lambda|`` and real mode shapes ``(N, N)`` (column ``r``: mode ``r``, floor 1 first,
    largest entry +1)."""

    frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    shapes: np.ndarray


def normalise_shapes(shapes: np.ndarray) -> np.ndarray:
    """Columns scaled so that the entry of largest magnitude is +1 (complex shapes rotated to real first)."""
    out = np.empty(shapes.shape, dtype=float)
    for r in range(shapes.shape[1]):
        v = shapes[:, r]
        big = v[np.argmax(np.abs(v))]
        out[:, r] = (v / big).real
    return out


def model_modes(model: BuildingModel) -> Modes:
    """Modes of the bare building from its continuous state matrix (one eigenvalue of each conjugate pair)."""
    N = model.n_floors
    A, _, _ = continuous_matrices(model)
    lam, V = np.linalg.eig(A)
    keep = np.argsort(np.abs(lam))[::2] if np.all(np.abs(lam.imag) > 0) else np.argsort(np.abs(lam))[:N]
    keep = keep[np.argsort(np.abs(lam[keep]))]
    lam = lam[keep]
    return Modes(np.abs(lam) / (2 * np.pi), -lam.real / np.abs(lam), normalise_shapes(V[:N, keep]))


def mac(phi_a: np.ndarray, phi_b: np.ndarray) -> np.ndarray:
    """Modal assurance criterion ``|a_r' b_s|^2 / ((a_r' a_r)(b_s' b_s))`` of every column pair, ``(ra, rb)``."""
    num = np.abs(phi_a.conj().T @ phi_b) ** 2
    den = np.outer(np.sum(np.abs(phi_a) ** 2, axis=0), np.sum(np.abs(phi_b) ** 2, axis=0))
    return num / den
