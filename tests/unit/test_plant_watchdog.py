"""ROS-free tests of the plant-side command watchdog, the plant record and the real-time accounting, checked
against counts worked out by hand from the command timeline."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hybrid_common.atomic_files import write_json_atomically
from hybrid_common.contract import PLANT_RECORD_FIELDS, REALTIME_KEYS
from hybrid_common.model import load_model
from structure_sim.plant_loop import PlantLoop
from structure_sim.plant_record import PlantRecord, RealtimeCounter, realtime_summary
from structure_sim.watchdog import CommandWatchdog

MODEL = load_model("lab-5story-si")
NAMES = [a.name for a in MODEL.actuators]
DT = 0.01


def test_watchdog_defaults_and_bounds():
    assert CommandWatchdog(0.002).timeout_samples == 50  # max(3 periods, 100 ms) at 500 Hz
    assert CommandWatchdog(0.05).timeout_samples == 3  # 3 periods at 20 Hz
    assert CommandWatchdog(0.01, 0.03).timeout_samples == 3
    with pytest.raises(ValueError, match="command_timeout"):
        CommandWatchdog(0.01, 0.005)  # below one sample period
    with pytest.raises(ValueError, match="ramp_time"):
        CommandWatchdog(0.01, 0.03, -1.0)


def test_watchdog_ramp_and_episodes():
    wd = CommandWatchdog(DT, 0.03, ramp_time=0.03)  # 3 samples fresh, then 2/3, 1/3, 0
    ages = [0, 1, 2, 3, 4, 5, 6, 7, 0, None, 9]
    got = [wd.factor(a) for a in ages]
    np.testing.assert_allclose(got, [1, 1, 1, 1, 2 / 3, 1 / 3, 0, 0, 1, 1, 2 / 3])
    c = wd.counters
    assert (c.episodes, c.samples_ramp, c.samples_zero_force) == (2, 3, 2)


def _run(loop: PlantLoop, answer: set[int], lag: dict[int, int] | None = None) -> None:
    """Sample k is answered (a command with index k) iff k in ``answer``; ``lag[k] = d`` delivers it d samples
    late (before the advance of sample k + d)."""
    lag = lag or {}
    pending: dict[int, list[int]] = {}
    for k in answer:
        pending.setdefault(k + lag.get(k, 0), []).append(k)
    while not loop.done:
        k = loop.k
        for j in sorted(pending.get(k, [])):
            loop.set_command(NAMES, [100.0] * 5, command_index=j)
        loop.advance()


def test_silent_controller_zero_force_within_the_timeout_exact_counts():
    n = 60
    loop = PlantLoop(MODEL, DT, np.zeros(n), command_timeout=0.03)
    answered = set(range(10)) | set(range(30, 40))  # silent over samples 10..29 and from 40 on
    _run(loop, answered)
    rec = loop.record.arrays()
    held = np.abs(rec["force"]).max(axis=1) > 0
    # the command of sample 9 is held over 10, 11, 12 (age <= 3), zero from 13 to 29; again 40..42, zero 43..59
    expect = np.zeros(n, bool)
    expect[:13] = True
    expect[30:43] = True
    np.testing.assert_array_equal(held, expect)
    assert loop.watchdog.counters.episodes == 2
    assert loop.watchdog.counters.samples_zero_force == (30 - 13) + (60 - 43)
    np.testing.assert_array_equal(rec["command_index"][10:13], [9, 9, 9])
    assert np.all(rec["command_index"][13:30] == -1)
    np.testing.assert_allclose(rec["force"][5], 100.0)
    rt = realtime_summary(rec["command_index"], DT, wall_s=0.6, cpu_s=0.06, safe_hold_episodes=2)
    assert set(rt) == set(REALTIME_KEYS)
    assert (rt["commands_on_time"], rt["commands_late"], rt["commands_missing"]) == (20, 0, 40)
    assert rt["max_command_age_samples"] == 3 and rt["safe_hold_episodes"] == 2
    assert rt["plant_real_time_factor"] == pytest.approx(1.0) and rt["plant_cpu_percent"] == pytest.approx(10.0)


def test_late_and_stale_commands_counted():
    n = 100
    loop = PlantLoop(MODEL, DT, np.zeros(n), command_timeout=0.03)
    answered = set(range(n)) - {5}
    lag = {7: 1, 8: 1, 12: 70}  # 7 and 8 one sample late; 12 answers a sample 70 > 64 samples old: stale
    _run(loop, answered, lag)
    c = loop.record.command_index
    assert c[7] == 6 and c[8] == 7 and c[9] == 9 and c[5] == 4 and c[12] == 11 and c[82] == 82
    assert loop.counters.stale == 1 and loop.watchdog.counters.episodes == 0
    rt = realtime_summary(c, DT, 1.0, 0.0, 0)
    # on time: all but 5 (never answered), 7, 8 (late), 12 (stale); late: 7 (applied at 8);
    # 8 arrives with 9's command before the advance of 9, and 9 replaces it: never applied -> missing
    assert (rt["commands_on_time"], rt["commands_late"], rt["commands_missing"]) == (96, 1, 3)
    assert rt["max_command_age_samples"] == 1


def test_realtime_counter_counts_as_the_summary_chunk_by_chunk():
    """The live count (structure/realtime_status), updated every few rows, equals the hand count of the late and
    stale run above at the end, and at every update the summary of the rows so far."""
    n = 100
    loop = PlantLoop(MODEL, DT, np.zeros(n), command_timeout=0.03)
    _run(loop, set(range(n)) - {5}, {7: 1, 8: 1, 12: 70})
    c = loop.record.command_index
    counter = RealtimeCounter(n)
    for rows in (3, 8, 9, 13, 50, 50, 99, 100):
        counter.update(c, rows)
        d = counter.as_dict()
        prefix = realtime_summary(c[:rows], DT, 1.0, 0.0, 0)
        assert {k: d[k] for k in prefix if k in d} == {k: prefix[k] for k in d if k in prefix}, rows
        assert d["command_age_samples"] == rows - 1 - c[rows - 1]
    assert (d["commands_on_time"], d["commands_late"], d["commands_missing"]) == (96, 1, 3)  # the hand count
    assert d["samples"] == 100 and d["max_command_age_samples"] == 1 and d["command_age_samples"] == 0
    # random histories a plant can produce (the force at row k answers a sample j <= k, or none), random chunks
    rng = np.random.default_rng(7)
    for _ in range(20):
        m = int(rng.integers(1, 400))
        idx = np.full(m, -1, dtype=np.int64)
        held = -1
        for k in range(m):
            u = rng.random()
            held = k if u < 0.7 else max(held, k - int(rng.integers(1, 6))) if u < 0.85 else held if u < 0.95 else -1
            idx[k] = held
        counter = RealtimeCounter(m)
        rows = 0
        while rows < m:
            rows = min(m, rows + int(rng.integers(1, 60)))
            counter.update(idx, rows)
        d, ref = counter.as_dict(), realtime_summary(idx, DT, 1.0, 0.0, 0)
        for k in ("samples", "commands_on_time", "commands_late", "commands_missing", "on_time_fraction",
                  "max_command_age_samples"):
            assert d[k] == ref[k], (k, d[k], ref[k], idx.tolist())


def test_steadily_late_commands_are_applied_and_counted_late():
    """A controller 5 samples behind (more than the 3-sample timeout) is late, not silent: no episode."""
    n = 40
    loop = PlantLoop(MODEL, DT, np.zeros(n), command_timeout=0.03)
    _run(loop, set(range(n)), {k: 5 for k in range(n)})
    c = loop.record.command_index
    np.testing.assert_array_equal(c, np.r_[[-1] * 5, np.arange(n - 5)])
    assert loop.watchdog.counters.episodes == 0
    rt = realtime_summary(c, DT, 1.0, 0.0, 0)
    assert (rt["commands_on_time"], rt["commands_late"], rt["commands_missing"]) == (0, n - 5, 5)
    assert rt["max_command_age_samples"] == 5


def test_lockstep_like_run_untouched_by_the_watchdog():
    """Every sample answered before its advance: the watchdog never acts, forces are exactly the commands."""
    n = 50
    loop = PlantLoop(MODEL, DT, np.sin(np.arange(n) * 0.3), command_timeout=0.01)
    _run(loop, set(range(n)))
    rec = loop.record.arrays()
    np.testing.assert_array_equal(rec["command_index"], np.arange(n))
    np.testing.assert_allclose(rec["force"], 100.0)
    assert loop.watchdog.counters.episodes == 0


def test_record_save_and_summary_file(tmp_path):
    rec = PlantRecord(4, 2, 1)
    for k in range(3):
        rec.add(k, k * 0.1, np.array([k, -k]), np.zeros(2), np.ones(2), 0.5, np.array([float(k)]), k - 1)
    rec.save(tmp_path / "r.npz")
    data = np.load(tmp_path / "r.npz")
    assert set(data.files) == set(PLANT_RECORD_FIELDS)
    np.testing.assert_array_equal(data["command_index"], [-1, 0, 1])
    np.testing.assert_allclose(data["q"][:, 1], [0, -1, -2])
    write_json_atomically(tmp_path / "s.json", {"a": 1}, sort_keys=True)
    assert json.loads((tmp_path / "s.json").read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz", "s.json"]  # no temp files left
