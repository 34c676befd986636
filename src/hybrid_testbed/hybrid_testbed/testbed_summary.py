"""Summary numerics of a testbed run (ROS-free): response metrics, offline reference runs, recorded-run I/O.

Used by ``hybrid-testbed`` (:mod:`hybrid_testbed.launcher`).  Conventions are those of :mod:`hybrid_common.model`:
``q`` floor displacements relative to the ground (floor 1 first), story ``i`` drift ``q_i - q_{i-1}``
(``q_0 = 0``), ``abs_acc`` absolute floor accelerations ``qddot + a_g``, ``story_forces`` the horizontal actuator
story forces ``s`` after saturation (what acts on the structure), ``floor_forces`` the design's ``u``.

Metrics (units of the model: SI m, m/s^2, N; normalised otherwise):

* ``peak_drift``: ``max_{i,k} |d_i(t_k)|``; ``rms_drift``: ``max_i sqrt(mean_k d_i(t_k)^2)`` (worst story);
* ``peak_abs_acc``: ``max_{j,k} |qddot_j + a_g|``;
* ``peak_force``: ``max_{a,k} |s_a(t_k)|``; ``rms_force``: ``max_a sqrt(mean_k s_a(t_k)^2)`` (worst actuator).

The uncontrolled (bare: the model without any added device) and passive-only (design ``p``, ``K = 0``) rows are
simulated offline with :func:`structure_sim.simulation.simulate` on the same sampled ground motion (with an
evaluation model, on its plant: :class:`structure_sim.evaluation_plant.EvaluationPlant`, zero commands); the
``predicted`` row is the design model driven by the recorded ground acceleration and applied forces
(:mod:`hybrid_testbed.prediction`).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from hybrid_common.contract import CONTROL_MODES, CONTROL_RECORD_FIELDS, CONTROL_RUN_MODES, PLANT_RECORD_FIELDS
from hybrid_common.evaluation_model import EvaluationModel
from hybrid_common.model import BuildingModel
from structure_sim.evaluation_plant import EvaluationPlant
from structure_sim.simulation import simulate

if TYPE_CHECKING:
    from .prediction import Prediction

ROWS = ("uncontrolled", "passive", "hybrid", "predicted")
METRICS = ("peak_drift", "rms_drift", "peak_abs_acc", "peak_force", "rms_force")
METRIC_LABELS = {
    "peak_drift": "peak drift", "rms_drift": "RMS drift", "peak_abs_acc": "peak abs acc",
    "peak_force": "peak force", "rms_force": "RMS force",
}


def story_drifts(q: np.ndarray) -> np.ndarray:
    """Story drifts ``d_i = q_i - q_{i-1}`` (``q_0 = 0``) of floor displacements ``q`` of shape ``(K, N)``."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    return np.diff(np.hstack([np.zeros((q.shape[0], 1)), q]), axis=1)


def _peak(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x))) if x.size else 0.0


def _rms_worst(x: np.ndarray) -> float:
    x = np.atleast_2d(np.asarray(x, dtype=float))
    if x.size == 0:
        return 0.0
    return float(np.max(np.sqrt(np.mean(x**2, axis=0))))


def response_metrics(q: np.ndarray, abs_acc: np.ndarray, story_forces: np.ndarray | None = None) -> dict[str, float]:
    """The metrics of the module docstring from ``q``, ``abs_acc`` ``(K, N)`` and ``story_forces`` ``(K, A)``."""
    d = story_drifts(q)
    s = np.zeros((d.shape[0], 0)) if story_forces is None else np.atleast_2d(np.asarray(story_forces, float))
    out = {
        "peak_drift": _peak(d), "rms_drift": _rms_worst(d), "peak_abs_acc": _peak(abs_acc),
        "peak_force": _peak(s), "rms_force": _rms_worst(s),
    }
    out["peak_drift_story"] = int(np.unravel_index(np.argmax(np.abs(d)), d.shape)[1] + 1) if d.size else 0
    return out


