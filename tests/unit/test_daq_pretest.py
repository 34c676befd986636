"""The ROS-free cores of DAQ mode: the pre-test checks (``structure_sim.pretest``), the run's phases
(``structure_sim.daq_session``), the control PC's record and its accounting (``structure_sim.control_record``),
the channel map's units and ranges, the fake DAQ's offsets, and the shipped ``examples/`` -- each against numbers
computed here by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from active_controller.parameters import CONTROLLER_PARAMETERS
from hybrid_common.contract import CONTROL_RECORD_FIELDS, PRETEST_PHASES, PRETEST_STATUS_KEYS
from hybrid_common.model import load_model
from hybrid_testbed.testbed_config import load_config
from structure_sim.control_record import CHUNK_ROWS, ControlRecord, control_realtime
from structure_sim.daq_channels import ChannelMap, ChannelMapError, load_channel_map
from structure_sim.daq_receiver import ReceiverCounters
from structure_sim.daq_session import DaqSession
from structure_sim.fake_daq import sensor_offsets
from structure_sim.parameters import BRIDGE_PARAMETERS
from structure_sim.pretest import (
    MODE_ARMED,
    MODE_CHECK,
    MODE_DISARMING,
    MODE_SHADOW,
    MODE_TARE,
    TareLimits,
    alive_check,
    channel_map_check,
    frame_rate_check,
    gap_check,
    round_trip_check,
    saturation_check,
    tare_check,
)

ROOT = Path(__file__).resolve().parents[2]
MODEL = load_model("lab-5story-si")
LIMITS = TareLimits(0.02, 0.05, 0.5)


def test_frame_rate_is_the_slope_of_the_arrivals_and_gaps_are_missing_samples():
    k = np.arange(1000)
    jitter = np.random.default_rng(1).uniform(0, 2e-4, k.size)
    good = frame_rate_check(k, 10.0 + k / 500.0 + jitter, 500.0)
    assert good.ok and good.value < 1e-4
    slow = frame_rate_check(k, k / 497.0, 500.0)  # 0.6 % slow
    assert not slow.ok and slow.value == pytest.approx(abs(497.0 / 500.0 - 1), rel=1e-9) and "497" in slow.reason
    assert frame_rate_check(k[:5], k[:5] / 500.0, 500.0).value is None
    assert gap_check(np.delete(k, [3, 4, 700])).value == 3 and gap_check(k).ok


def test_frame_rate_ignores_a_burst_of_late_frames_caught_up_but_not_a_wrong_rate():
    """The OS or the network holds 60 frames near the end of a 1 s check phase at 500 Hz for up to 30 ms, then
    they arrive at once: a least-squares line through the arrivals (computed here) reads the DAQ 0.6 % slow, the
    check's median slope does not; a DAQ at 497 Hz with the same burst still fails."""
    k = np.arange(500)
    t = k / 500.0
    late = (k >= 420) & (k < 480)
    t_burst = np.where(late, np.maximum(t, t[479]), t)  # held, then delivered together with frame 479
    lsq_rate = 1.0 / np.polyfit(k, t_burst, 1)[0]
    assert abs(lsq_rate / 500.0 - 1) > 0.005  # what a least-squares line would refuse (the limit: 0.5 %)
    assert frame_rate_check(k, t_burst, 500.0).ok
    slow = frame_rate_check(k, np.where(late, np.maximum(k / 497.0, 479 / 497.0), k / 497.0), 500.0)
    assert not slow.ok and slow.value == pytest.approx(abs(497.0 / 500.0 - 1), rel=1e-6)


