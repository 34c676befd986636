"""MCAP recording of the contract topics (ROS-free: ``mcap`` + ``mcap_ros2``), crash-safe, and MCAP -> CSV.

* :class:`McapRecorder` writes ROS 2 CDR messages (profile ``ros2``, schema encoding ``ros2msg``, message
  encoding ``cdr``) readable by Foxglove and PlotJuggler.  Messages are either raw CDR bytes (what an rclpy
  ``raw=True`` subscription delivers) or plain objects/dicts encoded with ``mcap_ros2``'s CDR encoder.
* Crash safety: the writer finishes the current chunk and writes it to the file every ``flush_every`` messages
  or ``flush_interval`` seconds (whichever first; :meth:`McapRecorder.flush` on demand), with ``fsync`` if
  asked.  After every flush the file ends with a *summary-less tail* (``DataEnd``, a ``Footer`` with
  ``summary_start = 0``, the magic): a valid MCAP without summary section, which the standard readers
  (``mcap.reader.make_reader(...).iter_messages()``, ``mcap_ros2.reader.read_ros2_messages``) read linearly.
  The next flush replaces that tail in an order that keeps the file valid at every instant (see
  :meth:`McapRecorder._commit`), so a process killed with SIGKILL, even in the middle of a flush, leaves a file
  the standard readers open, holding every message flushed before.  :func:`read_messages` reads such a file
  too and reports ``complete = False`` (no summary: the recording was not finished); :meth:`McapRecorder.close`
  writes the summary (index, statistics) and the real footer.
* Message definitions (the ``ros2msg`` schema text: the type's ``.msg`` followed by each dependency after a
  ``====`` line and ``MSG: pkg/Type``) are built from the installed ``share/<pkg>/msg/*.msg`` files (venv,
  ``AMENT_PREFIX_PATH``, ``/opt/ros/*``), with built-in copies of the few types the contract uses as fallback.
* :func:`mcap_to_csv` writes one CSV per topic (``log_time_s``, ``stamp_s`` and the message fields; JointState
  columns named ``<name>.position|velocity|effort``).
"""

from __future__ import annotations

import csv
import os
import re
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from hybrid_common import contract

#: The contract topics recorded by default (relative names: ``hybrid-record`` records them in its namespace).
DEFAULT_RECORD_TOPICS: tuple[str, ...] = (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION,
                                          contract.COMMAND, contract.FLOOR_FORCES, contract.TENDON_TENSION)

#: The five evaluation topics in the default namespace (absolute name -> ROS 2 type), as
#: :func:`write_simulation` writes them.
CONTRACT_TOPICS: dict[str, str] = {
    contract.resolve("", t): contract.TOPIC_TYPES[t]
    for t in (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION, contract.COMMAND,
              contract.FLOOR_FORCES)
}

#: ROS types whose first field is a ``std_msgs/Header`` (their ``header.stamp`` is the publish time).
STAMPED_TYPES = frozenset({"sensor_msgs/JointState", "geometry_msgs/AccelStamped", "diagnostic_msgs/DiagnosticArray"})

_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
               "int64", "uint64", "string", "wstring"}

_BUILTIN_MSGS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/JointState": "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                              "float64[] effort\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Accel": "Vector3  linear\nVector3  angular\n",
    "geometry_msgs/AccelStamped": "std_msgs/Header header\nAccel accel\n",
}


class RecordingError(ValueError):
    """Invalid recording input (unknown type, bad path, ...); the message names the field."""


