"""Serialized CDR for the hot path's message type, ``sensor_msgs/msg/JointState``, and an encoder for the status
topics' ``diagnostic_msgs/msg/DiagnosticArray`` (ROS-free).

rclpy publishes a ``bytes`` object as an already-serialized message and delivers one to a ``raw=True``
subscription; both skip the Python <-> C message conversion, which costs more than the control law itself.
This module is the encoder/decoder for that: XCDR1 little-endian (encapsulation ``00 01 00 00``) as Fast DDS
and every ROS 2 middleware write it, alignment counted from the first byte after the 4-byte encapsulation
header.  ``tests/unit/test_cdr.py`` checks it byte for byte against ``rclpy.serialization``.

Layout of ``JointState``: ``header`` (``stamp.sec`` int32, ``stamp.nanosec`` uint32, ``frame_id`` string),
``name`` (sequence of strings), ``position``, ``velocity``, ``effort`` (sequences of float64).  A string is a
uint32 length counting its terminating NUL, the bytes and the NUL; a sequence is a uint32 count then its
elements; float64 elements are aligned to 8.

Layout of ``DiagnosticArray``: ``header``, then ``status`` (a sequence of ``DiagnosticStatus``: ``level`` one
byte, ``name``, ``message``, ``hardware_id`` strings, ``values`` a sequence of ``KeyValue``, each two strings
``key`` and ``value``).  A status message of 60-70 key/values built as message objects and converted by rclpy
costs 0.3-0.7 ms of interpreter time (``benchmarks/bench_status_publish.py``), which a thread answering samples
at 1 kHz waits for; :func:`encode_diagnostic_array` writes the same bytes in about a tenth of that.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


FloatValues = Sequence[float] | np.ndarray
"""A float64 field's values: any sequence of floats or a 1-D array."""


class CdrError(ValueError):
    """A serialized message that is not a well-formed ``JointState``."""


def _align(offset: int, n: int) -> int:
    """``offset`` (counted from the encapsulation header's end) rounded up to a multiple of ``n``."""
    return (offset + n - 1) // n * n


def _string(buf: bytearray, text: str) -> None:
    data = text.encode() + b"\0"
    buf += b"\0" * (_align(len(buf) - 4, 4) - (len(buf) - 4))
    buf += _U32.pack(len(data)) + data


#: Zero bytes that pad a string of ``n`` bytes (NUL counted) to a multiple of 4, by ``n % 4``.
_END_PAD = (b"", b"\0\0\0", b"\0\0", b"\0")


@functools.lru_cache(maxsize=4096)
def _string_chunk(text: str) -> bytes:
    """A string starting at an offset that is a multiple of 4: length, bytes, NUL and the zero padding up to the
    next multiple of 4 (a status's keys and most of its values repeat from one message to the next)."""
    data = text.encode()
    n = len(data) + 1
    return _U32.pack(n) + data + b"\0" + _END_PAD[n % 4]


