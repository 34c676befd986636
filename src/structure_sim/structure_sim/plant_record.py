"""The plant's own full-rate record, its real-time accounting and the plant summary file (ROS-free).

* :class:`PlantRecord`: preallocated arrays of ``hybrid_common.contract.PLANT_RECORD_FIELDS``, one row per sample
  where the force is applied, written as ``.npz`` (atomically) at the end of the record or at exit; with an
  evaluation model also the field ``PLANT_EVALUATION_KEY`` (which one ran, JSON; :func:`load_evaluation`).
* :func:`realtime_summary`: ``hybrid_common.contract.REALTIME_KEYS`` from the record's ``command_index`` column
  (counted where the force is applied, so it holds for a real DAQ too).
* :class:`RealtimeCounter`: the same counts kept up to date during the run, from the rows added since its last
  update (the plant's ``structure/realtime_status``, ``hybrid_common.contract.REALTIME_STATUS_KEYS``).
"""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.atomic_files import atomic_open
from hybrid_common.contract import PLANT_EVALUATION_KEY, PLANT_RECORD_FIELDS, RUN_ID_KEY


class PlantRecord:
    """``n_samples`` rows (the record's length), ``n_floors`` floors, ``n_actuators`` story forces; ``evaluation``:
    what :meth:`structure_sim.evaluation_plant.EvaluationPlant.describe` says of the evaluation model that ran
    (``None``: the design model)."""

    def __init__(self, n_samples: int, n_floors: int, n_actuators: int,
                 evaluation: dict[str, Any] | None = None) -> None:
        self.evaluation = evaluation
        self.run_id = ""  # the testbed run (hybrid_common.contract.RUN_ID_KEY), saved when set
        n = int(n_samples)
        self.t = np.zeros(n)
        self.q = np.zeros((n, n_floors))
        self.qdot = np.zeros((n, n_floors))
        self.accel_abs = np.zeros((n, n_floors))
        self.a_g = np.zeros(n)
        self.force = np.zeros((n, n_actuators))
        self.command_index = np.full(n, -1, dtype=np.int64)
        self.rows = 0  # rows filled: 0 .. rows-1

    @property
    def capacity(self) -> int:
        return int(self.t.size)

    def add(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray, accel_abs: np.ndarray, a_g: float,
            force: np.ndarray, command_index: int) -> None:
        """Row ``k`` (ignored beyond the capacity): the sample time (s), the state at ``t_k``, the absolute
        acceleration with ``force`` (story forces, N) applied over ``[t_k, t_k+1)``, ``a_g(t_k)`` and the index
        of the sensor sample whose command produced the force (-1: none)."""
        if not 0 <= k < self.t.size:
            return
        self.t[k] = t
        self.q[k] = q
        self.qdot[k] = qdot
        self.accel_abs[k] = accel_abs
        self.a_g[k] = a_g
        self.force[k] = force
        self.command_index[k] = command_index
        self.rows = max(self.rows, k + 1)

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled rows, by field name (and the evaluation model that ran, a JSON string, if one did; the run id,
        if there is one)."""
        out = {f: getattr(self, f)[:self.rows] for f in PLANT_RECORD_FIELDS}
        if self.evaluation is not None:
            out[PLANT_EVALUATION_KEY] = np.array(json.dumps(self.evaluation, sort_keys=True))
        if self.run_id:
            out[RUN_ID_KEY] = np.array(self.run_id)
        return out

    def save(self, path: str | Path) -> None:
        """Write the ``.npz`` atomically (:func:`hybrid_common.atomic_files.atomic_open`)."""
        with atomic_open(path, "wb") as fh:
            # numpy's stub types **kwds as if a key could be savez's own allow_pickle (bool); the keys here are the
            # PLANT_RECORD_FIELDS, none of which is a savez parameter
            np.savez(fh, **self.arrays())  # type: ignore[arg-type]


def load_evaluation(path: str | Path) -> dict[str, Any] | None:
    """The evaluation model a saved record ran (``PLANT_EVALUATION_KEY``), ``None`` for the design model."""
    with np.load(path, allow_pickle=False) as data:
        return json.loads(str(data[PLANT_EVALUATION_KEY])) if PLANT_EVALUATION_KEY in data else None


def realtime_summary(command_index: np.ndarray, dt: float, wall_s: float, cpu_s: float,
                     safe_hold_episodes: int) -> dict[str, Any]:
    """The ``REALTIME_KEYS`` of a run from the ``command_index`` of each sample (-1: none).

    Sample ``k``'s command is *on time* when ``command_index[k] == k`` (applied before sample ``k+1`` was
    taken), *late* when it is only applied at a later sample, *missing* otherwise.  ``max_command_age_samples``
    is the largest ``k - command_index[k]`` (``None`` when no command was ever applied).  The real-time factor
    is the covered sample time ``samples * dt`` over ``wall_s``; the CPU percentage is ``100 cpu_s / wall_s``.
    """
    c = np.asarray(command_index, dtype=np.int64)
    n = int(c.size)
    k = np.arange(n)
    on_time_mask = c == k
    applied = np.unique(c[c >= 0])
    on_time = int(on_time_mask.sum())
    late = int(np.setdiff1d(applied, k[on_time_mask]).size)
    ages = (k - c)[c >= 0]
    return {
        "samples": n,
        "commands_on_time": on_time,
        "commands_late": late,
        "commands_missing": n - on_time - late,
        "on_time_fraction": on_time / n if n else 0.0,
        "max_command_age_samples": int(ages.max()) if ages.size else None,
        "safe_hold_episodes": int(safe_hold_episodes),
        "plant_real_time_factor": (n * dt / wall_s) if wall_s > 0 else None,
        "plant_cpu_percent": (100.0 * cpu_s / wall_s) if wall_s > 0 else None,
    }


class RealtimeCounter:
    """:func:`realtime_summary`'s command counts of the rows filled so far, updated incrementally: each
    :meth:`update` looks only at the rows added since the previous one (plus a mark per applied sample), so a status
    at 10 Hz costs the same at the end of a long run as at its start.

    Exact because a force applied at row ``k`` answers a sample ``j <= k`` (a command answers a sample already
    taken), so row ``j``'s own ``command_index`` is final when ``j`` is first seen applied."""

    def __init__(self, capacity: int) -> None:
        self._applied = np.zeros(int(capacity), dtype=bool)
        self.rows = 0
        self.on_time = 0
        self.late = 0
        self.max_age: int | None = None
        #: ``k - command_index[k]`` of the last row (samples; ``None``: no force applied there)
        self.last_age: int | None = None

    def update(self, command_index: np.ndarray, rows: int) -> None:
        """Count rows ``self.rows .. rows - 1`` of ``command_index`` (-1: no command applied at that row)."""
        r0, r1 = self.rows, min(int(rows), self._applied.size)
        if r1 <= r0:
            return
        c = np.asarray(command_index[r0:r1], dtype=np.int64)
        k = np.arange(r0, r1)
        self.on_time += int((c == k).sum())
        used = c >= 0
        if used.any():
            applied = np.unique(c[used])
            applied = applied[applied < self._applied.size]
            new = applied[~self._applied[applied]]
            self._applied[new] = True
            full = np.asarray(command_index, dtype=np.int64)
            self.late += int((full[new] != new).sum())
            age = int((k - c)[used].max())
            self.max_age = age if self.max_age is None else max(self.max_age, age)
        self.last_age = int(k[-1] - c[-1]) if c[-1] >= 0 else None
        self.rows = r1

    def as_dict(self) -> dict[str, Any]:
        """``samples``, ``commands_on_time``, ``commands_late``, ``commands_missing``, ``on_time_fraction``,
        ``max_command_age_samples`` (as :func:`realtime_summary` over the rows counted) and ``command_age_samples``
        (the last row's)."""
        n = self.rows
        return {"samples": n, "commands_on_time": self.on_time, "commands_late": self.late,
                "commands_missing": n - self.on_time - self.late, "on_time_fraction": self.on_time / n if n else 0.0,
                "max_command_age_samples": self.max_age, "command_age_samples": self.last_age}


def ignore_stop_signals() -> None:
    """Ignore SIGINT/SIGTERM from now on (the process is already exiting; the interpreter would otherwise restore
    the default action during its teardown and a late signal would kill it with a non-zero code)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, signal.SIG_IGN)
        except (ValueError, OSError):  # not the main thread
            pass