def _short(type_name: str) -> str:
    """``sensor_msgs/msg/JointState`` -> ``sensor_msgs/JointState``."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    if len(parts) == 2:
        return type_name.strip()
    raise RecordingError(f"type: expected 'pkg/msg/Type' or 'pkg/Type', got {type_name!r}")


def has_header(type_name: str) -> bool:
    """Whether messages of ``type_name`` start with a ``std_msgs/Header`` (:data:`STAMPED_TYPES`)."""
    return _short(type_name) in STAMPED_TYPES


def _share_dirs() -> list[Path]:
    dirs = [Path(sys.prefix) / "share"]
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            dirs.append(Path(p) / "share")
    dirs += sorted(Path("/opt/ros").glob("*/share")) if Path("/opt/ros").is_dir() else []
    return dirs


def _msg_text(short: str) -> str:
    pkg, name = short.split("/")
    for d in _share_dirs():
        f = d / pkg / "msg" / f"{name}.msg"
        if f.is_file():
            return f.read_text()
    if short in _BUILTIN_MSGS:
        return _BUILTIN_MSGS[short]
    searched = [str(d) for d in _share_dirs()]
    raise RecordingError(f"type: no message definition found for {short!r} (searched {searched})")


def _field_types(text: str, pkg: str) -> list[str]:
    out = []
    for line in text.splitlines():
        s = line.split("#", 1)[0].strip()
        if not s:
            continue  # comments (constants have primitive types and are skipped below)
        t = re.sub(r"\[.*?\]$", "", s.split()[0])
        t = re.sub(r"<=\d+$", "", t)
        if t in _PRIMITIVES or t.startswith(("string<", "wstring<")):
            continue
        if t == "Header":
            out.append("std_msgs/Header")
        elif "/" in t:
            out.append(_short(t))
        else:
            out.append(f"{pkg}/{t}")
    return out


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of ``type_name`` with all its dependencies (depth-first, each once)."""
    root = _short(type_name)
    text = _msg_text(root)
    seen = {root}
    parts = [text.rstrip("\n")]
    stack = list(reversed(_field_types(text, root.split("/")[0])))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dtext = _msg_text(dep)
        parts.append("=" * 80 + f"\nMSG: {dep}\n" + dtext.rstrip("\n"))
        stack.extend(reversed(_field_types(dtext, dep.split("/")[0])))
    return "\n".join(parts) + "\n"


def header_stamp_ns(cdr: bytes) -> int | None:
    """``header.stamp`` (ns) of a CDR message whose first field is a ``std_msgs/Header`` (little-endian CDR)."""
    if len(cdr) < 12:
        return None
    little = cdr[1] in (0x01, 0x03)
    sec = int.from_bytes(cdr[4:8], "little" if little else "big", signed=True)
    nsec = int.from_bytes(cdr[8:12], "little" if little else "big")
    return sec * 1_000_000_000 + nsec


class _Spool:
    """Output stream of the ``mcap`` writer: collects the bytes it writes (taken at each flush) and counts the
    file offset, so that the writer's own offsets (chunk and summary indexes) are those of the file."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.offset = 0  # file offset of buf[0] = bytes already taken

    def write(self, data: bytes) -> int:
        self.buf += data
        return len(data)

    def tell(self) -> int:
        return self.offset + len(self.buf)

    def flush(self) -> None:
        pass

    def take(self) -> bytes:
        data = bytes(self.buf)
        self.offset += len(data)
        self.buf.clear()
        return data


def _summaryless_tail() -> tuple[bytes, bytes]:
    """``(DataEnd + Footer(summary_start=0) + magic, Footer(0) + magic)``: the end of an unfinished file."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import DataEnd, Footer
    from mcap.writer import MCAP0_MAGIC

    rb = RecordBuilder()
    DataEnd(data_section_crc=0).write(rb)
    data_end = rb.end()
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(rb)
    footer = rb.end() + MCAP0_MAGIC
    return data_end + footer, footer


def _pwrite(fd: int, data: bytes, offset: int) -> None:
    """Write all of ``data`` at ``offset`` (``os.pwrite`` may write less than asked)."""
    view = memoryview(data)
    while view:
        n = os.pwrite(fd, view, offset)
        view, offset = view[n:], offset + n


