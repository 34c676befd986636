"""``hybrid-testbed --record FILE.mcap``: the MCAP file written by ``hybrid-record`` holds the run the launcher
recorded, message for message (read with :func:`hybrid_testbed.mcap_reader.read_messages`), and a recorder killed
with SIGKILL mid-run leaves a file with every message up to then, readable by the standard ``mcap`` reader too.

Set-up as test_it_closed_loop: lab-5story-si, El Centro at 0.15 g, 200 Hz lock-step.  The matching test uses the
hybrid design (p != 0: a story-1 damper, which the fake DAQ must take from the design file) and also checks the
recorded response against the offline scipy loop of test_it_closed_loop; it runs for both plants.  The kill test
needs a longer run and runs for one plant (``HYBRID_IT_PLANT``, default sim).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hybrid_testbed.mcap_reader import read_messages
from test_it_closed_loop import offline_closed_loop

EXE = str(Path(sys.executable).with_name("hybrid-testbed"))
RATE = 200.0
PGA_G = 0.15
RESPONSE = "/structure/response"
TOPICS = {"/structure/sensors", "/structure/response", "/structure/ground_acceleration", "/actuators/command",
          "/controller/floor_forces", "/actuators/tendon_tension"}
#: the status topics (recorded since issue 19: a replay shows the modes and the real-time figures) and the design
#: node's latched ones (the run has a design node: it pushes p and K)
STATUS_TOPICS = {"/controller/status", "/structure/realtime_status", "/hybrid_design/design_id",
                 "/hybrid_design/push_status"}
#: the plant's summary's real-time figures that structure/realtime_status carries as well
REALTIME_FIGURES = ("samples", "commands_on_time", "commands_late", "commands_missing", "on_time_fraction",
                    "max_command_age_samples", "safe_hold_episodes")


def _values(msg) -> dict[str, str]:  # noqa: ANN001 - a decoded diagnostic_msgs/DiagnosticArray
    return {kv.key: kv.value for kv in msg.status[0].values}


def _stamp_ns(msg) -> int:  # noqa: ANN001
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _launch(tmp_path: Path, ros_env: dict[str, str], design: Path, duration: float, mcap: Path) -> list[str]:
    return [EXE, "lab-5story-si", "--design", str(design), "--duration", str(duration), "--sample-rate", str(RATE),
            "--pga-g", str(PGA_G), "--out", str(tmp_path / "run"), "--record", str(mcap)]


def _once_per_sample(messages: list) -> list:  # noqa: ANN001
    """``messages`` of one topic with the lock-step start handshake's copies of sample 0 (the very same message
    again, before sample 1; and the controller's answers to them) collapsed to one."""
    n0 = 1
    while n0 < len(messages) and messages[n0].data == messages[0].data:
        n0 += 1
    rest = messages[n0:]
    assert all(m.data != messages[0].data for m in rest)
    return messages[n0 - 1:]


def _response_arrays(messages: list) -> dict[str, np.ndarray]:  # noqa: ANN001
    d = [m.decoded for m in messages]
    return {"t_ns": np.array([_stamp_ns(m) for m in d], dtype=np.int64),
            "q": np.array([list(m.position) for m in d]), "qdot": np.array([list(m.velocity) for m in d]),
            "abs_acc": np.array([list(m.effort) for m in d])}


