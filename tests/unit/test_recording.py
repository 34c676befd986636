"""MCAP recording without ROS: schema texts, CDR compatibility with rclpy's serializer, crash safety (SIGKILL),
CSV export.  The ``hybrid-record`` node itself: tests/node/test_record_node.py."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hybrid_testbed.mcap_csv import mcap_to_csv
from hybrid_testbed.mcap_reader import read_messages
from hybrid_testbed.mcap_writer import McapRecorder
from hybrid_testbed.message_definitions import RecordingError, message_definition


def _js(k: int, names=("floor_1.position", "floor_1.velocity")) -> dict:
    return {"header": {"stamp": {"sec": 100 + k // 1000, "nanosec": (k % 1000) * 1_000_000}, "frame_id": "ground"},
            "name": list(names), "position": [float(k), 0.5 * k], "velocity": [], "effort": []}


def test_message_definitions_contain_dependencies() -> None:
    js = message_definition("sensor_msgs/msg/JointState")
    assert "float64[] position" in js and "MSG: std_msgs/Header" in js and "MSG: builtin_interfaces/Time" in js
    acc = message_definition("geometry_msgs/AccelStamped")
    for dep in ("std_msgs/Header", "geometry_msgs/Accel", "geometry_msgs/Vector3", "builtin_interfaces/Time"):
        assert acc.count(f"MSG: {dep}\n") == 1
    with pytest.raises(RecordingError, match="type"):
        message_definition("nonsense")


def test_cdr_bytes_match_rclpy(tmp_path: Path) -> None:
    """What the recorder encodes rclpy decodes, and rclpy's bytes are what we store and decode back."""
    from geometry_msgs.msg import AccelStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    rec = McapRecorder(tmp_path / "x.mcap")
    data = rec.encode("sensor_msgs/msg/JointState", _js(7))
    m = deserialize_message(data, JointState)
    assert list(m.name) == ["floor_1.position", "floor_1.velocity"] and list(m.position) == [7.0, 3.5]
    assert m.header.stamp.nanosec == 7_000_000 and m.header.frame_id == "ground"
    a = AccelStamped()
    a.header.stamp.sec, a.header.stamp.nanosec = 5, 25
    a.accel.linear.x = -1.25
    rec.write_raw("/structure/ground_acceleration", "geometry_msgs/msg/AccelStamped", serialize_message(a), 1)
    rec.write_raw("/structure/sensors", "sensor_msgs/msg/JointState", serialize_message(m), 2)
    rec.close()
    res = read_messages(tmp_path / "x.mcap")
    assert res.complete and [x.topic for x in res.messages] == ["/structure/ground_acceleration", "/structure/sensors"]
    g = res.messages[0]
    assert g.decoded.accel.linear.x == -1.25 and g.publish_time_ns == 5 * 10**9 + 25 and g.log_time_ns == 1
    assert list(res.messages[1].decoded.position) == [7.0, 3.5]
    # the standard indexed reader accepts the finished file too
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with (tmp_path / "x.mcap").open("rb") as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert r.get_summary().statistics.message_count == 2
        assert r.get_header().profile == "ros2"