def test_alive_saturation_tare_and_round_trip():
    cmap = load_channel_map(str(ROOT / "examples" / "lab_daq.yaml"), MODEL)
    n = 200
    raw = np.random.default_rng(2).normal(0.0, 0.01, (n, cmap.n_sensor))
    raw[:, 2] = 0.25  # floor_3.position stuck
    phys = np.array([cmap.physical(r) for r in raw])
    check = alive_check(phys, cmap.value_names, list(MODEL.sensor_names))
    assert check.value == 1 and "floor_3.position" in check.reason
    raw[7, 8] = 2.0  # the table accelerometer at its +2 g end
    sat = saturation_check(cmap, raw)
    assert sat.value == 1 and "ground.acceleration" in sat.reason
    tare = {"floor_1.position": 0.019, "floor_1.velocity": -0.06, "ground.acceleration": 0.1}
    t = tare_check(tare, LIMITS)
    assert not t.ok and t.value == pytest.approx(0.06 / 0.05) and "floor_1.velocity" in t.reason
    assert "floor_1.position" not in t.reason
    arr = np.arange(100) * 0.002
    sent = arr + np.where(np.arange(100) < 98, 1e-4, 5e-3)  # 2 % of answers 5 ms late: p99 beyond dt/2
    assert not round_trip_check(arr, sent, 0.002).ok
    assert round_trip_check(arr, arr + 1e-4, 0.002).value == pytest.approx(1e-4)


def test_channel_map_units_and_ranges_are_checked_against_the_model(tmp_path):
    text = (ROOT / "examples" / "lab_daq.yaml").read_text()
    cmap = load_channel_map(str(ROOT / "examples" / "lab_daq.yaml"), MODEL)
    assert cmap.units == "SI" and cmap.ranges["floor_2.position"] == (-100.0, 100.0)
    assert ChannelMap.from_dict(cmap.to_dict(), MODEL).to_dict() == cmap.to_dict()
    bad = tmp_path / "normalised.yaml"
    bad.write_text(text.replace("units: SI", "units: normalised"))
    check, got = channel_map_check(str(bad), MODEL)
    assert not check.ok and got is None and "units" in check.reason
    with pytest.raises(ChannelMapError, match="range"):
        ChannelMap.from_dict(yaml.safe_load(text.replace("[-1.0, 1.0]", "[1.0, -1.0]", 1)), MODEL)
    missing = tmp_path / "missing.yaml"
    missing.write_text(text.replace("    - {channel: 7, signal: floor_5.velocity, range: [-1.0, 1.0]}\n", ""))
    check, _ = channel_map_check(str(missing), MODEL)
    assert not check.ok and "floor_5.velocity" in check.reason


def test_fake_daq_offsets_by_signal_or_channel():
    cmap = ChannelMap.default(MODEL)
    off = sensor_offsets(["floor_2.position=0.5", "8=-1.25", "floor_2.position=0.25"], cmap)
    assert off[1] == 0.75 and off[8] == -1.25 and np.count_nonzero(off) == 2
    with pytest.raises(ValueError, match="--offsets"):
        sensor_offsets(["floor_9.position=1"], cmap)


def _session(record: ControlRecord | None = None, **kw) -> DaqSession:
    cmap = ChannelMap.default(MODEL)
    args = {"pretest": True, "check_s": 0.1, "tare_s": 0.1, "run_s": 0.2, "end_gap_s": 0.05, "limits": LIMITS}
    args.update(kw)
    return DaqSession(cmap, 0.002, record=record, **args)


def test_session_phases_tare_and_end_after_the_run_s():
    cmap = ChannelMap.default(MODEL)
    rec = ControlRecord(cmap.n_sensor, cmap.value_names, ["a"] * 5, 500.0)
    s = _session(rec)
    rx = ReceiverCounters()
    assert s.on_frame(0, 0.0, np.zeros(24), np.zeros(24), 0.0, False, rx) is None  # not started
    s.start(0.0, rx)
    s.gate.arm()  # activated before the checks (--arm auto): armed from the first run-phase frame
    rng = np.random.default_rng(3)
    offset = np.linspace(0.0, 0.01, 24)
    modes = []
    for k in range(1000):
        phys = offset + rng.normal(0.0, 1e-5, 24)
        m = s.on_frame(k, k * 0.002, phys, phys, 1.0 + k * 0.002, False, rx)
        if m is None:
            break
        modes.append(m)
        s.on_sent(k, np.zeros(5), 1.0 + k * 0.002 + 1e-4, np.zeros(5))
    assert modes == [MODE_CHECK] * 50 + [MODE_TARE] * 50 + [MODE_ARMED] * 100
    assert s.done and s.end_reason == "duration" and not s.refused
    s.disarm()  # the end's zero frame left after the newest frame (200, unused): the DAQ applies it from 201 on
    assert s.summary()["arming"] == {"mode": "shadow", "armed_at_sample": 100, "disarmed_at_sample": 201}
    assert s.factor == 0.0
    tare_rows = np.array([offset] * 50)  # the tare is the mean over the tare phase (rows 50..99)
    assert np.allclose(list(s.tare_offsets.values()), tare_rows.mean(axis=0), atol=1e-5)
    arrays = rec.arrays()
    assert set(CONTROL_RECORD_FIELDS) <= set(arrays) and arrays["sample"].size == 200
    np.testing.assert_allclose(arrays["values"][150], arrays["raw"][150] - s.tare)  # run rows tared
    assert np.array_equal(arrays["values"][10], arrays["raw"][10])  # check rows not


