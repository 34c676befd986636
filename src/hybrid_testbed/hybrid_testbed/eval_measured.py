"""The evaluation criteria J1..J9 of a measured run (ROS-free): ``hybrid-evaluate --run RECORD --design FILE``.

The run is the run phase of the control PC's record (the bridge's ``*.record.npz``, ``hybrid_common.contract.
CONTROL_RECORD_FIELDS``; :func:`hybrid_testbed.testbed_summary.run_from_control_record`): the tared response
channels, the ground acceleration the DAQ measured and the story forces sent (held between commands).  Each
criterion is normalised as in :mod:`hybrid_testbed.evaluation`, by the uncontrolled building (the design's model
without devices, :func:`hybrid_testbed.testbed_summary.offline_open_loop`) under the *measured* ground
acceleration at the record's sample rate, J7 by the seismic weight of the design's model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.design_io import Design

from . import testbed_summary as tsum
from .eval_config import EvaluationError
from .eval_criteria import CRITERIA, CRITERION_NAMES, normalised_criteria, response_peaks, seismic_weight, story_heights
from .eval_simulation import SimResult


def _result(t: np.ndarray, q: np.ndarray, qdot: np.ndarray, acc: np.ndarray, s: np.ndarray,
            ag: np.ndarray) -> SimResult:
    n = t.size
    return SimResult(t, q, qdot, acc, np.zeros((n, 0)), s, np.zeros_like(q), ag, "measured", 0.0)


def evaluate_record(path: str | Path, design: Design) -> dict[str, Any]:
    """``{record, samples, sample_rate, criteria: {J1..J9}, peaks, uncontrolled_peaks}`` of the measured run in the
    control record ``path``, with the design's model and ``p``.  Raises :class:`EvaluationError` for a record that
    is missing, unreadable, of another building or without the response channels."""
    rec = tsum.load_control_record(path)
    if rec is None:
        raise EvaluationError(f"--run: {str(path)!r} is not a control record (the bridge's *.record.npz)")
    model = design.model
    floors = [f"floor_{i}" for i in range(1, model.n_floors + 1)]
    actuators = [a.name for a in model.actuators]
    if [str(a) for a in rec["actuator_names"]] != actuators:
        raise EvaluationError(f"--run: the record's actuators {list(rec['actuator_names'])} are not the design "
                              f"model's {actuators}")
    run = tsum.run_from_control_record(rec, floors, model.input_names)
    if run.n == 0 or not run.complete():
        raise EvaluationError(f"--run: no complete run phase in {path} (missing: {run.missing}); the criteria need "
                              "the response channels (response.floor_<i>.position|velocity|acceleration)")
    dt = 1.0 / float(rec["sample_rate"])
    heights = story_heights(model)
    measured = response_peaks(model, design.p, _result(run.t, run.q, run.qdot, run.abs_acc, run.story_forces,
                                                       run.ground_accel), heights)
    bare = tsum.offline_open_loop(model, run.ground_accel, dt, None)
    unc = response_peaks(tsum.bare_model(model), np.zeros(0), _result(
        run.t, bare["q"], bare["qdot"], bare["abs_acc"], np.zeros((run.n, len(actuators))), run.ground_accel),
        heights)
    crit = normalised_criteria(measured, unc, seismic_weight(model))
    return {"record": str(path), "samples": run.n, "sample_rate": 1.0 / dt, "design_id": design.design_id,
            "criteria": crit, "peaks": measured, "uncontrolled_peaks": unc}


def format_measured(result: dict[str, Any]) -> str:
    """One line per criterion: ``J1  peak drift ratio  0.512``."""
    lines = [f"measured run {result['record']}: {result['samples']} samples at {result['sample_rate']:g} Hz "
             f"(criteria normalised by the uncontrolled design model under the measured ground motion)"]
    lines += [f"{j:3s} {CRITERION_NAMES[j]:24s} {result['criteria'][j]:.4g}" for j in CRITERIA]
    return "\n".join(lines)