def bare_model(model: BuildingModel) -> BuildingModel:
    """The model without any designable device (the uncontrolled, bare structure)."""
    return dataclasses.replace(model, devices=())


def offline_open_loop(model: BuildingModel, ground_accel: np.ndarray, dt: float,
                      p: np.ndarray | None, evaluation: EvaluationModel | None = None) -> dict[str, np.ndarray]:
    """Offline run with zero control force: ``p = None`` is the bare structure, else the passive design ``p``.

    Uses the exact sampled core :func:`structure_sim.simulation.simulate` (force ZOH, ground FOH), or with
    ``evaluation`` the exact sampled plant of that evaluation model (its building and table; zero commands)."""
    m = bare_model(model) if p is None else model
    ag = np.asarray(ground_accel, dtype=float)
    N = model.n_floors
    if evaluation is not None:
        plant = EvaluationPlant(m, evaluation, dt, None if p is None else np.asarray(p, float))
        Q, QD, ACC = (np.empty((ag.size, N)) for _ in range(3))
        for k in range(ag.size):
            r = plant.response(None)
            Q[k], QD[k], ACC[k] = r.q, r.qdot, r.abs_acc
            if k + 1 < ag.size:
                plant.step(None, ag[k], ag[k + 1])
        return {"q": Q, "qdot": QD, "abs_acc": ACC}
    X, ACC = simulate(m, ag, dt, None if p is None else np.asarray(p, float))
    return {"q": X[:, :N], "qdot": X[:, N:], "abs_acc": ACC}


@dataclass
class RecordedRun:
    """A recorded run, aligned on the sample times ``t`` (s).

    From the plant's own full-rate record (:func:`run_from_plant_record`): ``q``, ``qdot``, ``abs_acc``,
    ``ground_accel``, ``story_forces`` the force actually applied (N, ``actuator_names`` order) and
    ``command_index`` the sample whose command produced it; ``floor_forces`` is the design's ``u`` from
    ``/controller/floor_forces`` (``input_names`` order) where received.  Missing samples are NaN;
    ``missing`` counts what the summary table needs, ``monitoring_missing`` what it does not.
    """

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    abs_acc: np.ndarray
    ground_accel: np.ndarray
    story_forces: np.ndarray
    floor_forces: np.ndarray
    floor_names: list[str] = field(default_factory=list)
    actuator_names: list[str] = field(default_factory=list)
    input_names: list[str] = field(default_factory=list)
    missing: dict[str, int] = field(default_factory=dict)
    source: str = "plant record"
    command_index: np.ndarray | None = None
    monitoring_missing: dict[str, int] = field(default_factory=dict)
    expected: int = 0  # samples the run should have (0: unknown)
    record_file: str = ""  # the plant record it was read from

    @property
    def n(self) -> int:
        return int(self.t.size)

    def complete(self) -> bool:
        """Every sample the summary needs is there (``missing`` all zero)."""
        return self.n > 0 and not any(self.missing.values())

    def missing_samples(self) -> int:
        """Samples the summary cannot use: absent from the record, or with a missing or non-finite value."""
        ok = self.usable()
        return int(max(self.expected, self.n) - int(ok.sum()))

    def usable(self) -> np.ndarray:
        """Per recorded sample: response and applied force present and finite."""
        return (np.all(np.isfinite(self.q), axis=1) & np.all(np.isfinite(self.abs_acc), axis=1)
                & np.all(np.isfinite(self.story_forces), axis=1))

    def save(self, out_dir: str | Path, stem: str = "hybrid_run") -> tuple[Path, Path]:
        """Write ``<stem>.npz`` (all arrays + names) and ``<stem>.csv`` (one row per sample)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        npz = out / f"{stem}.npz"
        extra = {} if self.command_index is None else {"command_index": self.command_index}
        np.savez(npz, t=self.t, q=self.q, qdot=self.qdot, abs_acc=self.abs_acc, ground_accel=self.ground_accel,
                 story_forces=self.story_forces, floor_forces=self.floor_forces,
                 floor_names=np.array(self.floor_names), actuator_names=np.array(self.actuator_names),
                 input_names=np.array(self.input_names), **extra)  # type: ignore[arg-type]  # numpy's stub: a key could be allow_pickle
        path = out / f"{stem}.csv"
        header = (["t", "ground_accel"] + [f"{f}.position" for f in self.floor_names]
                  + [f"{f}.velocity" for f in self.floor_names] + [f"{f}.abs_acceleration" for f in self.floor_names]
                  + [f"{a}.force" for a in self.actuator_names] + list(self.input_names))
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for k in range(self.n):
                w.writerow([repr(float(v)) for v in np.concatenate([
                    [self.t[k], self.ground_accel[k]], self.q[k], self.qdot[k], self.abs_acc[k],
                    self.story_forces[k], self.floor_forces[k]])])
        return npz, path


def stamp_key(t: float) -> int:
    """A sample time (s) as integer ns, the key of per-stamp dictionaries."""
    return int(round(t * 1e9))


def load_plant_record(path: str | Path) -> dict[str, np.ndarray] | None:
    """The plant's full-rate record (``hybrid_common.contract.PLANT_RECORD_FIELDS``), or None when the file is
    missing, unreadable or lacks a field."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if any(f not in data for f in PLANT_RECORD_FIELDS):
                return None
            return {f: np.asarray(data[f]) for f in PLANT_RECORD_FIELDS}
    except (OSError, ValueError):
        return None