def test_session_refuses_a_dead_channel_and_a_silent_daq():
    s = _session()
    rx = ReceiverCounters()
    s.start(0.0, rx)
    for k in range(60):
        s.on_frame(k, k * 0.002, np.zeros(24), np.zeros(24), k * 0.002, False, rx)
    assert s.done and s.refused.startswith("pre-test check alive failed")
    s = _session(pretest=False)
    s.gate.arm()
    s.on_frame(0, 0.0, np.zeros(24), np.zeros(24), 5.0, False, rx)
    s.poll(5.01, rx)
    assert not s.done
    s.poll(5.06, rx)
    assert s.done and s.end_reason == "daq_gap" and s.gate.events.armed_at_sample == 0


def test_session_gap_counted_from_quiet_since_in_lock_step():
    """Lock-step (the bridge passes the time its answer to the newest frame went out): a slow answer does not count
    as the DAQ's silence; the gap is measured from the answer on."""
    rx = ReceiverCounters()
    s = _session(pretest=False)  # end_gap_s 0.05
    s.on_frame(0, 0.0, np.zeros(24), np.zeros(24), 5.0, False, rx)  # arrived at 5.0, answered at 5.2
    s.poll(5.24, rx, quiet_since=5.2)
    assert not s.done  # 0.24 s after the frame, 0.04 s after the answer
    s.poll(5.26, rx, quiet_since=5.2)
    assert s.done and s.end_reason == "daq_gap"


def test_session_modes_follow_the_arming_gate_on_the_daq_sample_index():
    """Not armed: shadow rows at zero factor; armed mid-run at DAQ seq 1003 (the DAQ's index, not the frame count);
    a disarm ramp of 4 samples: factors 3/4, 2/4, 1/4, then zero (shadow); the end adds no second disarm sample;
    a refused run is never armed."""
    cmap = ChannelMap.default(MODEL)
    rec = ControlRecord(cmap.n_sensor, cmap.value_names, ["a"] * 5, 500.0)
    s = _session(rec, pretest=False, run_s=0.0, ramp_n=4)
    rx = ReceiverCounters()
    seq0 = 1000  # the DAQ's first sequence number
    modes, factors = [], []
    for j in range(12):
        if j == 3:
            s.gate.arm()
        if j == 6:
            s.gate.disarm()
        modes.append(s.on_frame(seq0 + j, j * 0.002, np.zeros(24), np.zeros(24), j * 0.002, False, rx))
        factors.append(s.factor)
    assert modes == [MODE_SHADOW] * 3 + [MODE_ARMED] * 3 + [MODE_DISARMING] * 3 + [MODE_SHADOW] * 3
    assert factors == [0.0] * 3 + [1.0] * 3 + [0.75, 0.5, 0.25] + [0.0] * 3
    s.disarm()
    assert s.summary()["arming"] == {"mode": "shadow", "armed_at_sample": 1003, "disarmed_at_sample": 1006}
    assert list(rec.arrays()["mode"]) == modes and list(rec.arrays()["sample"]) == list(range(1000, 1012))
    refused = _session()
    refused.start(0.0, rx)
    refused.gate.arm()
    for k in range(60):
        refused.on_frame(k, k * 0.002, np.zeros(24), np.zeros(24), k * 0.002, False, rx)
    refused.disarm()
    assert refused.refused and refused.summary()["arming"]["armed_at_sample"] is None
    assert refused.summary()["arming"]["disarmed_at_sample"] is None and refused.factor == 0.0


