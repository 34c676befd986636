"""The bridge's live real-time figures (:class:`structure_sim.control_record.ControlRealtimeCounter`), checked
against a by-hand count over the whole record: the DAQ's schedule from a brute-force rolling minimum of the delay
(the least ``t_arrival - stamp`` within a second around each frame), on time / late / missing, host-late and
DAQ-late per row as the module docstring defines them, summed over the rows the counter says it counted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from structure_sim.control_record import (
    CHUNK_ROWS,
    ControlRealtimeCounter,
    ControlRecord,
    _rolling_min,
    control_realtime,
)
from structure_sim.pretest import RUN_MODES

RATE = 1000.0
DT = 1.0 / RATE


def _record(n: int, n_check: int, seed: int) -> tuple[ControlRecord, dict[str, np.ndarray]]:
    """``n_check`` check-phase rows, then run rows: a DAQ clock drifting against the PC's, late frames in bursts,
    slow answers, unanswered frames."""
    rng = np.random.default_rng(seed)
    rec = ControlRecord(1, ["x"], ["a"], RATE)
    stamp = np.arange(n) * DT
    delay = 2e-4 + 1e-7 * np.arange(n) + rng.exponential(5e-5, n)
    burst = rng.random(n) < 0.01
    delay[burst] += rng.uniform(1e-3, 5e-3, burst.sum())
    t_arr = 100.0 + stamp + delay
    t_sent = t_arr + rng.exponential(3e-4, n)
    t_sent[rng.random(n) < 0.02] += 2e-3
    t_sent[rng.random(n) < 0.01] = np.nan
    mode = np.where(np.arange(n) < n_check, 0, RUN_MODES[0])
    for k in range(n):
        row = rec.append(k, k, stamp[k], t_arr[k], np.zeros(1), np.zeros(1), int(mode[k]))
        if math.isfinite(t_sent[k]):
            rec.answer(row, np.zeros(1), t_sent[k], np.zeros(1))
    return rec, {"stamp": stamp, "t_arrival": t_arr, "t_sent": t_sent, "mode": mode}


def _by_hand(a: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The run rows' indices and, per run row, whether it counts as each figure (over the whole record)."""
    run = np.flatnonzero(np.isin(a["mode"], RUN_MODES))
    stamp, t_arr, t_sent = (a[k][run] for k in ("stamp", "t_arrival", "t_sent"))
    delay, half = t_arr - stamp, round(RATE)
    offset = np.array([delay[max(0, i - half):i + half + 1].min() for i in range(delay.size)])
    nominal = stamp + offset
    answered = np.isfinite(t_sent)
    on_time = answered & (t_sent - nominal <= DT)
    return run, {"samples": np.ones(run.size, bool), "commands_on_time": on_time,
                 "commands_late": answered & ~on_time, "commands_missing": ~answered,
                 "host_late": answered & (t_sent - t_arr > DT), "daq_late": t_arr - nominal > DT}


def _upto(hand: tuple[np.ndarray, dict[str, np.ndarray]], upto: int) -> dict[str, int]:
    run, flags = hand
    return {k: int((v & (run < upto)).sum()) for k, v in flags.items()}


def test_the_rolling_minimum_is_the_brute_force_one() -> None:
    x = np.random.default_rng(3).normal(size=2500)
    for half in (0, 1, 7, 1000, 5000):
        want = np.array([x[max(0, i - half):i + half + 1].min() for i in range(x.size)])
        np.testing.assert_array_equal(_rolling_min(x, half), want)


@pytest.mark.parametrize("seed", [0, 1])
def test_live_figures_are_the_by_hand_counts_of_the_rows_counted_and_end_as_the_summary(seed: int) -> None:
    n = 2 * CHUNK_ROWS + 1500  # across chunk borders
    rec, a = _record(n, 700, seed)
    counter = ControlRealtimeCounter(DT)
    keys = ("samples", "commands_on_time", "commands_late", "commands_missing", "host_late", "daq_late")
    grown = ControlRecord(1, ["x"], ["a"], RATE)  # the same rows, as they arrive
    steps = 0
    hand = _by_hand(a)
    for k in range(n):
        grown.append(k, k, a["stamp"][k], a["t_arrival"][k], np.zeros(1), np.zeros(1), int(a["mode"][k]))
        if math.isfinite(a["t_sent"][k]):
            grown.answer(grown.rows - 1, np.zeros(1), a["t_sent"][k], np.zeros(1))
        if k % 97 == 0:
            f = counter.update(grown)
            steps += 1
            assert counter.counted <= max(0, grown.rows - round(RATE))  # a second behind the newest frame
            assert {key: f[key] for key in keys} == _upto(hand, counter.counted)
    assert steps > 50 and counter.counted > n - 2 * round(RATE)
    f = counter.update(grown, final=True)
    assert counter.counted == n
    assert {key: f[key] for key in keys} == _upto(hand, n)
    whole = control_realtime(rec.arrays(), DT, 0)
    assert {key: f[key] for key in keys} == {key: whole[key] for key in keys}
    assert f["on_time_fraction"] == whole["on_time_fraction"]
    assert f["max_command_age_samples"] == whole["max_command_age_samples"]


def test_statuses_counted_beside_the_hot_path_are_the_by_hand_counts_at_the_rows_of_their_request() -> None:
    """The bridge's reader thread only asks (:class:`RealtimeStatusPublisher`); the record keeps growing while the
    publisher's thread counts.  Each status carries the by-hand counts of the rows decided when it was asked for,
    in the order asked, and the last (``final``) those of the whole record."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from structure_sim.control_record import FIND_WINDOW
    from structure_sim.realtime_publisher import RealtimeStatusPublisher

    n = CHUNK_ROWS + 2500
    _rec, a = _record(n, 300, 4)
    hand = _by_hand(a)
    got: list[bytes] = []
    publisher = RealtimeStatusPublisher(ControlRealtimeCounter(DT), "/bridge", got.append)
    grown = ControlRecord(1, ["x"], ["a"], RATE)
    asked: list[int] = []  # rows of the record at each request
    for k in range(n):
        grown.append(k, k, a["stamp"][k], a["t_arrival"][k], np.zeros(1), np.zeros(1), int(a["mode"][k]))
        if math.isfinite(a["t_sent"][k]):
            grown.answer(grown.rows - 1, np.zeros(1), a["t_sent"][k], np.zeros(1))
        if k % 100 == 8:
            publisher.request(grown, 0, k, episodes := 0, final=False)
            asked.append(grown.rows)
    publisher.request(grown, 0, n, episodes, final=True)
    assert publisher.flush()
    publisher.close()
    assert publisher.published == len(got) == len(asked) + 1 and publisher.errors == 0
    keys = ("samples", "commands_on_time", "commands_late", "commands_missing", "host_late", "daq_late")
    counted = 0
    for i, data in enumerate(got):
        status = deserialize_message(data, DiagnosticArray).status[0]
        values = {kv.key: kv.value for kv in status.values}
        if i < len(asked):  # the rows decided then: their answer and a second of frames after them
            counted = max(counted, asked[i] - max(round(RATE), FIND_WINDOW))
        else:
            counted = n
        assert {key: int(values[key]) for key in keys} == _upto(hand, counted), i
    whole = control_realtime(grown.arrays(), DT, 0)
    assert {key: int(values[key]) for key in keys} == {key: whole[key] for key in keys}