class McapRecorder:
    """Crash-safe MCAP writer of ROS 2 messages.

    ``path``: output file (parent directories created); ``flush_every``: finish the chunk and flush after this
    many messages (>= 1); ``flush_interval``: ... or after this many seconds (> 0); ``fsync``: also fsync the file
    at each flush; ``compression``: ``zstd``, ``lz4`` or ``none`` (per chunk).
    """

    def __init__(self, path: str | Path, flush_every: int = 200, flush_interval: float = 0.25, fsync: bool = False,
                 compression: str = "zstd", chunk_size: int = 256 * 1024, metadata: dict[str, str] | None = None
                 ) -> None:
        from mcap.writer import CompressionType, Writer

        if isinstance(flush_every, bool) or int(flush_every) < 1:
            raise RecordingError(f"flush_every: must be an integer >= 1, got {flush_every!r}")
        if not (np.isfinite(flush_interval) and flush_interval > 0):
            raise RecordingError(f"flush_interval: must be a finite number > 0 s, got {flush_interval!r}")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise RecordingError(f"compression: must be one of {list(comp)}, got {compression!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        self._spool = _Spool()
        self._tail, self._footer0 = _summaryless_tail()
        self._tail_at = -1  # file offset of the summary-less tail (-1: nothing written yet)
        self._w = Writer(self._spool, chunk_size=chunk_size, compression=comp[compression])
        from mcap_ros2 import __version__ as ros2_version

        self._w.start(profile="ros2", library=f"hybrid_testbed.recording (mcap-ros2-support {ros2_version})")
        if metadata:
            self._w.add_metadata("hybrid_design", {str(k): str(v) for k, v in metadata.items()})
        self.flush_every = int(flush_every)
        self.flush_interval = float(flush_interval)
        self.fsync = bool(fsync)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._encoders: dict[str, Any] = {}
        self._pending = 0
        self._last_flush = time.monotonic()
        self.count = 0
        self.flushed_count = 0
        self.closed = False
        self._commit(self._spool.take() + self._tail)  # header (+ metadata): a valid empty file from the start

    # -- registration ----------------------------------------------------------------------------
    def _schema_id(self, type_name: str) -> int:
        short = _short(type_name)
        if short not in self._schemas:
            self._schemas[short] = self._w.register_schema(short, "ros2msg", message_definition(short).encode())
        return self._schemas[short]

    def channel(self, topic: str, type_name: str) -> int:
        """Register (once) the channel of ``topic`` with type ``type_name``; returns its id."""
        if not topic.startswith("/"):
            raise RecordingError(f"topic: must be an absolute name starting with '/', got {topic!r}")
        short = _short(type_name)
        if topic in self._channels:
            cid, t = self._channels[topic]
            if t != short:
                raise RecordingError(f"topic {topic}: already recorded as {t}, not {short}")
            return cid
        cid = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=self._schema_id(short))
        self._channels[topic] = (cid, short)
        return cid

    # -- writing ---------------------------------------------------------------------------------
    def write_raw(self, topic: str, type_name: str, data: bytes, log_time_ns: int | None = None,
                  publish_time_ns: int | None = None) -> None:
        """Write CDR-serialised bytes (e.g. from an rclpy ``raw=True`` subscription)."""
        if self.closed:
            raise RecordingError("recorder: already closed")
        cid = self.channel(topic, type_name)
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        pub = header_stamp_ns(data) if publish_time_ns is None else int(publish_time_ns)
        self._w.add_message(channel_id=cid, log_time=log_time, publish_time=log_time if pub is None else pub,
                            sequence=self.count, data=bytes(data))
        self.count += 1
        self._pending += 1
        if self._pending >= self.flush_every or time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def encode(self, type_name: str, message: Any) -> bytes:
        """CDR bytes of ``message`` (an object with the fields as attributes, or a dict) for ``type_name``."""
        from mcap_ros2.writer import serialize_dynamic

        short = _short(type_name)
        if short not in self._encoders:
            self._encoders[short] = serialize_dynamic(short, message_definition(short))[short]
        return self._encoders[short](message)

    def write(self, topic: str, type_name: str, message: Any, log_time_ns: int | None = None,
              publish_time_ns: int | None = None) -> None:
        """Encode ``message`` (dict or object) with ``mcap_ros2``'s CDR encoder and write it."""
        self.write_raw(topic, type_name, self.encode(type_name, message), log_time_ns, publish_time_ns)

    def flush(self) -> None:
        """Finish the current chunk and write it to the file, followed by the summary-less tail (and fsync if
        configured): from then on the standard readers see every message written so far."""
        if self.closed:
            return
        self._w.flush()
        data = self._spool.take()
        if data:
            self._commit(data + self._tail)
        self._pending = 0
        self._last_flush = time.monotonic()
        self.flushed_count = self.count

    def _commit(self, new: bytes) -> None:
        """Replace the file's summary-less tail by ``new`` (records ending with a footer and the magic), so that
        the file is a valid MCAP at every instant, whenever the process is killed.

        The file is ``[data][tail]``.  (a) A summary-less footer goes at the new end of the file (a small write,
        beyond the old end: the file is ``[data][tail][hole][footer]``; a reader finds that footer at the end,
        reads linearly and stops at the old tail's footer); (b) the middle of ``new`` fills the hole (the old
        tail still ends the linear read); (c) the first ``len(tail)`` bytes of ``new`` replace the old tail in
        one small write; (d) ``new``'s own footer, when it is not the summary-less one (``close``).  Only (a),
        (c), (d) change what a reader sees; each is one write of at most 50 bytes, which a SIGKILL does not
        split (unless it straddles a page boundary and the signal lands inside that system call).
        """
        footer = self._footer0
        x = self._tail_at
        if x < 0 or len(new) < len(self._tail) + len(footer):  # the first write (or a tiny one): one write
            _pwrite(self._fd, new, max(x, 0))
        else:
            end = x + len(new) - len(footer)
            _pwrite(self._fd, footer, end)  # (a)
            _pwrite(self._fd, new[len(self._tail):len(new) - len(footer)], x + len(self._tail))  # (b)
            _pwrite(self._fd, new[:len(self._tail)], x)  # (c)
            if new[-len(footer):] != footer:
                _pwrite(self._fd, new[-len(footer):], end)  # (d)
        self._tail_at = self._spool.offset
        if self.fsync:
            os.fsync(self._fd)

    def maybe_flush(self) -> None:
        """Flush if ``flush_interval`` has passed since the last flush (call from a timer)."""
        if self._pending and time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def close(self) -> None:
        """Write the summary (index, statistics) and footer, and close the file."""
        if self.closed:
            return
        try:
            self._w.finish()
            self._commit(self._spool.take())
        finally:
            os.close(self._fd)
            self.closed = True
            self.flushed_count = self.count

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------------------------
# Reading (also unterminated files) and CSV export
# ----------------------------------------------------------------------------------------------


