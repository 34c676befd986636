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
from scipy.ndimage import minimum_filter1d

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

    def rows_of(self, lo: int, hi: int, fields: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Rows ``lo .. hi - 1`` (clipped to the filled ones) of ``fields``, copied out of the chunks."""
        lo, hi = max(0, int(lo)), min(self.rows, int(hi))
        out = {}
        for f in fields:
            parts = [c[f][max(0, lo - i * CHUNK_ROWS):max(0, hi - i * CHUNK_ROWS)]
                     for i, c in enumerate(self._chunks[lo // CHUNK_ROWS:(hi - 1) // CHUNK_ROWS + 1 if hi > lo else 0],
                                           start=lo // CHUNK_ROWS)]
            out[f] = np.concatenate(parts) if parts else self._new_chunk()[f][:0]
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
    """Minimum of ``x`` over ``[k - half, k + half]`` (clipped to the ends), in O(len(x))."""
    if x.size == 0:
        return x
    half = max(0, min(int(half), x.size))
    return minimum_filter1d(np.asarray(x, float), 2 * half + 1, mode="constant", cval=np.inf)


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


class ControlRealtimeCounter:
    """:func:`control_realtime`'s counts, kept up as the record grows (the bridge's ``structure/realtime_status``).

    A row is counted once, when what decides it is there: its answer (a command answers one of the last
    :data:`FIND_WINDOW` frames) and the frames of the second after it (the nominal schedule's rolling minimum), so
    the figures lag the newest frame by about a second; :meth:`update` with ``final`` counts the rest.  Each update
    looks at the new rows and a second of rows on either side (the cost does not grow with the run), and over a
    contiguous run phase the totals are exactly those of :func:`control_realtime` over the same rows."""

    def __init__(self, dt: float) -> None:
        self.dt = float(dt)
        self.half = round(1.0 / dt) if dt > 0 else 0
        self.counted = 0  # rows [0, counted) are counted
        self.figures: dict[str, Any] = {"samples": 0, "commands_on_time": 0, "commands_late": 0,
                                        "commands_missing": 0, "on_time_fraction": 0.0,
                                        "max_command_age_samples": None, "command_age_samples": None,
                                        "host_late": 0, "daq_late": 0}

    def update(self, record: ControlRecord, final: bool = False, rows: int | None = None) -> dict[str, Any]:
        """Count the rows now decided (``final``: all of them); the figures so far (``REALTIME_KEYS`` names, plus
        ``command_age_samples`` of the last counted run row, ``host_late`` and ``daq_late``).  ``rows``: count as
        if the record had only its first ``rows`` rows (default: all), as it had when the status was asked for
        (:mod:`.realtime_publisher`: the rows added since change nothing then)."""
        rows = record.rows if rows is None else min(int(rows), record.rows)
        r0, r1 = self.counted, rows if final else rows - max(self.half, FIND_WINDOW)
        if r1 <= r0:
            return self.figures
        lo, hi = max(0, r0 - self.half), min(rows, r1 + self.half)
        a = record.rows_of(lo, hi, ("mode", "stamp", "t_arrival", "t_sent"))
        run = np.isin(a["mode"], RUN_MODES)
        index = np.arange(lo, hi)[run]
        stamp, t_arr, t_sent = a["stamp"][run], a["t_arrival"][run], a["t_sent"][run]
        nominal, late_by = schedule_lateness(stamp, t_arr, self.dt)
        new = (index >= r0) & (index < r1)
        answered = np.isfinite(t_sent) & new
        on_time = answered & (t_sent - nominal <= self.dt)
        f = self.figures
        f["samples"] += int(new.sum())
        f["commands_on_time"] += int(on_time.sum())
        f["commands_late"] += int((answered & ~on_time).sum())
        f["commands_missing"] += int((new & ~np.isfinite(t_sent)).sum())
        f["on_time_fraction"] = f["commands_on_time"] / f["samples"] if f["samples"] else 0.0
        if answered.any():
            ages = np.floor((t_sent[answered] - nominal[answered]) / self.dt)
            age = int(max(0.0, ages.max()))
            f["max_command_age_samples"] = age if f["max_command_age_samples"] is None else max(
                f["max_command_age_samples"], age)
        if new.any():
            last = int(np.flatnonzero(new)[-1])
            f["command_age_samples"] = (int(max(0.0, math.floor((t_sent[last] - nominal[last]) / self.dt)))
                                        if math.isfinite(t_sent[last]) else None)
        f["host_late"] += int((answered & (t_sent - t_arr > self.dt)).sum())
        f["daq_late"] += int((new & (late_by > self.dt)).sum())
        self.counted = r1
        return f
