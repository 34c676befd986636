"""A synthetic identification record from an independent simulation (for tests/test_identification.py and
benchmarks/bench_identify.py): the building's M, D, K from ``tests/independent.py`` with the story values perturbed
from the nominal, :func:`scipy.signal.lsim` (linear interpolation of the ground acceleration) -- not the project's
simulator -- under band-limited white noise, with Gaussian sensor noise of a given RMS relative to each channel's.
"""

from __future__ import annotations

import numpy as np
import scipy.signal
from hybrid_common.model import load_model
from independent import building_mdk

MODEL = "lab-5story-si"
STIFFNESS_FACTORS = np.array([1.12, 0.90, 1.05, 0.86, 1.15])  # truth / nominal, per story
DAMPING_FACTORS = np.array([1.5, 0.6, 1.3, 0.75, 1.0])
NOISE = 0.02  # RMS of the sensor noise, relative to each channel's RMS
BAND_HZ = (0.5, 20.0)


class _Truth:
    """The perturbed building: story values only (no devices)."""

    def __init__(self, nominal, k_factors: np.ndarray, d_factors: np.ndarray) -> None:  # noqa: ANN001
        self.masses = nominal.masses
        self.story_stiffness = tuple(np.array(nominal.story_stiffness) * k_factors)
        self.story_damping = tuple(np.array(nominal.story_damping) * d_factors)
        self.devices = ()


def true_system(nominal, k_factors: np.ndarray = STIFFNESS_FACTORS, d_factors: np.ndarray = DAMPING_FACTORS
                ) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """``(A, Bg)`` of ``xdot = A x + Bg a_g`` of the perturbed building, ``x = [q; qdot]``."""
    M, D, K = building_mdk(_Truth(nominal, k_factors, d_factors), ())
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ D]])
    Bg = np.concatenate([np.zeros(n), -np.ones(n)])[:, None]
    return A, Bg


def true_frequencies(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(natural frequencies in Hz, damping ratios)`` from the eigenvalues of ``A``, lowest first."""
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    return np.abs(lam) / (2 * np.pi), -lam.real / np.abs(lam)


def synthetic_record(seconds: float = 20.0, fs: float = 250.0, excite: bool = True, seed: int = 3,
                     k_factors: np.ndarray = STIFFNESS_FACTORS, d_factors: np.ndarray = DAMPING_FACTORS,
                     noise: float = NOISE) -> dict[str, np.ndarray]:
    """Plant-record arrays (``t, a_g, force, q, qdot, command_index``) of the perturbed building under band-limited
    white noise (``BAND_HZ``, 0.5 m/s^2 RMS), noise ``noise`` x RMS on ``q`` and ``qdot`` (without excitation:
    noise of 1e-4 m, m/s on a building at rest)."""
    nominal = load_model(MODEL)
    A, Bg = true_system(nominal, k_factors, d_factors)
    n = int(seconds * fs) + 1
    t = np.arange(n) / fs
    rng = np.random.default_rng(seed)
    N = nominal.n_floors
    if excite:
        b, a = scipy.signal.butter(4, BAND_HZ, btype="band", fs=fs)
        ag = scipy.signal.lfilter(b, a, rng.standard_normal(n))
        ag *= 0.5 / ag.std()
        sys = scipy.signal.StateSpace(A, Bg, np.eye(2 * N), np.zeros((2 * N, 1)))
        _, _, x = scipy.signal.lsim(sys, ag, t, interp=True)
    else:
        ag, x = np.zeros(n), np.zeros((n, 2 * N))
    q, qdot = x[:, :N], x[:, N:]

    def level(y: np.ndarray) -> np.ndarray:
        return y.std(axis=0) if excite else np.full(N, 1e-4)

    return {"t": t, "a_g": ag, "force": np.zeros((n, len(nominal.actuators))),
            "q": q + noise * level(q) * rng.standard_normal(q.shape),
            "qdot": qdot + noise * level(qdot) * rng.standard_normal(qdot.shape),
            "command_index": np.arange(n)}
