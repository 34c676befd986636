"""The control PC's own record of a bridge run and its real-time accounting (ROS-free).

* :class:`ControlRecord`: one row per sensor frame the bridge used (``hybrid_common.contract.CONTROL_RECORD_FIELDS``):
  what arrived (the DAQ's sample index, sequence number and stamp, the arrival time, the raw and the tared
  values) and what went back (the story forces sent, when, the sample answered) and the bridge's mode.  Rows are
  kept in preallocated chunks (no reallocation of the whole record mid-run) and written as ``.npz`` atomically
  (:func:`hybrid_common.atomic_files.atomic_open`).
* :func:`control_realtime`: ``REALTIME_KEYS`` and ``CONTROL_REALTIME_KEYS`` of the run-phase rows.  The DAQ's
  nominal schedule on the PC's clock is ``stamp + offset`` with the offset the least delay seen within one second
  around each frame (a rolling minimum of ``t_arrival - stamp``: the two clocks may drift slowly).  A frame is
  *DAQ-late* when it arrived more than a period after that schedule, *host-late* when its answer left more than a
  period after it arrived (``t_arrival`` is the kernel's stamp: the wait for the reader thread is the host's);
  its command is *on time* when it left within a period of the frame's nominal arrival (before the DAQ's next
  sample reaches the PC), *late* when it left later, *missing* when none left.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.atomic_files import atomic_open
from hybrid_common.contract import CONTROL_MODES, CONTROL_RECORD_FIELDS

from .pretest import RUN_MODES

#: Rows per preallocated chunk of :class:`ControlRecord`.
CHUNK_ROWS = 4096
#: How far back (rows) :meth:`ControlRecord.find` looks for the frame a command answers.
FIND_WINDOW = 256


class ControlRecord:
    """The rows of :data:`hybrid_common.contract.CONTROL_RECORD_FIELDS` (see the module docstring)."""

    def __init__(self, n_raw: int, value_names: list[str], actuator_names: list[str], sample_rate: float) -> None:
        self.n_raw, self.value_names, self.actuator_names = int(n_raw), list(value_names), list(actuator_names)
        self.sample_rate = float(sample_rate)
        self.rows = 0
        self._chunks: list[dict[str, np.ndarray]] = []

    def _new_chunk(self) -> dict[str, np.ndarray]:
        n, nv, na = CHUNK_ROWS, len(self.value_names), len(self.actuator_names)
        return {"sample": np.zeros(n, np.int64), "seq": np.zeros(n, np.int64), "stamp": np.zeros(n),
                "t_arrival": np.zeros(n), "raw": np.zeros((n, self.n_raw)), "values": np.zeros((n, nv)),
                "force": np.full((n, na), np.nan), "t_sent": np.full(n, np.nan),
                "answers": np.full(n, -1, np.int64), "mode": np.zeros(n, np.int8), "command": np.full((n, na), np.nan)}

    def append(self, sample: int, seq: int, stamp: float, t_arrival: float, raw: np.ndarray, values: np.ndarray,
               mode: int) -> int:
        """A new row for one sensor frame; returns its index."""
        i, j = divmod(self.rows, CHUNK_ROWS)
        if i == len(self._chunks):
            self._chunks.append(self._new_chunk())
        c = self._chunks[i]
        c["sample"][j], c["seq"][j], c["stamp"][j], c["t_arrival"][j] = sample, seq, stamp, t_arrival
        c["raw"][j], c["values"][j], c["mode"][j] = raw, values, mode
        self.rows += 1
        return self.rows - 1

    def find(self, seq: int) -> int:
        """The row of the newest frame with sequence number ``seq`` among the last :data:`FIND_WINDOW` (-1: none)."""
        for row in range(self.rows - 1, max(-1, self.rows - 1 - FIND_WINDOW), -1):
            i, j = divmod(row, CHUNK_ROWS)
            if self._chunks[i]["seq"][j] == seq:
                return row
        return -1

    def answer(self, row: int, force: np.ndarray, t_sent: float, command: np.ndarray) -> None:
        """The command sent answering row ``row`` (the first one only: a later one is no answer of its own):
        ``force`` sent, made of the controller's ``command`` (before the arming gate)."""
        if not 0 <= row < self.rows:
            return
        i, j = divmod(row, CHUNK_ROWS)
        c = self._chunks[i]
        if math.isnan(c["t_sent"][j]):
            c["force"][j], c["t_sent"][j], c["answers"][j], c["command"][j] = force, t_sent, c["sample"][j], command

    def mode_of(self, row: int) -> int:
        i, j = divmod(row, CHUNK_ROWS)
        return int(self._chunks[i]["mode"][j])

    def set_mode(self, row: int, mode: int) -> None:
        i, j = divmod(row, CHUNK_ROWS)
        self._chunks[i]["mode"][j] = mode

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled rows, by field name."""
        out = {}
        for f in CONTROL_RECORD_FIELDS:
            parts = [c[f] for c in self._chunks]
            out[f] = np.concatenate(parts)[:self.rows] if parts else self._new_chunk()[f][:0]
        return out

    def save(self, path: str | Path, tare: dict[str, float]) -> None:
        """Write the ``.npz`` atomically (:func:`hybrid_common.atomic_files.atomic_open`), with the names, the tare
        (``tare_names``, ``tare``), the sample rate and the mode names."""
        arrays = {**self.arrays(), "value_names": np.array(self.value_names, dtype=str),
                  "actuator_names": np.array(self.actuator_names, dtype=str),
                  "tare_names": np.array(list(tare), dtype=str), "tare": np.array(list(tare.values()), dtype=float),
                  "sample_rate": np.array(self.sample_rate), "mode_names": np.array(CONTROL_MODES, dtype=str)}
        with atomic_open(path, "wb") as fh:
            # numpy's stub types **kwds as if a key could be savez's own allow_pickle (bool): none here is
            np.savez(fh, **arrays)  # type: ignore[arg-type]


def _rolling_min(x: np.ndarray, half: int) -> np.ndarray:
    """Minimum of ``x`` over ``[k - half, k + half]`` (clipped to the ends)."""
    if x.size == 0:
        return x
    half = max(0, min(int(half), x.size))
    padded = np.concatenate([np.full(half, np.inf), x, np.full(half, np.inf)])
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).min(axis=1)


def schedule_lateness(stamp: np.ndarray, t_arrival: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(nominal arrival on the PC clock, lateness = arrival - nominal) per frame, s (module docstring)."""
    delay = np.asarray(t_arrival, float) - np.asarray(stamp, float)
    nominal = np.asarray(stamp, float) + _rolling_min(delay, round(1.0 / dt) if dt > 0 else 0)
    return nominal, np.asarray(t_arrival, float) - nominal