def empty_plant_record(n_floors: int, n_actuators: int) -> dict[str, np.ndarray]:
    """A plant record without a sample (the fields :func:`run_from_plant_record` reads): for a run whose record is
    missing."""
    return {"t": np.zeros(0), "q": np.zeros((0, n_floors)), "qdot": np.zeros((0, n_floors)),
            "accel_abs": np.zeros((0, n_floors)), "a_g": np.zeros(0), "force": np.zeros((0, n_actuators)),
            "command_index": np.zeros(0, int)}


def _rows(x: Any, n: int) -> np.ndarray:
    """``x`` as ``(n, width)`` (a 1-D ``x`` is one column)."""
    x = np.asarray(x, dtype=float)
    return x.reshape(n, -1) if n else x.reshape(0, x.shape[-1] if x.ndim == 2 else 1)


def fill_floor_forces(run: RecordedRun, floor_forces: dict[int, list[float]]) -> None:
    """``run.floor_forces`` from the design's ``u`` received by stamp (integer ns, :func:`stamp_key` of ``run.t``);
    ``monitoring_missing["floor_forces"]`` the samples without one."""
    got = 0
    for i, k in enumerate(stamp_key(v) for v in run.t):
        if k in floor_forces:
            run.floor_forces[i], got = floor_forces[k], got + 1
    run.monitoring_missing = {"floor_forces": run.n - got}


def run_from_plant_record(record: dict[str, np.ndarray], expected: int, floor_forces: dict[int, list[float]],
                          n_inputs: int, floor_names: list[str], actuator_names: list[str],
                          input_names: list[str]) -> RecordedRun:
    """A :class:`RecordedRun` from the plant's full-rate record; ``floor_forces`` (the design's ``u``, by stamp in
    integer ns, from the controller's monitoring topic) fill ``floor_forces`` where received.

    ``missing``: ``samples`` absent from the record (of ``expected``) and recorded samples with a non-finite
    value (``non_finite``); ``monitoring_missing``: ``floor_forces`` not received."""
    t = np.asarray(record["t"], dtype=float).reshape(-1)
    n = t.size
    q, qd, acc, s = (_rows(record[k], n) for k in ("q", "qdot", "accel_abs", "force"))
    ag = np.asarray(record["a_g"], float).reshape(-1)
    run = RecordedRun(t, q, qd, acc, ag, s, np.full((n, n_inputs), np.nan), list(floor_names), list(actuator_names),
                      list(input_names), command_index=np.asarray(record["command_index"]).astype(int),
                      expected=int(expected))
    fill_floor_forces(run, floor_forces)
    finite = run.usable() & np.isfinite(ag)
    run.missing = {"samples": max(0, int(expected) - n), "non_finite": int(n - finite.sum())}
    return run


