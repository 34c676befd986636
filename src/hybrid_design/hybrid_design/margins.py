"""Margins of a design as it runs digitally: how much delay, actuator lag and model error it can take (ROS-free).

For a design ``(model, p, K)`` at a sample rate the controller is discretised as the node runs it
(:data:`hybrid_common.constants.DEFAULT_DISCRETISATION`, :func:`hybrid_common.discretisation.discretise`) and the
plant is sampled exactly with a zero-order hold on the commands; a transport delay ``(d + f) T`` is a discrete-time
augmentation (:mod:`hybrid_common.sampled_delay`: the period split at ``f``, ``d + 1`` stored commands; no Pade
approximation) and a first-order actuator ``tau s' + s = c`` of bandwidth ``1 / (2 pi tau)`` adds its states to
the continuous plant before sampling.  The sampled closed loop is stable when the spectral radius of its state
matrix is below 1; its ``||T1||inf`` is the peak over ``0 < omega <= pi / T`` of the largest singular value of the
discrete transfer function from the (held) ground acceleration -- and the sensor noise in case A6 -- to ``z1``.

Margins (:func:`design_margins`), each searched on a grid from the nominal value outwards and refined by bisection
at the first point that fails:

* ``delay_s`` / ``delay_s_perf``: the largest delay (s) with a stable loop / with ``||T1||inf <= 1.1 gamma1``
  (searched up to :data:`DELAY_SEARCH_SAMPLES` periods; a margin beyond that is reported as such);
* ``actuator_bandwidth_hz`` / ``..._perf``: the lowest first-order actuator bandwidth (Hz) down to which every
  bandwidth is stable / meets the 10 %; 0 when every searched bandwidth does;
* ``stiffness_factor`` / ``damping_factor``: the smallest uniform factor on the bare story stiffness / damping
  (the devices ``p`` unchanged) down to which the loop stays stable.

A margin is ``None`` when the nominal sampled loop (ideal actuator, no delay) already fails that criterion.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.linalg as sla
from hybrid_common.blas_threads import numeric_blas_threads
from hybrid_common.constants import DEFAULT_DISCRETISATION
from hybrid_common.discretisation import discretise
from hybrid_common.model import BuildingModel
from hybrid_common.plant import Controller, build_plant, standard_plant, structural_matrices
from hybrid_common.sampled_loop import first_order_actuator, sampled_loop, spectral_radius

#: Longest delay searched, in sample periods.
DELAY_SEARCH_SAMPLES = 32
#: ``||T1||inf`` may exceed ``gamma1`` by this fraction for the ``*_perf`` margins.
PERF_TOLERANCE = 0.10
#: Actuator bandwidths searched: from this many times the sample rate down to this fraction of the lowest mode.
BANDWIDTH_HIGH_PER_RATE = 10.0
BANDWIDTH_LOW_PER_MODE = 0.01
#: Lowest stiffness factor searched (a shear building without story stiffness is a mechanism).
STIFFNESS_SEARCH_MIN = 0.02
#: Relative resolution of the bisections.
RESOLUTION = 1e-2
#: Frequencies of the ``||T1||inf`` grid (log-spaced up to Nyquist, plus the closed-loop pole angles).
NORM_GRID = 160


def discrete_hinf(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, T: float) -> float:
    """Peak of ``sigma_max(C (e^{j w T} I - A)^-1 B + D)`` over ``0 < w <= pi / T``: a log grid, the angles of the
    poles, then a local refinement around the largest value (``inf`` if ``A`` is not Schur stable)."""
    if spectral_radius(A) >= 1.0:
        return math.inf
    H, Q = sla.hessenberg(A, calc_q=True)
    Bq, Cq = Q.T @ B, C @ Q
    eye = np.eye(A.shape[0])
    chunk = max(1, int(2e6 // max(1, A.shape[0] ** 2)))  # frequencies per batched solve (bounded memory)

    def sig(theta: np.ndarray) -> np.ndarray:
        out = []
        for i in range(0, theta.size, chunk):
            Z = np.exp(1j * theta[i:i + chunk])[:, None, None] * eye - H
            G = D + Cq @ np.linalg.solve(Z, np.broadcast_to(Bq, (Z.shape[0],) + Bq.shape))
            out.append(np.linalg.norm(G, ord=2, axis=(1, 2)))
        return np.concatenate(out)

    poles = np.abs(np.angle(np.linalg.eigvals(A)))
    grid = np.unique(np.concatenate([np.geomspace(1e-4, math.pi, NORM_GRID), poles[poles > 1e-6]]))
    s = sig(grid)
    i = int(np.argmax(s))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    fine = np.linspace(lo, hi, 41)
    return float(max(s[i], np.max(sig(fine))))


class _Loop:
    """The design at one sample rate: builds the sampled closed loop for a delay, an actuator lag, a model."""

    def __init__(self, model: BuildingModel, p: np.ndarray, K: Controller, T: float, method: str) -> None:
        self.model, self.p, self.T = model, np.asarray(p, dtype=float), float(T)
        self.Kd = discretise(K, T, method)
        self.sp = standard_plant(build_plant(model), self.p)

        self._radius: dict[tuple[float, float], float] = {}  # spectral radius by (delay, tau), nominal building

    def system(self, delay: float = 0.0, tau: float = 0.0, model: BuildingModel | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        sp = self.sp if model is None else standard_plant(build_plant(model), self.p)
        return sampled_loop(sp, self.Kd, delay, first_order_actuator(tau))

    def stable(self, delay: float = 0.0, tau: float = 0.0, model: BuildingModel | None = None) -> bool:
        if model is not None:
            return spectral_radius(self.system(model=model)[0]) < 1.0
        key = (float(delay), float(tau))
        if key not in self._radius:
            self._radius[key] = spectral_radius(self.system(delay, tau)[0])
        return self._radius[key] < 1.0

    def hinf(self, delay: float = 0.0, tau: float = 0.0) -> float:
        if not self.stable(delay, tau):  # known unstable: no frequency sweep
            return math.inf
        return discrete_hinf(*self.system(delay, tau), self.T)


def _first_failure(values: list[float], ok: Callable[[float], bool], log_scale: bool = False,
                   abs_tol: float = 0.0) -> tuple[float | None, bool]:
    """Walk ``values`` (nominal first) while ``ok``; bisect between the last good and the first bad value to
    ``RESOLUTION`` relative (or ``abs_tol``, whichever is coarser).

    Returns ``(margin, beyond)``: the last good value (``None`` if the first fails) and whether every value was
    good (the margin lies beyond the search).
    """
    if not ok(values[0]):
        return None, False
    good = values[0]
    for v in values[1:]:
        if ok(v):
            good = v
            continue
        bad = v
        while abs(bad - good) > max(RESOLUTION * max(abs(good), abs(bad)), abs_tol):
            mid = math.sqrt(good * bad) if log_scale and good > 0 and bad > 0 else 0.5 * (good + bad)
            if ok(mid):
                good = mid
            else:
                bad = mid
        return good, False
    return good, True


def design_margins(model: BuildingModel, p: np.ndarray, K: Controller, gamma1: float, sample_rate: float,
                   method: str = DEFAULT_DISCRETISATION) -> dict[str, Any]:
    """The ``margins`` of a design (module docstring) at ``sample_rate`` (Hz) with the controller discretised by
    ``method``.  Returns the summary block (keys ``sample_rate``, ``delay_s``, ``delay_s_perf``,
    ``actuator_bandwidth_hz``, ``actuator_bandwidth_hz_perf``, ``stiffness_factor``, ``damping_factor`` and what was
    searched).

    Runs with one BLAS thread (:func:`hybrid_common.blas_threads.numeric_blas_threads`): its matrices are small,
    and OpenBLAS's threads on a loaded machine made the same search 7x slower (1.7 s vs 12.4 s measured on a
    5-story design on 2 busy cores)."""
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate: must be a finite number > 0 (Hz), got {sample_rate!r}")
    with numeric_blas_threads():
        return _design_margins(model, p, K, gamma1, sample_rate, method)


def _design_margins(model: BuildingModel, p: np.ndarray, K: Controller, gamma1: float, sample_rate: float,
                    method: str) -> dict[str, Any]:
    T = 1.0 / float(sample_rate)
    loop = _Loop(model, p, K, T, method)
    limit = (1.0 + PERF_TOLERANCE) * float(gamma1)

    def meets(**kw: Any) -> bool:  # noqa: ANN401
        return loop.hinf(**kw) <= limit

    nominal_hinf = loop.hinf()
    # delays: quarter samples to 2 T, then steps growing by a quarter up to the end of the search
    steps = list(np.arange(0.0, 2.0, 0.25))
    while steps[-1] < DELAY_SEARCH_SAMPLES:
        steps.append(min(DELAY_SEARCH_SAMPLES, max(steps[-1] + 0.25, round(steps[-1] * 1.25 * 4) / 4)))
    delays = [float(v) * T for v in steps]
    delay_s, delay_beyond = _first_failure(delays, lambda d: loop.stable(delay=d), abs_tol=RESOLUTION * T)
    # the performance margin lies below the stability margin (the norm grows without bound towards it)
    if delay_s is None or delay_beyond:
        perf_delays = delays
    else:
        perf_delays = [d for d in delays if d < delay_s]
        perf_delays.append(delay_s * (1.0 + RESOLUTION))  # just unstable: fails, so the bisection ends below
    delay_perf, delay_perf_beyond = _first_failure(perf_delays, lambda d: meets(delay=d), abs_tol=RESOLUTION * T)
    # actuator bandwidths, from (nearly) ideal downwards
    M, _, Kst = structural_matrices(model, loop.p)
    w1 = float(np.sqrt(np.min(sla.eigh(Kst, M, eigvals_only=True))))
    f_hi, f_lo = BANDWIDTH_HIGH_PER_RATE * sample_rate, BANDWIDTH_LOW_PER_MODE * w1 / (2 * math.pi)
    bands = list(np.geomspace(f_hi, f_lo, int(4 * math.log10(f_hi / f_lo)) + 2))

    def tau(f: float) -> float:
        return 1.0 / (2.0 * math.pi * f)

    bw, bw_all = _first_failure(bands, lambda f: loop.stable(tau=tau(f)), log_scale=True)
    bw_perf, bw_perf_all = _first_failure(bands, lambda f: meets(tau=tau(f)), log_scale=True)
    # model error: uniform factors on the bare building
    def scaled(kind: str, f: float) -> BuildingModel:
        if kind == "stiffness":
            return replace(model, story_stiffness=tuple(v * f for v in model.story_stiffness))
        return replace(model, story_damping=tuple(v * f for v in model.story_damping))

    k_grid = [1.0]
    while k_grid[-1] > STIFFNESS_SEARCH_MIN:
        k_grid.append(max(STIFFNESS_SEARCH_MIN, k_grid[-1] * 0.85))
    k_factor, k_beyond = _first_failure(k_grid, lambda f: loop.stable(model=scaled("stiffness", f)),
                                        abs_tol=RESOLUTION)
    d_grid = [1.0 - 0.1 * i for i in range(10)] + [0.0]
    d_factor, _ = _first_failure(d_grid, lambda f: loop.stable(model=scaled("damping", f)), abs_tol=RESOLUTION)
    return {
        "sample_rate": float(sample_rate),
        "discretisation": loop.Kd.method,
        "stable_nominal": delay_s is not None,
        "hinf_sampled": nominal_hinf if math.isfinite(nominal_hinf) else None,
        "perf_limit": limit,
        "delay_s": delay_s,
        "delay_s_perf": delay_perf,
        "delay_search_max_s": float(delays[-1]),
        "delay_s_beyond_search": bool(delay_beyond),
        "delay_s_perf_beyond_search": bool(delay_perf_beyond),
        "actuator_bandwidth_hz": None if bw is None else (0.0 if bw_all else float(bw)),
        "actuator_bandwidth_hz_perf": None if bw_perf is None else (0.0 if bw_perf_all else float(bw_perf)),
        "actuator_bandwidth_search_hz": [float(f_lo), float(f_hi)],
        "stiffness_factor": k_factor,
        "stiffness_factor_beyond_search": bool(k_beyond),
        "damping_factor": d_factor,
    }


def margins_line(m: dict[str, Any]) -> str:
    """One line of text for the design summary."""
    def ms(v: float | None, beyond: bool) -> str:
        if v is None:
            return "none"
        return (">" if beyond else "") + f"{v:.3g} s"

    def hz(v: float | None) -> str:
        return "none" if v is None else ("any" if v == 0.0 else f">= {v:.3g} Hz")

    def fac(v: float | None, beyond: bool = False) -> str:
        return "none" if v is None else ("<=" if beyond else "") + f"{v:.3g}"

    return (f"margins at {m['sample_rate']:g} Hz ({m['discretisation']}): delay "
            f"{ms(m['delay_s'], m['delay_s_beyond_search'])} "
            f"(perf {ms(m['delay_s_perf'], m['delay_s_perf_beyond_search'])}), actuator bandwidth "
            f"{hz(m['actuator_bandwidth_hz'])} (perf {hz(m['actuator_bandwidth_hz_perf'])}), stiffness factor "
            f"{fac(m['stiffness_factor'], m['stiffness_factor_beyond_search'])}, damping factor "
            f"{fac(m['damping_factor'])}")