def test_control_realtime_counts_host_late_and_daq_late_against_the_schedule():
    dt, n = 0.001, 3000
    k = np.arange(n)
    stamp = k * dt
    delay = np.full(n, 2e-4)
    delay[[100, 2000]] += 3e-3  # two frames 3 ms late from the DAQ / network
    t_arr = 50.0 + stamp + delay
    t_sent = t_arr + 1e-4
    t_sent[[500, 501]] += 2e-3  # two answers left 2 ms after their frame: host-late
    t_sent[[700]] = np.nan  # one never answered
    rec = {"mode": np.full(n, 2, np.int8), "stamp": stamp, "t_arrival": t_arr, "t_sent": t_sent}
    rt = control_realtime(rec, dt, 0)
    assert rt["host_late"] == 2 and rt["daq_late"] == 2 and rt["commands_missing"] == 1
    # on time: left within a period of the scheduled arrival (stamp + 0.2 ms): all but the 4 late and the missing
    assert rt["commands_on_time"] == n - 5 and rt["commands_late"] == 4 and rt["samples"] == n


def test_a_run_ending_armed_at_run_s_is_ramped_out_on_the_frames_that_follow():
    """run_s reached while armed: N = 10 frames more, the j-th answer's factor 1 - j / N (by hand), the N-th the
    first at zero force; the run ends there; disarmed_at_sample is the first ramped frame."""
    cmap = ChannelMap.default(MODEL)
    s = _session(None, ramp_n=10)
    rx = ReceiverCounters()
    s.start(0.0, rx)
    s.gate.arm()
    modes, factors = [], []
    for k in range(1000):
        phys = np.linspace(0.0, 0.01, cmap.n_sensor) + np.random.default_rng(k).normal(0.0, 1e-5, cmap.n_sensor)
        m = s.on_frame(k, k * 0.002, phys, phys, 1.0 + k * 0.002, False, rx)
        if m is None:
            break
        modes.append(m)
        factors.append(s.factor)
        s.on_sent(k, np.zeros(5), 1.0 + k * 0.002 + 1e-4, np.zeros(5))
    assert modes == [MODE_CHECK] * 50 + [MODE_TARE] * 50 + [MODE_ARMED] * 100 + [MODE_DISARMING] * 9 + [MODE_SHADOW]
    assert factors[200:] == [max(0.0, 1.0 - j / 10) for j in range(1, 11)] and factors[100:200] == [1.0] * 100
    assert s.done and s.end_reason == "duration"
    s.disarm()
    assert s.summary()["arming"] == {"mode": "shadow", "armed_at_sample": 100, "disarmed_at_sample": 200}


def _phases(s: DaqSession, offset: np.ndarray, n: int = 1000) -> list[str]:
    """The pre-test status's phase after each frame (its JSON as the bridge publishes it: ``PRETEST_STATUS_KEYS``)."""
    rx = ReceiverCounters()
    s.start(0.0, rx)
    rng = np.random.default_rng(5)
    out = [s.pretest_status()["phase"]]
    for k in range(n):
        phys = offset + rng.normal(0.0, 1e-5, offset.size)
        if s.on_frame(k, k * 0.002, phys, phys, 1.0 + k * 0.002, False, rx) is None:
            break
        s.on_sent(k, np.zeros(5), 1.0 + k * 0.002 + 1e-4, np.zeros(5))
        status = s.pretest_status()
        assert tuple(status) == PRETEST_STATUS_KEYS and status["phase"] in PRETEST_PHASES
        out.append(status["phase"])
    return out


def test_pretest_status_goes_check_tare_passed_and_carries_the_checks_and_the_tare():
    """50 check frames, 50 tare frames (0.1 s each at 500 Hz); the status before the first frame, then after each:
    ``check`` until the 50th frame ends the checks, ``tare`` until the 100th ends the tare, then ``passed`` (what the
    launcher waits for before it arms)."""
    s = _session()
    offset = np.linspace(0.0, 0.01, 24)  # within every tare limit
    phases = _phases(s, offset)
    assert phases[:101] == ["check"] * 50 + ["tare"] * 50 + ["passed"] and set(phases[101:]) == {"passed"}
    status = s.pretest_status()
    assert status["refused"] == "" and status["checks"] and all(c["ok"] for c in status["checks"])
    assert {c["name"] for c in status["checks"]} >= {"frame_rate", "alive", "tare", "round_trip"}
    names = ChannelMap.default(MODEL).value_names
    assert status["tare"][names[3]] == pytest.approx(offset[3], abs=1e-5)