@dataclass
class RecordedMessage:
    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    decoded: Any = None


@dataclass
class ReadResult:
    """Messages in file order; ``complete`` False when the recording was not finished (crash, still writing:
    no summary section), ``error`` the reason a damaged file's readable part ended."""

    messages: list[RecordedMessage]
    complete: bool
    error: str = ""

    def topic(self, name: str) -> list[RecordedMessage]:
        return [m for m in self.messages if m.topic == name]


def _iter_records(fh: IO[bytes], state: dict[str, Any]) -> Iterator[Any]:
    from mcap.records import Footer
    from mcap.stream_reader import StreamReader

    reader = StreamReader(fh, skip_magic=False, emit_chunks=False)
    try:
        for rec in reader.records:
            yield rec
            if isinstance(rec, Footer):  # an unfinished file ends with a summary-less footer
                state["complete"] = rec.summary_start != 0
    except Exception as exc:  # noqa: BLE001  -- any truncation error ends the readable part
        state["error"] = f"{type(exc).__name__}: {exc}"


def read_messages(path: str | Path, topics: Iterable[str] | None = None, decode: bool = True) -> ReadResult:
    """All messages of an MCAP file (linear read: works without summary, and up to the damage of a damaged
    file), optionally decoded."""
    from mcap.records import Channel, Message, Schema
    from mcap_ros2.decoder import DecoderFactory

    wanted = set(topics) if topics is not None else None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    out: list[RecordedMessage] = []
    state: dict[str, Any] = {"complete": False, "error": ""}
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"mcap: file {str(path)!r} does not exist")
    with p.open("rb") as fh:
        for rec in _iter_records(fh, state):
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                sc = schemas.get(ch.schema_id)
                msg = RecordedMessage(ch.topic, sc.name if sc else "", rec.log_time, rec.publish_time, rec.data)
                if decode and sc is not None:
                    if ch.id not in decoders:
                        decoders[ch.id] = factory.decoder_for(ch.message_encoding, sc)
                    dec = decoders[ch.id]
                    msg.decoded = dec(rec.data) if dec is not None else None
                out.append(msg)
    return ReadResult(out, bool(state["complete"]), state["error"])


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    slots = getattr(obj, "__slots__", None) or [k for k in vars(obj) if not k.startswith("_")]
    for k in slots:
        v = getattr(obj, k)
        key = f"{prefix}{k}"
        if isinstance(v, (int, float, str, bool)):
            out[key] = v
        elif isinstance(v, (list, tuple)) or hasattr(v, "tolist"):
            vals = list(v)
            for i, x in enumerate(vals):
                out[f"{key}[{i}]"] = x
        elif v is not None:
            out.update(_flatten(v, key + "."))
    return out


