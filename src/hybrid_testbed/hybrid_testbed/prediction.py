"""Prediction next to measurement (ROS-free): the design model driven by what the plant measured and applied.

The ``predicted`` row of ``hybrid-testbed``'s report is the DESIGN model (the design's model with the design's
passive devices ``p``) simulated with the exact sampled simulation (:func:`structure_sim.simulation.simulate`:
floor forces held over each sample, ground acceleration linear between samples) from rest, driven by

* the ground acceleration ``a_g(t_k)`` the plant recorded (its full-rate record, ``a_g``), and
* the actuator story forces actually applied over ``[t_k, t_{k+1})`` (the record's ``force``, after saturation and
  the watchdog), as floor forces ``f = T s`` (:func:`hybrid_common.actuation.incidence_matrix`).

The prediction error per story ``i`` is the normalised RMS error of the interstory drift ``d_i = q_i - q_{i-1}``,
normalised by the RMS of the **measured** drift (not by its range)::

    NRMSE_i = sqrt(mean_k (d_i^pred(t_k) - d_i^meas(t_k))^2) / sqrt(mean_k d_i^meas(t_k)^2)

a dimensionless number: 0 = the model predicts the story exactly, 1 = an error as large as the response itself.
(A story with no measured drift at all has NRMSE 0 if it is predicted at rest too, else ``inf``.)  With today's
plants (the sim or the fake DAQ simulating exactly the design model) the prediction is the plant's own
trajectory up to round-off; on a real building it is the first sign that the model is wrong.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hybrid_common.actuation import incidence_matrix
from hybrid_common.model import BuildingModel
from structure_sim.simulation import simulate

from .testbed_summary import RecordedRun, story_drifts


@dataclass(frozen=True)
class Prediction:
    """The design model's response to the recorded input: ``q``, ``qdot`` ``(K, N)`` (m, m/s), ``abs_acc``
    ``(K, N)`` (m/s^2), ``story_forces`` ``(K, A)`` the applied forces it was driven by (N), and ``nrmse`` the
    drift NRMSE per story (:func:`drift_nrmse`, story 1 first)."""

    q: np.ndarray
    qdot: np.ndarray
    abs_acc: np.ndarray
    story_forces: np.ndarray
    nrmse: np.ndarray


def drift_nrmse(measured_q: np.ndarray, predicted_q: np.ndarray) -> np.ndarray:
    """Per story, the RMS of the drift error over the RMS of the measured drift (module docstring);
    ``measured_q`` and ``predicted_q`` floor displacements ``(K, N)``."""
    d_meas, d_pred = story_drifts(measured_q), story_drifts(predicted_q)
    if d_meas.shape != d_pred.shape:
        raise ValueError(f"predicted drifts {d_pred.shape} do not match the measured ones {d_meas.shape}")
    err = np.sqrt(np.mean((d_pred - d_meas) ** 2, axis=0))
    ref = np.sqrt(np.mean(d_meas**2, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ref > 0, err / np.where(ref > 0, ref, 1.0), np.where(err > 0, np.inf, 0.0))


def predict(model: BuildingModel, p: np.ndarray, recorded: RecordedRun, dt: float) -> Prediction:
    """The design model (``model`` at ``p``) driven by ``recorded``'s ground acceleration and applied story forces
    (sample period ``dt`` s), and its drift NRMSE against ``recorded``'s drift.  ``recorded`` must be complete
    (:meth:`RecordedRun.complete`: every sample finite)."""
    if not recorded.complete():
        raise ValueError("predict: the recorded run has missing or non-finite samples")
    T = incidence_matrix(model)  # (N, A): floor forces f = T s
    s = np.asarray(recorded.story_forces, dtype=float)
    X, acc = simulate(model, np.asarray(recorded.ground_accel, dtype=float), dt, np.asarray(p, dtype=float),
                      floor_forces=s @ T.T)
    N = model.n_floors
    q = X[:, :N]
    return Prediction(q, X[:, N:], acc, s, drift_nrmse(recorded.q, q))