#: The names beside the fields of a control record (``hybrid_common.contract.CONTROL_RECORD_FIELDS``).
CONTROL_RECORD_NAMES = ("value_names", "actuator_names", "tare_names", "tare", "sample_rate")
#: The modes of the run phase in a control record (the hybrid run is made of these rows).
RUN_MODES = tuple(CONTROL_MODES.index(m) for m in CONTROL_RUN_MODES)


def load_control_record(path: str | Path) -> dict[str, np.ndarray] | None:
    """The bridge's record (the control PC's, ``hybrid_common.contract.CONTROL_RECORD_FIELDS`` and the names), or
    None when the file is missing, unreadable or lacks a field."""
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = (*CONTROL_RECORD_FIELDS, *CONTROL_RECORD_NAMES)
            if any(f not in data for f in keys):
                return None
            return {f: np.asarray(data[f]) for f in keys}
    except (OSError, ValueError):
        return None


def held_forces(force: np.ndarray) -> np.ndarray:
    """The story forces in force at each row: the last command sent (ZOH; zero before the first)."""
    out = np.zeros_like(force)
    held = np.zeros(force.shape[1])
    for k, row in enumerate(force):
        if np.all(np.isfinite(row)):
            held = row
        out[k] = held
    return out


def run_from_control_record(record: dict[str, np.ndarray], floor_names: list[str],
                            input_names: list[str], expected: int = 0) -> RecordedRun:
    """The hybrid run of the run-phase rows (``run``, ``safe_hold``) of the bridge's record: the tared values of the
    response channels (``response.floor_<i>.position|velocity|acceleration``; NaN without them: the run is then
    incomplete), ``ground.acceleration``, the story forces sent (held between commands, ZOH) and the sample each
    answers; ``t`` the DAQ's stamps.  ``missing``: rows without a response value (``no_response``), with a
    non-finite one, and ``samples`` the run's ``expected`` samples (0: the rows are the run, as in DAQ mode) the
    record lacks (frames lost on the way)."""
    run = np.isin(np.asarray(record["mode"]), RUN_MODES)
    names = [str(n) for n in record["value_names"]]
    vals = np.asarray(record["values"], float)[run]
    n = int(run.sum())

    def cols(quantity: str) -> np.ndarray:
        out = np.full((n, len(floor_names)), np.nan)
        for i, f in enumerate(floor_names):
            name = f"response.{f}.{quantity}"
            if name in names:
                out[:, i] = vals[:, names.index(name)]
        return out

    q, qd, acc = cols("position"), cols("velocity"), cols("acceleration")
    ag = vals[:, names.index("ground.acceleration")] if "ground.acceleration" in names else np.full(n, np.nan)
    force = held_forces(np.asarray(record["force"], float)[run])
    out = RecordedRun(np.asarray(record["stamp"], float)[run], q, qd, acc, ag, force,
                      np.full((n, len(input_names)), np.nan), list(floor_names),
                      [str(a) for a in record["actuator_names"]], list(input_names), source="control record",
                      command_index=np.asarray(record["answers"])[run].astype(int),
                      monitoring_missing={"floor_forces": n}, expected=max(n, int(expected)))
    finite = out.usable() & np.isfinite(ag)
    out.missing = {"samples": max(0, int(expected) - n), "no_response": n if not np.isfinite(q).any() and n else 0,
                   "non_finite": int(n - finite.sum())}
    return out


def incomplete_row(recorded: RecordedRun) -> dict[str, Any]:
    """The hybrid row of a run with missing data: no metrics, how much is missing."""
    row: dict[str, Any] = {m: float("nan") for m in METRICS}
    row.update(peak_drift_story=0, samples=int(recorded.usable().sum()), incomplete=True,
               missing_samples=recorded.missing_samples(), expected_samples=max(recorded.expected, recorded.n))
    return row


