"""Evaluation criteria J1..J9 (ROS-free): the peaks of one run, normalised by the uncontrolled building
(see :mod:`hybrid_testbed.evaluation` for their definitions), story heights and the seismic weight."""

from __future__ import annotations

import math

import numpy as np
from hybrid_common.constants import G_STD
from hybrid_common.model import BuildingModel
from hybrid_common.plant import structural_matrices

from .eval_config import EvaluationError
from .eval_simulation import SimResult

CRITERIA = ("J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9")
CRITERION_NAMES = {
    "J1": "peak drift ratio", "J2": "peak abs. acceleration", "J3": "peak base shear",
    "J4": "RMS drift ratio", "J5": "RMS abs. acceleration", "J6": "RMS base shear",
    "J7": "peak force / weight", "J8": "peak actuator stroke", "J9": "peak actuator power",
}


def story_heights(model: BuildingModel) -> np.ndarray:
    """Story heights ``h_i`` (story 1 first): ``model.extra['story_heights']`` or 1.0 (normalised) / 3.0 m (SI)."""
    N = model.n_floors
    raw = model.extra.get("story_heights")
    if raw is None:
        return np.full(N, 1.0 if model.units == "normalised" else 3.0)
    h = np.atleast_1d(np.asarray(raw, dtype=float))
    if h.size == 1:
        h = np.full(N, float(h[0]))
    if h.shape != (N,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
        raise EvaluationError(f"story_heights: expected one positive number or {N} (story 1 first), got {raw!r}")
    return h


def _rms(x: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def response_peaks(model: BuildingModel, p: np.ndarray, r: SimResult, heights: np.ndarray) -> dict[str, float]:
    """Raw (un-normalised) peak and RMS quantities of one run (model units)."""
    if not r.stable:
        return {k: math.inf for k in ("drift_ratio_peak", "acc_peak", "base_shear_peak", "drift_ratio_rms",
                                      "acc_rms", "base_shear_rms", "force_peak", "stroke_peak", "power_peak",
                                      "drift_rate_act_peak", "top_disp_peak", "drift_peak")}
    M, _, _ = structural_matrices(model, p)
    q = r.q
    d = np.diff(np.hstack([np.zeros((q.shape[0], 1)), q]), axis=1)  # story drifts, story 1 first
    dd = np.diff(np.hstack([np.zeros((q.shape[0], 1)), r.qdot]), axis=1)
    vb = r.abs_acc @ np.diag(M)  # base shear sum_i m_i abs_acc_i
    acts = [a.story - 1 for a in model.actuators] or list(range(model.n_floors))
    d_act, dd_act = d[:, acts], dd[:, acts]
    s = r.s if r.s.size else np.zeros((q.shape[0], len(acts)))
    power = np.sum(np.abs(s * dd_act), axis=1) if s.shape[1] == len(acts) else np.zeros(q.shape[0])
    mx = (lambda a: float(np.max(np.abs(a))) if a.size else 0.0)  # noqa: E731
    return {
        "drift_ratio_peak": mx(d / heights),
        "acc_peak": mx(r.abs_acc),
        "base_shear_peak": mx(vb),
        "drift_ratio_rms": float(np.max(_rms(d) / heights)),
        "acc_rms": float(np.max(_rms(r.abs_acc))),
        "base_shear_rms": float(_rms(vb)),
        "force_peak": mx(s),
        "stroke_peak": mx(d_act),
        "power_peak": mx(power),
        "drift_rate_act_peak": mx(dd_act),
        "top_disp_peak": mx(q[:, -1]),
        "drift_peak": mx(d),
    }


def normalised_criteria(peaks: dict[str, float], unc: dict[str, float], weight: float) -> dict[str, float]:
    """J1..J9 of one run from its raw peaks and those of the uncontrolled building under the same motion."""
    def ratio(a: float, b: float) -> float:
        if not math.isfinite(a):
            return math.inf
        return a / b if b > 0 else (0.0 if a == 0 else math.inf)

    return {
        "J1": ratio(peaks["drift_ratio_peak"], unc["drift_ratio_peak"]),
        "J2": ratio(peaks["acc_peak"], unc["acc_peak"]),
        "J3": ratio(peaks["base_shear_peak"], unc["base_shear_peak"]),
        "J4": ratio(peaks["drift_ratio_rms"], unc["drift_ratio_rms"]),
        "J5": ratio(peaks["acc_rms"], unc["acc_rms"]),
        "J6": ratio(peaks["base_shear_rms"], unc["base_shear_rms"]),
        "J7": ratio(peaks["force_peak"], weight),
        "J8": ratio(peaks["stroke_peak"], unc["stroke_peak"]),
        "J9": ratio(peaks["power_peak"], unc["drift_rate_act_peak"] * weight),
    }


def seismic_weight(model: BuildingModel, p: np.ndarray | None = None) -> float:
    M, _, _ = structural_matrices(model, p)
    return float(G_STD * np.trace(M))
