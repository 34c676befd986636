"""Exact compression of a modal plant's signals before Step A (hybrid_design.compression): the compressed plant
is smaller, any controller of it mapped back gives the original plant the same closed-loop norms (frequency
responses and H2 norms computed here from the state-space data), and Step A on the compressed plant reaches the
optimum of Step A on the uncompressed one."""

from __future__ import annotations

import numpy as np
import pytest
from hybrid_common.model import model_from_dict
from hybrid_common.plant import Controller, build_plant, closed_loop, standard_plant
from hybrid_design.buildings import si_building
from hybrid_design.compression import compress
from hybrid_design.reduction import modal_plant
from hybrid_design.synthesis import solve_step_a


@pytest.fixture(scope="module")
def modal5():
    """The 2-mode modal plant of the generated 5-story SI building at the bare structure."""
    model = model_from_dict(si_building(5))
    p = np.zeros(len(model.devices))
    return standard_plant(modal_plant(build_plant(model), model, p, 2), p)


def _sigmas(A, B, C, D, w: float) -> np.ndarray:  # noqa: ANN001
    """Singular values of ``C (jw I - A)^-1 B + D``."""
    G = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D
    return np.linalg.svd(G, compute_uv=False)


def _h2_sq(A, B, C) -> float:  # noqa: ANN001
    """``||C (sI - A)^-1 B||_2^2`` from the Lyapunov equation solved as a linear system (Kronecker form)."""
    n = A.shape[0]
    X = np.linalg.solve(np.kron(np.eye(n), A) + np.kron(A, np.eye(n)), -(B @ B.T).reshape(-1, order="F"))
    return float(np.trace(C @ X.reshape(n, n, order="F") @ C.T))


def test_sizes_shrink_to_what_the_modes_see(modal5) -> None:
    small, maps = compress(modal5)
    assert small.A.shape == modal5.A.shape  # the state is kept
    assert small.Bu.shape[1] == 2 < modal5.Bu.shape[1]  # 5 forces act on 2 modes through 2 directions
    assert small.Cy.shape[0] == 4 < modal5.Cy.shape[0]  # 8 measurements of a 4-state modal model
    assert small.hinf.Cz.shape[0] <= 4 < modal5.hinf.Cz.shape[0]
    assert maps.Ty.shape == (4, 8) and np.allclose(maps.Ty @ maps.Ty.T, np.eye(4))


def test_a_controller_mapped_back_gives_the_same_closed_loop_norms(modal5) -> None:
    """A random stable controller of the compressed plant and its map back on the original plant: the same
    H-inf singular values at every frequency and the same H2 norm (the signals removed carry nothing)."""
    small, maps = compress(modal5)
    rng = np.random.default_rng(7)
    nc, m, ny = 4, small.Bu.shape[1], small.Cy.shape[0]
    Kt = Controller(-3.0 * np.eye(nc) + 0.3 * rng.standard_normal((nc, nc)), rng.standard_normal((nc, ny)),
                    0.1 * rng.standard_normal((m, nc)), 0.1 * rng.standard_normal((m, ny)))
    K = maps.controller(Kt)
    assert K.Bc.shape[1] == modal5.Cy.shape[0] and K.Cc.shape[0] == modal5.Bu.shape[1]
    c_small, c_orig = closed_loop(small, Kt), closed_loop(modal5, K)
    np.testing.assert_allclose(c_small.A, c_orig.A, atol=1e-12 * np.abs(c_orig.A).max())
    assert np.linalg.eigvals(c_orig.A).real.max() < 0  # (the H2 norms below exist)
    for w in (0.0, 1.0, 7.0, 30.0, 200.0):
        s_small, s_orig = _sigmas(c_small.A, *c_small.hinf, w), _sigmas(c_orig.A, *c_orig.hinf, w)
        k = min(len(s_small), len(s_orig))
        np.testing.assert_allclose(s_small[:k], s_orig[:k], rtol=1e-9, atol=1e-12 * s_orig.max())
        assert np.all(s_orig[k:] <= 1e-9 * s_orig.max())  # the outputs dropped are zero
    B2s, C2s, _ = c_small.h2
    B2o, C2o, _ = c_orig.h2
    assert _h2_sq(c_small.A, B2s, C2s) == pytest.approx(_h2_sq(c_orig.A, B2o, C2o), rel=1e-9)


@pytest.mark.timeout(60)
def test_step_a_on_the_compressed_plant_reaches_the_uncompressed_optimum(modal5) -> None:
    gamma1 = 33.0
    small, maps = compress(modal5)
    full = solve_step_a(modal5, gamma1)  # the SDP with every signal
    compressed = solve_step_a(small, gamma1)
    assert compressed.h2_bound_sq == pytest.approx(full.h2_bound_sq, rel=1e-5)  # measured: 1e-8 apart
    # the mapped controller on the uncompressed modal plant: within gamma1, energy below the bound
    cl = closed_loop(modal5, maps.controller(compressed.controller))
    assert np.linalg.eigvals(cl.A).real.max() < 0
    peak = max(_sigmas(cl.A, *cl.hinf, w)[0] for w in np.concatenate([[0.0], np.logspace(-1, 3, 2000)]))
    assert peak <= gamma1 * (1 + 1e-6)
    B2, C2, _ = cl.h2
    assert _h2_sq(cl.A, B2, C2) <= compressed.h2_bound_sq * (1 + 1e-6)