def control_realtime(rec: dict[str, np.ndarray], dt: float, safe_hold_episodes: int) -> dict[str, Any]:
    """``REALTIME_KEYS`` + ``CONTROL_REALTIME_KEYS`` of the run-phase rows (``mode`` in ``RUN_MODES``) of a control
    record's arrays (see the module docstring); ``plant_cpu_percent`` is None (the DAQ is not this PC's)."""
    mode = np.asarray(rec["mode"])
    run = np.isin(mode, RUN_MODES)
    stamp, t_arr, t_sent = (np.asarray(rec[k], float)[run] for k in ("stamp", "t_arrival", "t_sent"))
    n = int(stamp.size)
    nominal, late_by = schedule_lateness(stamp, t_arr, dt)
    answered = np.isfinite(t_sent)
    on_time = answered & (t_sent - nominal <= dt)
    ages = np.floor((t_sent[answered] - nominal[answered]) / dt) if n else np.zeros(0)
    wall = float(t_arr[-1] - t_arr[0] + dt) if n else 0.0
    return {"samples": n, "commands_on_time": int(on_time.sum()),
            "commands_late": int((answered & ~on_time).sum()), "commands_missing": int((~answered).sum()),
            "on_time_fraction": float(on_time.sum() / n) if n else 0.0,
            "max_command_age_samples": int(max(0.0, ages.max())) if ages.size else None,
            "safe_hold_episodes": int(safe_hold_episodes),
            "plant_real_time_factor": n * dt / wall if wall > 0 else None, "plant_cpu_percent": None,
            "host_late": int((answered & (t_sent - t_arr > dt)).sum()), "daq_late": int((late_by > dt).sum())}