def test_pretest_status_is_refused_when_the_tare_is_beyond_its_limit():
    s = _session()
    offset = np.zeros(24)
    offset[ChannelMap.default(MODEL).value_names.index("floor_2.position")] = 0.05  # > tare_limit_position 0.02
    phases = _phases(s, offset)
    # the status before the first frame, then after each: the 100th frame ends the tare, refused there
    assert phases == ["check"] * 50 + ["tare"] * 50 + ["refused"]
    status = s.pretest_status()
    assert status["refused"].startswith("pre-test check tare failed") and "floor_2.position" in status["refused"]
    assert s.done and s.end_reason == "refused" and s.gate.events.armed_at_sample is None


def test_record_chunks_and_find():
    rec = ControlRecord(2, ["x", "y"], ["a"], 1000.0)
    for k in range(CHUNK_ROWS + 10):
        rec.append(k, k % 7, k * 1e-3, k * 1e-3, np.array([k, -k]), np.array([k, 0]), 2)
    assert rec.find(3) == CHUNK_ROWS + 10 - 1 - ((CHUNK_ROWS + 9 - 3) % 7)
    rec.answer(CHUNK_ROWS + 2, np.array([4.0]), 9.0, np.array([8.0]))
    rec.answer(CHUNK_ROWS + 2, np.array([5.0]), 10.0, np.array([5.0]))  # a second answer is none of its own
    a = rec.arrays()
    assert a["force"][CHUNK_ROWS + 2, 0] == 4.0 and a["answers"][CHUNK_ROWS + 2] == CHUNK_ROWS + 2
    assert a["command"][CHUNK_ROWS + 2, 0] == 8.0 and np.isnan(a["command"][CHUNK_ROWS + 1, 0])
    assert a["raw"][-1, 1] == -(CHUNK_ROWS + 9)


def test_examples_load_as_the_readme_shows_them():
    cfg = load_config(str(ROOT / "examples" / "lab_daq_test.yaml"))
    assert cfg.plant == "daq" and cfg.channel_map == str(ROOT / "examples" / "lab_daq.yaml")
    load_channel_map(cfg.channel_map, load_model(cfg.model))
    assert load_model(str(ROOT / "examples" / "lab_as_built.yaml")).story_stiffness == (1.87e5,) * 5
    host = yaml.safe_load((ROOT / "examples" / "host.yaml").read_text())
    declared = {"/testbed_bridge": {p.name for p in BRIDGE_PARAMETERS},
                "/active_controller": {p.name for p in CONTROLLER_PARAMETERS}}
    assert set(host) == set(declared)
    for node, section in host.items():
        assert set(section["ros__parameters"]) <= declared[node], node


def test_the_checks_import_nothing_on_the_reader_thread(tmp_path) -> None:
    """The end of the check phase runs on the bridge's reader thread: whatever its checks import must already be
    imported when the session is made (an import there took about a second and 279 frames of the tare were lost in
    the socket's buffer).  In a fresh interpreter: a session with the pre-test checks is made, then a whole check
    phase of frames is fed; no module is imported meanwhile."""
    import subprocess
    import sys

    script = f"""
import sys
import numpy as np
from structure_sim.daq_channels import ChannelMap
from structure_sim.daq_receiver import ReceiverCounters
from structure_sim.daq_session import DaqSession
from structure_sim.pretest import TareLimits
from hybrid_common.model import load_model
cmap = ChannelMap.default(load_model({MODEL.name!r}))
s = DaqSession(cmap, 0.002, pretest=True, check_s=0.1, tare_s=0.1, run_s=0.2, end_gap_s=0.05,
               limits=TareLimits(0.02, 0.05, 0.5), record=None)
rx = ReceiverCounters()
s.start(0.0, rx)
before = set(sys.modules)
rng = np.random.default_rng(1)
for k in range(60):
    phys = rng.normal(0.0, 1e-5, 24)
    s.on_frame(k, k * 0.002, phys, phys, 1.0 + k * 0.002, False, rx)
    s.on_sent(k, np.zeros(5), 1.0 + k * 0.002 + 1e-4, np.zeros(5))
assert s.checks, "the check phase did not end"
print(sorted(set(sys.modules) - before))
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "[]", r.stdout[-2000:]