@pytest.mark.parallel  # may run beside another test (pytest.ini): a lock-step run, recorded message for message
@pytest.mark.timeout(180)
def test_record_mcap_matches_launcher_run(tmp_path, ros_env, lab_hybrid_design, plant, plant_node):
    duration = 2.0
    n = int(duration * RATE) + 1
    mcap = tmp_path / "rec" / "run.mcap"
    proc = subprocess.Popen(_launch(tmp_path, ros_env, lab_hybrid_design, duration, mcap), env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    # the summary table as without --record, and where the file is
    for row in ("uncontrolled", "passive", "hybrid"):
        assert re.search(rf"^{row}\s+\d", stdout, re.M), stdout
    assert f"recording: {mcap}" in stdout, stdout
    assert f"recording written to {mcap}" in stderr, stderr

    rec = np.load(tmp_path / "run" / "hybrid_run.npz")
    assert rec["q"].shape[0] == n
    res = read_messages(mcap)
    assert res.complete and not res.error, res.error  # SIGINT at the end: summary and footer written
    assert {m.topic for m in res.messages} == TOPICS | STATUS_TOPICS
    resp = res.topic(RESPONSE)
    assert len(resp) == n and all(m.type_name == "sensor_msgs/JointState" for m in resp)
    got = _response_arrays(resp)
    # the same samples, in order, with the same stamps and values (float64 through CDR: exact)
    np.testing.assert_array_equal(got["t_ns"], np.round(rec["t"] * 1e9).astype(np.int64))
    assert [m.publish_time_ns for m in resp] == list(got["t_ns"])  # publish time = header.stamp
    # the bridge's topic reports the DAQ's acceleration at the sensor frame (before the answer to sample k acts,
    # docs/daq_protocol.md), the plant's record the one over [t_k, t_k+1): compare it for the sim only
    for key in ("q", "qdot", "abs_acc") if plant == "sim" else ("q", "qdot"):
        np.testing.assert_array_equal(got[key], rec[key], err_msg=key)
    assert list(resp[0].decoded.name) == [f"floor_{i}" for i in range(1, 6)]
    # the other evaluation topics too
    cmds = _once_per_sample(res.topic("/actuators/command"))
    assert len(cmds) == n
    np.testing.assert_array_equal(np.array([list(m.decoded.effort) for m in cmds]), rec["story_forces"])
    ground = res.topic("/structure/ground_acceleration")
    np.testing.assert_array_equal(np.array([m.decoded.accel.linear.x for m in ground]), rec["ground_accel"])
    assert len(_once_per_sample(res.topic("/structure/sensors"))) == n
    _check_status_topics(res, mcap, tmp_path / "run" / "logs", plant, plant_node, n)
    # and the run is the design's closed loop (p reached the plant): offline scipy reference
    ref = offline_closed_loop(lab_hybrid_design, rec["ground_accel"], 1.0 / RATE)
    err = np.max(np.abs(got["q"] - ref["q"]))
    assert err <= 1e-6 * np.max(np.abs(ref["q"])), err


def _standard_reader_last_status(mcap: Path) -> dict[str, str]:
    """The key/values of the last ``/structure/realtime_status`` in ``mcap``, read with the standard readers."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with mcap.open("rb") as f:
        msgs = [m for _s, _c, _m, m in make_reader(f, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages(topics=["/structure/realtime_status"])]
    assert msgs, mcap
    return _values(msgs[-1])


def _check_status_topics(res, mcap: Path, logs: Path, plant: str, plant_node: str, n: int) -> None:  # noqa: ANN001
    """The recorded status topics against their publishers' own accounts (summary files, plant record)."""
    plant_summary = json.loads((logs / f"{plant_node}.summary.json").read_text())
    ctrl_summary = json.loads((logs / "active_controller.summary.json").read_text())
    rt = [_values(m.decoded) for m in res.topic("/structure/realtime_status")]
    # every structure/realtime_status the plant interface published, counts so far that add up
    assert len(rt) == plant_summary["realtime_status_published"] >= 1, (len(rt), plant_summary)
    samples = [int(v["samples"]) for v in rt]
    assert samples == sorted(samples) and samples[-1] == n, samples
    for v in rt:
        assert int(v["commands_on_time"]) + int(v["commands_late"]) + int(v["commands_missing"]) == int(v["samples"])
    # the last one, sent when the plant ended the run by itself (the sim at the end of its record; the bridge once the
    # fake DAQ, done, is silent for daq_end_gap), is the whole record's figures: its summary's.  Read here with the
    # standard mcap reader (mcap + mcap_ros2), not the project's
    last = _standard_reader_last_status(mcap)
    assert last == rt[-1], (last, rt[-1])
    figures = REALTIME_FIGURES + (("host_late", "daq_late") if plant == "bridge" else ())
    for key in figures:
        v = plant_summary["realtime"][key]
        assert last[key] == ("" if v is None else str(v)), (key, last, plant_summary["realtime"])
    assert plant_summary["realtime"]["samples"] == n, plant_summary["realtime"]
    if plant == "bridge":  # it ended the run itself (the DAQ's silence), not the launcher's SIGINT
        assert plant_summary["end_reason"] == "daq_gap", plant_summary["end_reason"]
    if plant == "sim":
        # 10 Hz of sample time: the samples k with k % 20 == 8 at 200 Hz (contract.MONITOR_PHASE), then the final one
        assert samples == [k + 1 for k in range(8, n, 20)] + [n], samples
        # on time: the force over [t_k, t_k+1) is the answer to sample k (the plant's record, counted here)
        cmd_index = np.load(logs / "structure_sim.record.npz")["command_index"]
        assert int(rt[-1]["commands_on_time"]) == int(np.sum(cmd_index == np.arange(len(cmd_index))))
    # every controller/status, of this run and design; armed (arm auto) from the first sample on, but for a safe hold
    status = [_values(m.decoded) for m in res.topic("/controller/status")]
    assert len(status) == ctrl_summary["status_published"] >= 1, (len(status), ctrl_summary["status_published"])
    assert {(v["run_id"], v["design_id"]) for v in status} == {(plant_summary["run_id"], ctrl_summary["design_id"])}
    assert ctrl_summary["armed_at_input"] == 0
    running = {v["mode"] for v in status if int(v["samples"]) > 0}
    held = ctrl_summary["stale_episodes"] + sum(ctrl_summary["faults"].values())  # a safe hold is in its counts too
    assert "armed" in running and running <= ({"armed", "safe_hold"} if held else {"armed"}), \
        ([(v["samples"], v["mode"]) for v in status], held)


@pytest.mark.timeout(180)
def test_recorder_killed_midrun_leaves_readable_prefix(tmp_path, ros_env, lab_active_design):
    duration = 10.0
    n = int(duration * RATE) + 1
    mcap = tmp_path / "rec" / "killed.mcap"
    proc = subprocess.Popen(_launch(tmp_path, ros_env, lab_active_design, duration, mcap), env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        text, end, pid = "", time.monotonic() + 90.0, None
        while time.monotonic() < end and "running " not in text:  # start-up log: pids, then "running N samples"
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                break
            text += line
        m = re.search(r"hybrid-record \(pid (\d+)\)", text)
        assert m and "running " in text, text
        pid = int(m.group(1))

        def flushed() -> int:  # /structure/response messages already in the (unfinished) file
            return len(read_messages(mcap, [RESPONSE], decode=False).messages) if mcap.is_file() else 0

        end, seen = time.monotonic() + 60.0, 0
        while time.monotonic() < end and proc.poll() is None and seen < 300:
            seen = flushed()
            time.sleep(0.1)  # polling the file's progress (the recorder flushes every 0.25 s)
        assert seen >= 300, (seen, text)
        os.kill(pid, signal.SIGKILL)  # no goodbye: no summary, no footer
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    stderr = text + stderr
    # the run went on without the recorder; the launcher reports the lost recording (exit 1)
    assert proc.returncode == 1, stderr
    assert "hybrid_record exited with code -9 during the run" in stderr, stderr
    rec = np.load(tmp_path / "run" / "hybrid_run.npz")
    assert rec["q"].shape[0] == n  # the whole run was recorded by the launcher

    res = read_messages(mcap)
    assert not res.complete  # unterminated file, read linearly up to the last complete record
    resp = res.topic(RESPONSE)
    k = len(resp)
    assert seen <= k < n - 100, (seen, k, n)  # everything flushed before the kill, and the run went on after it
    got = _response_arrays(resp)
    # a gap-free prefix of the run, equal to the launcher's samples
    np.testing.assert_array_equal(got["t_ns"], np.round(rec["t"][:k] * 1e9).astype(np.int64))
    for key in ("q", "qdot", "abs_acc"):
        np.testing.assert_array_equal(got[key], rec[key][:k], err_msg=key)
    # every message before the cut decodes, on every topic
    assert all(m.decoded is not None for m in res.messages)
    # the status topics too (controller/status: 1 Hz of sim time, maybe none before the kill)
    assert TOPICS | {"/structure/realtime_status"} <= {m.topic for m in res.messages} <= TOPICS | STATUS_TOPICS
    # the standard reader alone (seeking make_reader + mcap_ros2's decoder) opens the killed file, with the same
    # gap-free prefix of the run
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with mcap.open("rb") as fh:
        std = [(c.topic, d) for _, c, _, d in make_reader(fh, decoder_factories=[DecoderFactory()])
               .iter_decoded_messages(log_time_order=False)]
    assert len(std) == len(res.messages) and {t for t, _ in std} == {m.topic for m in res.messages}
    std_resp = [d for t, d in std if t == RESPONSE]
    np.testing.assert_array_equal(np.array([list(d.position) for d in std_resp]), rec["q"][:k])