@dataclass(frozen=True)
class StatusEntry:
    """One ``diagnostic_msgs/msg/DiagnosticStatus``: ``level`` (0 OK, 1 WARN, 2 ERROR, 3 STALE), ``name``,
    ``message``, ``hardware_id`` and the ``values`` as ``(key, value)`` text pairs, in order."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: Sequence[tuple[str, str]]


def encode_diagnostic_array(sec: int, nanosec: int, frame_id: str, statuses: Sequence[StatusEntry]) -> bytes:
    """One ``DiagnosticArray`` as serialized CDR (what ``rclpy.serialization.serialize_message`` gives for the same
    message, up to padding bytes); raises ``ValueError`` for a ``level`` outside 0-255.  Every string and count
    starts at a multiple of 4: each string is padded up to the next one, the level byte by three zero bytes, and
    the padding after the last string is cut off."""
    parts = [ENCAPSULATION, _STAMP.pack(sec, nanosec), _string_chunk(frame_id), _U32.pack(len(statuses))]
    for st in statuses:
        if not 0 <= st.level <= 255:
            raise ValueError(f"level: must be 0-255 (a byte), got {st.level}")
        parts += (bytes((st.level, 0, 0, 0)), _string_chunk(st.name), _string_chunk(st.message),
                  _string_chunk(st.hardware_id), _U32.pack(len(st.values)))
        parts += [_string_chunk(text) for pair in st.values for text in pair]
    data = b"".join(parts)
    if statuses and statuses[-1].values:  # the message ends with a string: without its padding
        data = data[:len(data) - _trailing_pad(parts[-1])]
    return data


def _trailing_pad(chunk: bytes) -> int:
    """The zero padding at the end of a :func:`_string_chunk` (0-3 bytes)."""
    (n,) = _U32.unpack_from(chunk, 0)
    return len(chunk) - 4 - n


def _doubles(buf: bytearray, values: FloatValues) -> int:
    """Append a float64 sequence; returns the buffer offset of its first element."""
    arr = np.asarray(values, dtype="<f8")
    buf += b"\0" * (_align(len(buf) - 4, 4) - (len(buf) - 4))
    buf += _U32.pack(arr.size)
    if arr.size:
        buf += b"\0" * (_align(len(buf) - 4, 8) - (len(buf) - 4))
    start = len(buf)
    buf += arr.tobytes()
    return start


def _encode(sec: int, nanosec: int, frame_id: str, names: Sequence[str], position: FloatValues,
            velocity: FloatValues, effort: FloatValues) -> tuple[bytearray, dict[str, int]]:
    buf = bytearray(ENCAPSULATION)
    buf += _STAMP.pack(sec, nanosec)
    _string(buf, frame_id)
    buf += b"\0" * (_align(len(buf) - 4, 4) - (len(buf) - 4))
    buf += _U32.pack(len(names))
    for n in names:
        _string(buf, n)
    offsets = {field: _doubles(buf, seq) for field, seq in
               (("position", position), ("velocity", velocity), ("effort", effort))}
    return buf, offsets


def encode_joint_state(sec: int, nanosec: int, frame_id: str, names: Sequence[str],
                       position: FloatValues = (), velocity: FloatValues = (),
                       effort: FloatValues = ()) -> bytes:
    """One ``JointState`` as serialized CDR (the general, allocating encoder)."""
    return bytes(_encode(sec, nanosec, frame_id, names, position, velocity, effort)[0])


class JointStateTemplate:
    """A pre-built ``JointState`` with fixed ``frame_id`` and names and one float64 field filled per message.

    ``field`` is ``position`` or ``effort`` (the other sequences are empty).  :meth:`encode` writes the stamp
    and the values into a preallocated buffer and returns it as ``bytes``: one copy, no per-message encoding.
    """

    def __init__(self, frame_id: str, names: Sequence[str], field: str = "effort") -> None:
        if field not in ("position", "effort"):
            raise ValueError(f"field: must be 'position' or 'effort', got {field!r}")
        self.n = len(names)
        seqs: dict[str, FloatValues] = {"position": (), "velocity": (), "effort": ()}
        seqs[field] = np.zeros(self.n)
        self._buf, offsets = _encode(0, 0, frame_id, list(names), seqs["position"], seqs["velocity"],
                                     seqs["effort"])
        self._offset = offsets[field]
        self._view = np.frombuffer(self._buf, dtype="<f8", count=self.n, offset=self._offset)

    def encode(self, sec: int, nanosec: int, values: FloatValues) -> bytes:
        """The serialized message with this stamp and these ``n`` values."""
        _STAMP.pack_into(self._buf, 4, sec, nanosec)
        self._view[:] = values
        return bytes(self._buf)


@dataclass(frozen=True)
class DecodedJointState:
    """A decoded ``JointState``; the float arrays are read-only views into the message bytes."""

    sec: int
    nanosec: int
    frame_id: str
    names: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def _read_string(data: bytes, off: int) -> tuple[str, int]:
    off = 4 + _align(off - 4, 4)
    if off + 4 > len(data):
        raise CdrError("string length beyond the end of the message")
    (n,) = _U32.unpack_from(data, off)
    off += 4
    if n == 0 or off + n > len(data) or data[off + n - 1] != 0:
        raise CdrError("malformed string")
    return data[off:off + n - 1].decode("utf-8", errors="replace"), off + n


def _read_doubles(data: bytes, off: int) -> tuple[np.ndarray, int]:
    off = 4 + _align(off - 4, 4)
    if off + 4 > len(data):
        raise CdrError("sequence length beyond the end of the message")
    (n,) = _U32.unpack_from(data, off)
    off += 4
    if n == 0:
        return np.empty(0), off
    off = 4 + _align(off - 4, 8)
    if off + 8 * n > len(data):
        raise CdrError(f"sequence of {n} float64 beyond the end of the message")
    return np.frombuffer(data, dtype="<f8", count=n, offset=off), off + 8 * n


def decode_joint_state(data: bytes) -> DecodedJointState:
    """Decode a serialized ``JointState`` (raises :class:`CdrError` on a malformed or big-endian message)."""
    if len(data) < 12 or data[:2] != ENCAPSULATION[:2]:
        raise CdrError("not a little-endian CDR message")
    sec, nanosec = _STAMP.unpack_from(data, 4)
    frame_id, off = _read_string(data, 12)
    off = 4 + _align(off - 4, 4)
    if off + 4 > len(data):
        raise CdrError("name sequence beyond the end of the message")
    (count,) = _U32.unpack_from(data, off)
    off += 4
    if count > len(data):
        raise CdrError("name count larger than the message")
    names = []
    for _ in range(count):
        name, off = _read_string(data, off)
        names.append(name)
    position, off = _read_doubles(data, off)
    velocity, off = _read_doubles(data, off)
    effort, off = _read_doubles(data, off)
    return DecodedJointState(sec, nanosec, frame_id, names, position, velocity, effort)


class JointStateDecoder:
    """Fast path for a hot-path topic (``JointState`` carrying one float64 field).

    When the message carries exactly the expected ``frame_id`` and names in the expected order (the plant sends
    the model's sensor names in model order, the controller its actuator names) and only ``field``
    (``position`` or ``effort``), :meth:`fast` returns the stamp and that field.  A message whose bytes equal
    the expected layout (zero padding, as :func:`encode_joint_state` writes) is read without parsing; any other
    is decoded and compared field by field (padding bytes are not defined by CDR: rclpy leaves them
    uninitialised).  ``None`` means "not the expected layout" (the caller then maps names itself)."""

    def __init__(self, frame_id: str, names: Sequence[str], field: str = "position") -> None:
        if field not in ("position", "effort"):
            raise ValueError(f"field: must be 'position' or 'effort', got {field!r}")
        seqs: dict[str, FloatValues] = {"position": (), "velocity": (), "effort": ()}
        seqs[field] = np.zeros(len(names))
        ref, offsets = _encode(0, 0, frame_id, list(names), seqs["position"], seqs["velocity"], seqs["effort"])
        self.frame_id, self.names, self.field = frame_id, list(names), field
        self.n = len(names)
        self._offset = offsets[field]
        self._prefix = bytes(ref[12:self._offset])
        self._suffix = bytes(ref[self._offset + 8 * self.n:])  # the empty sequences after the field
        self._size = len(ref)

    def fast(self, data: bytes) -> tuple[int, int, np.ndarray] | None:
        """``(sec, nanosec, values of the field)`` when ``data`` has exactly the expected layout, else ``None``."""
        end = self._offset + 8 * self.n
        if (len(data) >= self._size and data[:2] == ENCAPSULATION[:2] and data[12:self._offset] == self._prefix
                and data[end:end + len(self._suffix)] == self._suffix):
            sec, nanosec = _STAMP.unpack_from(data, 4)
            return sec, nanosec, np.frombuffer(data, dtype="<f8", count=self.n, offset=self._offset)
        try:
            d = decode_joint_state(data)
        except CdrError:
            return None
        sizes = {"position": d.position.size, "velocity": d.velocity.size, "effort": d.effort.size}
        if d.frame_id != self.frame_id or d.names != self.names or sizes.pop(self.field) != self.n or any(
                sizes.values()):
            return None
        return d.sec, d.nanosec, getattr(d, self.field)