def message_row(m: RecordedMessage) -> dict[str, Any]:
    """One CSV row of a decoded message: times (s) and fields (JointState by joint name)."""
    d = m.decoded
    row: dict[str, Any] = {"log_time_s": m.log_time_ns * 1e-9}
    header = getattr(d, "header", None)
    if header is not None:
        row["stamp_s"] = header.stamp.sec + header.stamp.nanosec * 1e-9
        row["frame_id"] = header.frame_id
    if m.type_name == "sensor_msgs/JointState":
        for field in ("position", "velocity", "effort"):
            vals = list(getattr(d, field))
            for name, v in zip(d.name, vals):
                row[f"{name}.{field}"] = v
    elif d is not None:
        flat = _flatten(d)
        row.update({k: v for k, v in flat.items() if not k.startswith("header.")})
    return row


def mcap_to_csv(path: str | Path, out_dir: str | Path, topics: Iterable[str] | None = None) -> dict[str, Path]:
    """One CSV per topic (``/structure/sensors`` -> ``structure_sensors.csv``); returns ``{topic: csv path}``."""
    res = read_messages(path, topics)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    by_topic: dict[str, list[dict[str, Any]]] = {}
    for m in res.messages:
        by_topic.setdefault(m.topic, []).append(message_row(m))
    files = {}
    for topic, rows in by_topic.items():
        keys: list[str] = []
        for r in rows:
            keys += [k for k in r if k not in keys]
        f = out / (topic.strip("/").replace("/", "_") + ".csv")
        with f.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
        files[topic] = f
    return files


# ----------------------------------------------------------------------------------------------
# Recording an offline simulation as contract topics
# ----------------------------------------------------------------------------------------------


def _stamp(t: float) -> dict[str, int]:
    sec, nanosec = contract.stamp_parts(t)
    return {"sec": sec, "nanosec": nanosec}


def _joint_state(t: float, names: list[str], position: Any = (), velocity: Any = (), effort: Any = ()) -> dict:
    return {"header": {"stamp": _stamp(t), "frame_id": "ground"}, "name": names,
            "position": [float(v) for v in position], "velocity": [float(v) for v in velocity],
            "effort": [float(v) for v in effort]}


def _abs(name: str) -> str:
    """A contract topic in the default namespace (``structure/sensors`` -> ``/structure/sensors``)."""
    return contract.resolve("", name)


def write_simulation(path: str | Path, model: Any, result: Any, t0_ns: int = 0) -> Path:
    """Write a :class:`hybrid_testbed.evaluation.SimResult` as the contract topics (stamps = simulation time;
    log time = ``t0_ns`` + simulation time).  Sensors are the noise-free measured signals."""
    N = model.n_floors
    floors = [f"floor_{i}" for i in range(1, N + 1)]
    acts = [a.name for a in model.actuators]
    sens_idx = [(s.floor - 1) + (N if s.quantity == "velocity" else 0) for s in model.sensors]
    rec = McapRecorder(path, flush_every=1000, metadata={"model": model.name, "units": model.units})
    try:
        for k, t in enumerate(result.t):
            lt = t0_ns + round(t * 1e9)
            x = np.concatenate([result.q[k], result.qdot[k]])
            rec.write(_abs(contract.SENSORS), contract.TOPIC_TYPES[contract.SENSORS],
                      _joint_state(t, model.sensor_names, x[sens_idx]), lt, lt)
            rec.write(_abs(contract.RESPONSE), contract.TOPIC_TYPES[contract.RESPONSE],
                      _joint_state(t, floors, result.q[k], result.qdot[k], result.abs_acc[k]), lt, lt)
            rec.write(_abs(contract.GROUND_ACCELERATION), contract.TOPIC_TYPES[contract.GROUND_ACCELERATION],
                      {"header": {"stamp": _stamp(t), "frame_id": "ground"},
                       "accel": {"linear": {"x": float(result.ag[k]), "y": 0.0, "z": 0.0},
                                 "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}}, lt, lt)
            if acts and result.s.size:
                rec.write(_abs(contract.COMMAND), contract.TOPIC_TYPES[contract.COMMAND],
                          _joint_state(t, acts, effort=result.s[k]), lt, lt)
            if result.u.size:
                rec.write(_abs(contract.FLOOR_FORCES), contract.TOPIC_TYPES[contract.FLOOR_FORCES],
                          _joint_state(t, model.input_names, effort=result.u[k]), lt, lt)
    finally:
        rec.close()
    return Path(path)
