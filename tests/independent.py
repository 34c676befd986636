"""Independent reference computations for the tests: written from the textbook definitions, sharing no code with
``hybrid_common.plant`` or ``hybrid_design.norms``.

* :func:`shear_building_loop` builds the closed loop of docs/method.md section 2 from the model's masses, story
  stiffness/damping and device list directly (M, D, K matrices by hand, state ``[q; qdot]``).
* :func:`zoh_controller_outputs` discretises a controller with ``scipy.signal.cont2discrete`` (ZOH) and steps it by
  hand from zero state; :func:`tendon_story_forces` turns floor forces into the story forces of one horizontal
  actuator per story (story ``i`` carries the floor forces of floors ``i..N``).
* :func:`peak_gain` is the largest singular value of ``C (jwI - A)^-1 B + D`` over a dense grid with fine
  refinement around every pole (``numpy.linalg.solve`` per frequency).
"""

from __future__ import annotations

import numpy as np


def _story_pattern(n: int, story: int) -> np.ndarray:
    """Spring on story ``story`` (floor ``story`` to ``story-1``; story 1 to the ground), floors 1..n."""
    S = np.zeros((n, n))
    i = story - 1
    S[i, i] += 1.0
    if i > 0:
        S[i - 1, i - 1] += 1.0
        S[i, i - 1] -= 1.0
        S[i - 1, i] -= 1.0
    return S


def building_mdk(model, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # noqa: ANN001
    n = len(model.masses)
    M = np.diag(np.array(model.masses, dtype=float))
    K = sum(k * _story_pattern(n, s + 1) for s, k in enumerate(model.story_stiffness))
    D = sum(d * _story_pattern(n, s + 1) for s, d in enumerate(model.story_damping))
    for dev, v in zip(model.devices, p):
        if dev.kind == "stiffness":
            K = K + v * _story_pattern(n, dev.location)
        elif dev.kind == "damping":
            D = D + v * _story_pattern(n, dev.location)
        else:
            M = M.copy()
            M[dev.location - 1, dev.location - 1] += v
    return M, D, K


def shear_building_loop(model, p, K=None):  # noqa: ANN001, ANN201
    """``(Acl, B, C1, D1)`` of ``T1`` (ground-acceleration input ``w`` as docs/method.md: ``M qddot + D qdot + K q
    = u + M 1 w``) for the noise-free case with controller ``K = (Ac, Bc, Cc, Dc)`` (None: ``K = 0``)."""
    n = len(model.masses)
    M, Dm, Km = building_mdk(model, p)
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ Km, -Mi @ Dm]])
    Bw = np.concatenate([np.zeros(n), np.ones(n)])[:, None]
    Bu = np.zeros((2 * n, len(model.control_floors)))
    for j, f in enumerate(model.control_floors):
        Bu[n:, j] = Mi[:, f - 1]
    Cy = np.zeros((len(model.sensors), 2 * n))
    for r, s in enumerate(model.sensors):
        Cy[r, s.floor - 1 + (n if s.quantity == "velocity" else 0)] = 1.0
    if K is None:
        Ac, Bc, Cc, Dc = (np.zeros((0, 0)), np.zeros((0, Cy.shape[0])), np.zeros((Bu.shape[1], 0)),
                          np.zeros((Bu.shape[1], Cy.shape[0])))
    else:
        Ac, Bc, Cc, Dc = K.Ac, K.Bc, K.Cc, K.Dc
    Acl = np.block([[A + Bu @ Dc @ Cy, Bu @ Cc], [Bc @ Cy, Ac]])
    Bcl = np.vstack([Bw, np.zeros((Ac.shape[0], 1))])
    rows_C, rows_D = [], []
    for z in model.performance:
        i = z.location - 1
        if z.kind == "drift":
            c = np.zeros(2 * n + Ac.shape[0])
            c[i] = z.weight
            if i > 0:
                c[i - 1] = -z.weight
            rows_C.append(c)
            rows_D.append(0.0)
        else:  # floor acceleration qddot_i = row n+i of the closed-loop state derivative
            rows_C.append(z.weight * Acl[n + i])
            rows_D.append(z.weight * (Bcl[n + i, 0] - (1.0 if z.reading == "absolute" else 0.0)))
    return Acl, Bcl, np.array(rows_C), np.array(rows_D)[:, None]


def peak_gain(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, n_grid: int = 3000) -> float:
    """Largest singular value of the frequency response over a dense log grid plus fine grids at every pole."""
    eig = np.linalg.eigvals(A)
    wmax = 20 * max(1.0, np.abs(eig).max())
    grids = [np.logspace(-4, np.log10(wmax), n_grid), [0.0]]
    for lam in eig:
        half_width = max(abs(lam.real), 1e-9)
        grids.append(abs(lam.imag) + half_width * np.linspace(-4, 4, 161))
    w = np.unique(np.abs(np.concatenate(grids)))
    eye = np.eye(A.shape[0])
    return max(np.linalg.svd(D + C @ np.linalg.solve(1j * wk * eye - A, B), compute_uv=False)[0] for wk in w)


def zoh_controller_outputs(K, Y: np.ndarray, period: float) -> np.ndarray:  # noqa: ANN001
    """``u[k] = Cd x[k] + Dd y[k]``, ``x[k+1] = Ad x[k] + Bd y[k]`` from ``x[0] = 0`` for the samples ``Y`` (rows),
    with ``scipy.signal.cont2discrete`` (ZOH at ``period`` s) of the continuous controller ``K`` (``Ac``..``Dc``)."""
    import scipy.signal as ssig

    Ad, Bd, Cd, Dd, _ = ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), period, method="zoh")
    x = np.zeros(Ad.shape[0])
    out = []
    for y in Y:
        out.append(Cd @ x + Dd @ y)
        x = Ad @ x + Bd @ y
    return np.array(out)


def tendon_story_forces(u: np.ndarray) -> np.ndarray:
    """Story forces of one horizontal actuator per story for floor forces ``u`` (last axis: floors 1..N): story
    ``i`` carries the sum of the floor forces of floors ``i..N``."""
    return np.cumsum(u[..., ::-1], axis=-1)[..., ::-1]


def design_fingerprint(model_name: str, p: dict[str, float], mats: dict[str, np.ndarray]) -> str:
    """The controller's ``design_fingerprint`` from its definition (docs/parameters.md): the first 16 hex digits of
    SHA-256 over the sorted-key JSON of the model name, ``p`` (device -> value) and the four matrices ``Ac``..``Dc``
    (row-major values and shapes)."""
    import hashlib
    import json

    arrays = {k: np.asarray(mats[k], dtype=float) for k in ("Ac", "Bc", "Cc", "Dc")}
    key = json.dumps({"model": model_name, "p": {str(d): float(v) for d, v in p.items()},
                      "K": {k: [float(v) for v in M.ravel()] for k, M in arrays.items()},
                      "shapes": {k: list(M.shape) for k, M in arrays.items()}}, sort_keys=True)
    return hashlib.sha256(key.encode()).hexdigest()[:16]
