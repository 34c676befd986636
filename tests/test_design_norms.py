"""H-infinity (Hamiltonian) and H2 (Lyapunov) norms against independent frequency-domain computations."""

import numpy as np
from hybrid_design.model import load_model
from hybrid_design.norms import h2_norm_squared, hinf_norm, sigma_max
from hybrid_design.plant import Controller, build_plant, closed_loop, standard_plant
from scipy import integrate


def _random_stable(rng, n=6, m=2, p=3):
    A = rng.normal(size=(n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + rng.uniform(0.05, 0.5)) * np.eye(n)
    return A, rng.normal(size=(n, m)), rng.normal(size=(p, n)), rng.normal(size=(p, m)) * 0.3


def test_hinf_norm_matches_dense_frequency_sweep():
    rng = np.random.default_rng(1)
    for _ in range(5):
        A, B, C, D = _random_stable(rng)
        val, wpk = hinf_norm(A, B, C, D)
        w = np.concatenate([np.linspace(0, 50, 20001), wpk + np.linspace(-1e-2, 1e-2, 2001)])
        sweep = sigma_max(A, B, C, D, np.abs(w)).max()
        assert sweep <= val * (1 + 1e-7)
        assert val <= sweep * (1 + 1e-4)


def test_h2_norm_matches_frequency_integral():
    rng = np.random.default_rng(2)
    A, B, C, _ = _random_stable(rng)

    def f(w):
        G = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B)
        return np.real(np.trace(G @ G.conj().T))

    val, _ = integrate.quad(f, -np.inf, np.inf, limit=500)
    assert np.isclose(h2_norm_squared(A, B, C), val / (2 * np.pi), rtol=1e-6)


def test_bare_lu_skelton_building_peak():
    """method.md section 7: bare structure ||T1||inf = 2109.6 at 0.2013 rad/s (damping ratio ~0.003)."""
    m = load_model("lu-skelton-5story")
    sp = standard_plant(build_plant(m), np.zeros(10))
    cl = closed_loop(sp, Controller.zero(5, 8))
    val, w = hinf_norm(cl.A, *cl.hinf)
    assert abs(val - 2109.6) < 0.1
    assert abs(w - 0.2013) < 1e-3
