"""``hybrid_testbed.run_guards.check_recording``: the launcher fails a ``--record`` run whose recorder lost messages
or whose file does not hold what the recorder received.  The MCAP files are written here with the suite's writer;
the recorder's summaries are built by hand, so each check is against a count the test set up itself."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

from hybrid_testbed.mcap_writer import McapRecorder
from hybrid_testbed.run_guards import check_recording

SENSORS, COMMAND = "/structure/sensors", "/actuators/command"


def _mcap(path: Path, counts: dict[str, int]) -> None:
    rec = McapRecorder(path)
    for topic, n in counts.items():
        for k in range(n):
            rec.write(topic, "sensor_msgs/msg/JointState",
                      {"header": {"stamp": {"sec": k, "nanosec": 0}, "frame_id": "ground"}, "name": ["a"],
                       "position": [float(k)], "velocity": [], "effort": []}, log_time_ns=k + 1)
    rec.close()


def _run(tmp: Path, summary: dict | None, counts: dict[str, int]) -> SimpleNamespace:
    record = tmp / "run.mcap"
    _mcap(record, counts)
    if summary is not None:
        (tmp / "hybrid_record.summary.json").write_text(json.dumps(summary))
    return SimpleNamespace(cfg=SimpleNamespace(record=str(record)), failures=[],
                           out_file=lambda child, kind: tmp / f"{child}.{kind}.json")


def _summary(received: dict[str, int], lost: dict[str, int] | None = None, error: str = "") -> dict:
    lost = lost or {}
    return {"lost": sum(lost.values()), "error": error,
            "topics": {t: {"received": n, "lost": lost.get(t, 0)} for t, n in received.items()}}


def test_complete_recording_passes(tmp_path: Path) -> None:
    run = _run(tmp_path, _summary({SENSORS: 30, COMMAND: 29}), {SENSORS: 30, COMMAND: 29})
    check_recording(run)
    assert run.failures == []


def test_lost_messages_fail_the_run_naming_the_topic(tmp_path: Path) -> None:
    run = _run(tmp_path, _summary({SENSORS: 30, COMMAND: 25}, {COMMAND: 4}), {SENSORS: 30, COMMAND: 25})
    check_recording(run)
    (failure,) = run.failures
    assert "is incomplete: 4 messages lost" in failure and "'/actuators/command': 4" in failure


def test_file_short_of_what_the_recorder_received_fails(tmp_path: Path) -> None:
    run = _run(tmp_path, _summary({SENSORS: 30, COMMAND: 29}), {SENSORS: 30, COMMAND: 20})
    check_recording(run)
    (failure,) = run.failures
    assert "does not hold what hybrid_record received" in failure and "'/actuators/command': '20 of 29'" in failure


def test_write_error_or_no_summary_fails(tmp_path: Path) -> None:
    run = _run(tmp_path, _summary({SENSORS: 3}, error="output: cannot write x: disk full"), {SENSORS: 3})
    check_recording(run)
    assert len(run.failures) == 1 and "disk full" in run.failures[0]
    other = tmp_path / "none"
    other.mkdir()
    run = _run(other, None, {SENSORS: 3})
    check_recording(run)
    assert len(run.failures) == 1 and "wrote no summary file" in run.failures[0]
