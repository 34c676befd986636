"""H-infinity (Hamiltonian) and H2 (Lyapunov) norms against independent frequency-domain computations."""

import numpy as np
import pytest
from hybrid_common.model import load_model
from hybrid_common.plant import Controller, build_plant, closed_loop, standard_plant
from hybrid_design.norms import h2_norm_squared, hinf_norm
from independent import peak_gain
from scipy import integrate


def _random_stable(rng, n=6, m=2, p=3):
    A = rng.normal(size=(n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + rng.uniform(0.05, 0.5)) * np.eye(n)
    return A, rng.normal(size=(n, m)), rng.normal(size=(p, n)), rng.normal(size=(p, m)) * 0.3


def test_hinf_norm_matches_dense_frequency_sweep():
    """Against tests/independent.py's sweep (numpy solves per frequency, no code of hybrid_design.norms)."""
    rng = np.random.default_rng(1)
    for _ in range(5):
        A, B, C, D = _random_stable(rng)
        val, _ = hinf_norm(A, B, C, D)
        sweep = peak_gain(A, B, C, D, n_grid=20000)
        assert sweep <= val * (1 + 1e-7)
        assert val <= sweep * (1 + 1e-4)


def test_lightly_damped_peak_found_by_hamiltonian():
    """A damping ratio of 0.001 hides the peak from a log grid; the Hamiltonian method must still find it."""
    wn, z = 3.0, 1e-3
    A = np.array([[0.0, 1.0], [-wn**2, -2 * z * wn]])
    B, C, D = np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))
    exact = 1.0 / (2 * z * wn**2 * np.sqrt(1 - z**2))  # peak of 1 / (wn^2 - w^2 + 2 j z wn w)
    val, w = hinf_norm(A, B, C, D)
    assert np.isclose(val, exact, rtol=1e-6) and np.isclose(w, wn * np.sqrt(1 - 2 * z**2), rtol=1e-4)


def test_h2_norm_matches_frequency_integral():
    rng = np.random.default_rng(2)
    A, B, C, _ = _random_stable(rng)

    def f(w):
        G = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B)
        return np.real(np.trace(G @ G.conj().T))

    val, _ = integrate.quad(f, -np.inf, np.inf, limit=500)
    assert np.isclose(h2_norm_squared(A, B, C), val / (2 * np.pi), rtol=1e-6)


@pytest.mark.regression_pin
def test_bare_lu_skelton_building_peak():
    """Bare structure: ||T1||inf = 2109.6 (docs/method.md section 10, damping ratio ~0.003), at the first natural
    frequency of the uniform fixed-free chain, 2 sqrt(k/m) sin(pi/22) = 0.2013 rad/s."""
    m = load_model("lu-skelton-5story")
    sp = standard_plant(build_plant(m), np.zeros(10))
    cl = closed_loop(sp, Controller.zero(5, 8))
    val, w = hinf_norm(cl.A, *cl.hinf)
    # regression pin: 2109.6 is this tool's own earlier figure (the paper does not state it)
    assert abs(val - 2109.6) < 0.1
    assert abs(w - 2 * np.sqrt(0.5) * np.sin(np.pi / 22)) < 1e-3