def test_csv_export(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "r.mcap", flush_every=3) as rec:
        for k in range(10):
            rec.write("/structure/sensors", "sensor_msgs/msg/JointState", _js(k), log_time_ns=10**9 + k)
            rec.write("/structure/ground_acceleration", "geometry_msgs/msg/AccelStamped",
                      {"header": _js(k)["header"], "accel": {"linear": {"x": 0.1 * k, "y": 0.0, "z": 0.0},
                                                             "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}})
    files = mcap_to_csv(tmp_path / "r.mcap", tmp_path / "csv")
    assert set(files) == {"/structure/sensors", "/structure/ground_acceleration"}
    rows = list(csv.DictReader(files["/structure/sensors"].open()))
    assert len(rows) == 10
    assert [float(r["floor_1.position.position"]) for r in rows] == [float(k) for k in range(10)]
    assert float(rows[3]["stamp_s"]) == pytest.approx(100.003)
    g = list(csv.DictReader(files["/structure/ground_acceleration"].open()))
    assert float(g[4]["accel.linear.x"]) == pytest.approx(0.4)


def test_bad_recorder_input(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="flush_every"):
        McapRecorder(tmp_path / "a.mcap", flush_every=0)
    with pytest.raises(RecordingError, match="compression"):
        McapRecorder(tmp_path / "b.mcap", compression="gzip")
    rec = McapRecorder(tmp_path / "c.mcap")
    with pytest.raises(RecordingError, match="topic"):
        rec.write("relative", "sensor_msgs/msg/JointState", _js(0))
    rec.write("/structure/sensors", "sensor_msgs/msg/JointState", _js(0))
    with pytest.raises(RecordingError, match="already recorded"):
        rec.write("/structure/sensors", "geometry_msgs/msg/AccelStamped", {})
    rec.close()


WRITER = textwrap.dedent("""
    import sys, time
    from hybrid_testbed.mcap_writer import McapRecorder
    rec = McapRecorder(sys.argv[1], flush_every=50, flush_interval=0.05)
    last = -1
    k = 0
    while True:
        rec.write("/structure/sensors", "sensor_msgs/msg/JointState",
                  {"header": {"stamp": {"sec": k, "nanosec": 0}, "frame_id": "ground"}, "name": ["a", "b"],
                   "position": [float(k), 2.0 * k], "velocity": [], "effort": []}, log_time_ns=k + 1)
        if rec.flushed_count != last:
            last = rec.flushed_count
            print(last, flush=True)
        k += 1
        if k % 25 == 0:
            time.sleep(0.002)
""")


def _write_then_sigkill(path: Path, at_least: int = 2000) -> int:
    """Run WRITER into ``path``, SIGKILL it once ``at_least`` messages are flushed; returns the flushed count."""
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    flushed = 0
    try:
        end = time.monotonic() + 30
        while flushed < at_least and time.monotonic() < end:
            line = proc.stdout.readline()
            if not line:
                break
            flushed = int(line)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
    assert flushed >= at_least, "writer did not report progress"
    return flushed


@pytest.mark.timeout(60)
def test_sigkill_loses_nothing_already_flushed(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    flushed = _write_then_sigkill(path)
    res = read_messages(path)
    assert not res.complete  # no footer: killed mid-run
    n = len(res.messages)
    assert n >= flushed
    pos = np.array([list(m.decoded.position) for m in res.messages])
    np.testing.assert_array_equal(pos[:, 0], np.arange(n))
    np.testing.assert_array_equal(pos[:, 1], 2.0 * np.arange(n))
    assert [m.log_time_ns for m in res.messages[:3]] == [1, 2, 3]
    files = mcap_to_csv(path, tmp_path / "csv")  # the export works on the recovered part as well
    assert sum(1 for _ in files["/structure/sensors"].open()) == n + 1


@pytest.mark.timeout(60)
def test_sigkilled_file_opens_with_the_standard_readers(tmp_path: Path) -> None:
    """Only the upstream reader: ``mcap.reader.make_reader`` (seeking: finds the footer at the end, falls back to
    a linear read of a file without summary) with ``mcap_ros2``'s decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "crash.mcap"
    flushed = _write_then_sigkill(path)
    with path.open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        raw = list(reader.iter_messages())
    n = len(raw)
    assert n >= flushed
    assert [m.log_time for _, _, m in raw] == list(range(1, n + 1))  # WRITER: log time k + 1, no gap
    with path.open("rb") as fh:
        decoded = list(make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert len(decoded) == n and {c.topic for _, c, _, _ in decoded} == {"/structure/sensors"}
    pos = np.array([list(d.position) for _, _, _, d in decoded])
    np.testing.assert_array_equal(pos, np.column_stack([np.arange(n), 2.0 * np.arange(n)]))
    assert [d.header.stamp.sec for _, _, _, d in decoded] == list(range(n))


def _positions(path: Path) -> list[float]:
    """``position[0]`` of every message, read with the standard reader only."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open("rb") as fh:
        return [m.position[0] for _, _, _, m in
                make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]


@pytest.mark.parametrize("last", ["flush", "close"])
@pytest.mark.parametrize("cut", [(0, False), (1, False), (1, True), (2, False), (3, False)])
def test_killed_inside_a_flush_leaves_a_readable_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      last: str, cut: tuple[int, bool]) -> None:
    """The process dies after the first ``cut[0]`` file writes of a flush (or of the close), ``cut[1]``: with the
    next (the long middle write) half done.  The standard reader still reads every message of the flushes
    before; a flush whose writes all happened (or a close cut before its footer) has its messages in too."""
    import hybrid_testbed.mcap_writer as mcap_writer

    done, half = cut
    path = tmp_path / "cut.mcap"
    rec = McapRecorder(path, flush_every=10**6, compression="none")
    for k in range(30):
        rec.write("/structure/sensors", "sensor_msgs/msg/JointState", _js(k))
    rec.flush()
    for k in range(30, 70):
        rec.write("/structure/sensors", "sensor_msgs/msg/JointState", _js(k))
    real, calls = os.pwrite, []

    def dying_pwrite(fd: int, data: bytes, offset: int) -> int:
        calls.append(len(data))
        if len(calls) <= done:
            return real(fd, data, offset)
        if half:
            assert len(data) > 200  # the middle write (the others are at most 50 bytes)
            real(fd, bytes(data)[: len(data) // 2], offset)
        raise KeyboardInterrupt  # the process ends here

    monkeypatch.setattr(mcap_writer.os, "pwrite", dying_pwrite)
    if done == 3 and not half and last == "flush":  # a flush is 3 writes: all done, nothing cut
        rec.flush()
    else:
        with pytest.raises(KeyboardInterrupt):
            rec.flush() if last == "flush" else rec.close()
    monkeypatch.setattr(mcap_writer.os, "pwrite", real)
    if not rec.closed:
        os.close(rec._fd)
    got = _positions(path)
    first, both = [float(k) for k in range(30)], [float(k) for k in range(70)]
    assert got == (both if done >= 3 else first), (last, cut, len(got))
    assert read_messages(path).complete is False


def _sensor(k: int) -> dict:
    return {"header": {"stamp": {"sec": k, "nanosec": 0}, "frame_id": "ground"}, "name": ["a", "b"],
            "position": [float(k), 2.0 * k], "velocity": [], "effort": []}


def test_output_file_is_taken_exclusively(tmp_path: Path) -> None:
    """A second recorder on a file another one writes is refused (``hybrid-record``: exit 2) and the file is left
    as the first one writes it; once the first closed it, the file can be taken again."""
    path = tmp_path / "one.mcap"
    first = McapRecorder(path, flush_every=10)
    for k in range(25):
        first.write("/structure/sensors", "sensor_msgs/msg/JointState", _sensor(k), log_time_ns=k + 1)
    first.flush()
    size = path.stat().st_size
    with pytest.raises(RecordingError, match=r"one.mcap is being written by another process"):
        McapRecorder(path)
    assert path.stat().st_size == size  # not truncated by the refused one
    first.close()
    res = read_messages(path)
    assert res.complete and [m.decoded.position[0] for m in res.messages] == [float(k) for k in range(25)]
    McapRecorder(path).close()  # free again


FULL_DISK_WRITER = textwrap.dedent("""
    import resource, sys
    from hybrid_testbed.mcap_writer import McapRecorder, RecordingWriteError
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
    rec = McapRecorder(sys.argv[1], flush_every=100, compression="none")
    k = 0
    try:
        while True:
            rec.write("/structure/sensors", "sensor_msgs/msg/JointState",
                      {"header": {"stamp": {"sec": k, "nanosec": 0}, "frame_id": "ground"}, "name": ["a", "b"],
                       "position": [float(k), 2.0 * k], "velocity": [], "effort": []}, log_time_ns=k + 1)
            k += 1
    except RecordingWriteError as exc:
        print(rec.flushed_count, k, exc, flush=True)
    rec.close()
""")


@pytest.mark.timeout(60)
def test_full_disk_ends_with_a_clear_error_and_a_file_readable_to_the_last_flush(tmp_path: Path) -> None:
    """The file size limit (``RLIMIT_FSIZE``: EFBIG, as ENOSPC on a full disk) mid-recording: a
    :class:`RecordingWriteError` naming it and the messages the file holds; the file, cut back to the last flush,
    opens with the standard reader and holds exactly those messages, in order."""
    from mcap.reader import make_reader

    path, limit = tmp_path / "full.mcap", 40_000
    r = subprocess.run([sys.executable, "-c", FULL_DISK_WRITER, str(path), str(limit)], capture_output=True,
                       text=True, timeout=50)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    flushed, written, message = r.stdout.split(" ", 2)
    assert 0 < int(flushed) < int(written)
    assert "file size limit reached" in message and f"the file holds the {flushed} messages flushed" in message
    assert path.stat().st_size <= limit
    with path.open("rb") as fh:
        got = [m.log_time for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert got == list(range(1, int(flushed) + 1))


FULL_DISK_RECORD_WRITER = textwrap.dedent("""
    import resource, sys
    from hybrid_testbed.mcap_writer import McapRecorder
    from hybrid_testbed.record_accounting import RecordCounts
    from hybrid_testbed.record_writer import RecordWriter
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
    rec = McapRecorder(sys.argv[1], flush_every=100, compression="none")
    counts = RecordCounts(["/structure/sensors"])
    w = RecordWriter(rec, counts, 0.25)
    w.start()
    from mcap_ros2.writer import serialize_dynamic
    from hybrid_testbed.message_definitions import message_definition
    enc = serialize_dynamic("sensor_msgs/JointState", message_definition("sensor_msgs/JointState"))
    enc = enc["sensor_msgs/JointState"]
    n = 3000
    for k in range(n):
        data = enc({"header": {"stamp": {"sec": k, "nanosec": 0}, "frame_id": "ground"}, "name": ["a", "b"],
                    "position": [float(k), 2.0 * k], "velocity": [], "effort": []})
        counts.topics["/structure/sensors"].update(k + 1)
        w.put(("/structure/sensors", "sensor_msgs/msg/JointState", data, k + 1, k + 1))
    w.stop()
    rec.close()
    print(n, counts.written, counts.not_written, rec.flushed_count, bool(w.error), flush=True)
""")


@pytest.mark.timeout(60)
def test_writer_thread_counts_what_the_full_file_does_not_hold(tmp_path: Path) -> None:
    """After a write error the writer thread's ``written`` is what the file holds (its last flush) and every other
    message received is counted as not written: nothing disappears from the count."""
    from mcap.reader import make_reader

    path = tmp_path / "full.mcap"
    r = subprocess.run([sys.executable, "-c", FULL_DISK_RECORD_WRITER, str(path), "40000"], capture_output=True,
                       text=True, timeout=50)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    n, written, not_written, flushed, failed = r.stdout.split()
    assert failed == "True" and int(written) == int(flushed) > 0
    assert int(written) + int(not_written) == int(n)
    with path.open("rb") as fh:
        got = [m.log_time for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert got == list(range(1, int(written) + 1))
