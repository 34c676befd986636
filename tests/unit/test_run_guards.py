"""``hybrid_testbed.run_guards.check_recording`` and ``wait_recording``: the launcher fails a ``--record`` run whose
recorder lost messages, whose file does not hold what the recorder received, or (status topics) what their
publishers say they sent.  The MCAP files are written here with the suite's writer; the recorder's and the
publishers' summaries are built by hand, so each check is against a count the test set up itself."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

from hybrid_testbed.mcap_writer import McapRecorder
from hybrid_testbed.run_guards import check_recording, record_wait_topics, status_expected, wait_recording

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


# The status topics (no sample index): the file against what their publishers say they sent

REALTIME, STATUS = "/structure/realtime_status", "/controller/status"


def _status_mcap(path: Path, counts: dict[str, int]) -> None:
    rec = McapRecorder(path)
    for topic, n in counts.items():
        for k in range(n):
            rec.write(topic, "diagnostic_msgs/msg/DiagnosticArray",
                      {"header": {"stamp": {"sec": k, "nanosec": 0}, "frame_id": ""}, "status": []},
                      log_time_ns=k + 1)
    rec.close()


def _status_run(tmp: Path, in_file: dict[str, int], published: dict[str, int | None],
                plant_node: str = "structure_sim") -> SimpleNamespace:
    record = tmp / "run.mcap"
    _status_mcap(record, in_file)
    for node, key, topic in ((plant_node, "realtime_status_published", REALTIME),
                             ("active_controller", "status_published", STATUS)):
        if published.get(topic) is not None:
            (tmp / f"{node}.summary.json").write_text(json.dumps({key: published[topic]}))
    obs = SimpleNamespace(topic=lambda t: "/" + t, response=[])
    return SimpleNamespace(cfg=SimpleNamespace(record=str(record)), failures=[], composed=True, plant_node=plant_node,
                           out_file=lambda child, kind: tmp / f"{child}.{kind}.json", _observer=lambda: obs,
                           children=SimpleNamespace(recorder=SimpleNamespace(poll=lambda: None)))


def test_status_topics_are_expected_as_their_publishers_counted_them(tmp_path: Path) -> None:
    run = _status_run(tmp_path, {REALTIME: 21, STATUS: 3}, {REALTIME: 21, STATUS: 3}, plant_node="testbed_bridge")
    assert status_expected(run) == {REALTIME: 21, STATUS: 3}  # the bridge's summary with a bridge plant
    wait_recording(run, timeout=0.5)
    assert run.failures == []
    other = tmp_path / "no_counts"
    other.mkdir()
    assert status_expected(_status_run(other, {}, {REALTIME: None, STATUS: None})) == {}  # no summary: no count


def test_a_status_message_missing_from_the_file_fails_the_run(tmp_path: Path) -> None:
    run = _status_run(tmp_path, {REALTIME: 20, STATUS: 3}, {REALTIME: 21, STATUS: 3})  # the final status missing
    wait_recording(run, timeout=0.5)
    (failure,) = run.failures
    assert f"'{REALTIME}': '20 of 21'" in failure and STATUS not in failure, failure


def test_the_launcher_waits_for_the_status_topics_and_passive_forces_when_emulated() -> None:
    def topics(passive: str) -> tuple[str, ...]:
        return record_wait_topics(SimpleNamespace(cfg=SimpleNamespace(passive=passive)))

    assert {"controller/status", "structure/realtime_status", "controller/shadow_command"} <= set(topics("installed"))
    assert "controller/passive_forces" not in topics("installed")
    assert set(topics("emulated")) - set(topics("installed")) == {"controller/passive_forces"}
    assert not {"hybrid_design/design_id", "hybrid_design/push_status", "testbed_bridge/pretest"} & set(topics("x"))