def summary_rows(model: BuildingModel, p: np.ndarray, ground_accel: np.ndarray, dt: float,
                 recorded: RecordedRun | None, predicted: Prediction | None = None,
                 evaluation: EvaluationModel | None = None) -> dict[str, dict[str, float]]:
    """``{uncontrolled, passive, hybrid, predicted}`` metric rows; the hybrid row from ``recorded`` (omitted when
    None), the predicted row from ``predicted`` (:func:`hybrid_testbed.prediction.predict`; omitted when None);
    the uncontrolled and passive rows on the plant of ``evaluation`` when the run met one.

    A recorded run with missing data gets no metrics but :func:`incomplete_row` (a reduction computed from part of
    the run is no result)."""
    rows: dict[str, dict[str, float]] = {}
    bare = offline_open_loop(model, ground_accel, dt, None, evaluation)
    rows["uncontrolled"] = response_metrics(bare["q"], bare["abs_acc"])
    pas = offline_open_loop(model, ground_accel, dt, p, evaluation)
    rows["passive"] = response_metrics(pas["q"], pas["abs_acc"])
    if recorded is not None and (recorded.n or recorded.expected) and not recorded.complete():
        rows["hybrid"] = incomplete_row(recorded)
    elif recorded is not None and recorded.n:
        hyb = response_metrics(recorded.q, recorded.abs_acc, recorded.story_forces)
        hyb["samples"] = recorded.n
        rows["hybrid"] = hyb
    if predicted is not None:
        pred = response_metrics(predicted.q, predicted.abs_acc, predicted.story_forces)
        pred["samples"] = int(predicted.q.shape[0])
        rows["predicted"] = pred
    return rows


def reductions(rows: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """Per row, ``1 - metric / uncontrolled metric`` for the response metrics (positive = better)."""
    base = rows.get("uncontrolled", {})
    out: dict[str, dict[str, float]] = {}
    for name, r in rows.items():
        out[name] = {}
        for m in ("peak_drift", "rms_drift", "peak_abs_acc"):
            b = base.get(m, float("nan"))
            out[name][m] = float(1.0 - r[m] / b) if b and math.isfinite(b) else float("nan")
    return out


def _fmt(v: float) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.4g}"


def format_table(rows: dict[str, dict[str, float]], units: str = "SI") -> str:
    """Plain-text table: one line per row with the five metrics and the drift reduction against uncontrolled."""
    u = {"peak_drift": "m", "rms_drift": "m", "peak_abs_acc": "m/s^2", "peak_force": "N", "rms_force": "N"}
    if units != "SI":
        u = {k: "" for k in u}
    heads = ["case"] + [METRIC_LABELS[m] + (f" [{u[m]}]" if u[m] else "") for m in METRICS] + ["drift vs bare"]
    red = reductions(rows)
    lines = []
    for name in ROWS:
        if name not in rows:
            continue
        r = rows[name]
        vals = [_fmt(r[m]) for m in METRICS]
        d = red[name]["peak_drift"]
        if r.get("incomplete"):
            vals.append(f"incomplete: {r['missing_samples']} of {r['expected_samples']} samples missing")
        else:
            vals.append("-" if name == "uncontrolled" or not math.isfinite(d) else f"{-100 * d:+.1f} %")
        lines.append([name] + vals)
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(heads)]
    fmt_line = lambda cells: "  ".join(c.ljust(w) if i == 0 else c.rjust(w)  # noqa: E731
                                       for i, (c, w) in enumerate(zip(cells, widths)))
    out = [fmt_line(heads), fmt_line(["-" * w for w in widths])]
    out += [fmt_line(line) for line in lines]
    return "\n".join(out)


def to_jsonable(obj: Any) -> Any:
    """Numpy scalars/arrays and non-finite floats made JSON-safe (NaN/inf -> None)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def dumps(obj: Any) -> str:
    return json.dumps(to_jsonable(obj))
