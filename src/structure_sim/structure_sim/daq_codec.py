"""UDP datagram codec between a (real or fake) DAQ and the testbed bridge (ROS-free): :func:`encode`, :func:`decode`.

Layout (``docs/daq_protocol.md``; little-endian, no padding, 28 + 8 n bytes)::

    offset  size  field
    0       4     magic       b"HSDQ"
    4       1     version     uint8, 1
    5       1     type        uint8, 1 = sensor frame (DAQ -> bridge), 2 = actuator frame (bridge -> DAQ)
    6       2     n           uint16, number of channels
    8       4     seq         uint32, sender's sequence number (+1 per datagram, wraps at 2**32)
    12      4     ref_seq     uint32, actuator frames: seq of the sensor frame answered (NO_REF if none);
                              sensor frames: 0
    16      8     timestamp   float64, seconds on the DAQ clock (actuator frames: the answered frame's)
    24      8 n   values      float64 x n, raw channel values (DAQ units, see :class:`ChannelMap`)
    24+8n   4     crc32       uint32, zlib.crc32 of bytes [0, 24 + 8 n)

:func:`decode` never raises anything but :class:`DecodeError` (with a short ``reason`` code) whatever the
bytes.  Sequencing is :mod:`structure_sim.daq_receiver`, the channel map :mod:`structure_sim.daq_channels`.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

MAGIC = b"HSDQ"
VERSION = 1
SENSOR_FRAME = 1
ACTUATOR_FRAME = 2
FRAME_TYPES = (SENSOR_FRAME, ACTUATOR_FRAME)
NO_REF = 0xFFFFFFFF
HEADER = struct.Struct("<4sBBHIId")
CRC = struct.Struct("<I")
HEADER_SIZE = HEADER.size  # 24
MIN_SIZE = HEADER_SIZE + CRC.size  # 28
MAX_CHANNELS = 4096  # 32 796-byte datagram: well inside one UDP payload
SEQ_MOD = 1 << 32

#: reasons :func:`decode` can give (``DecodeError.reason``)
DECODE_REASONS = ("short", "magic", "version", "type", "length", "checksum", "timestamp", "value")


class DecodeError(ValueError):
    """A datagram is not a valid frame; ``reason`` is one of :data:`DECODE_REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Frame:
    """One decoded datagram.  ``values`` are raw channel values (DAQ units)."""

    type: int
    seq: int
    timestamp: float
    values: tuple[float, ...]
    ref_seq: int = 0


def encode(frame_type: int, seq: int, timestamp: float, values: Iterable[float], ref_seq: int | None = None) -> bytes:
    """Bytes of one frame.  Raises ``ValueError`` for an unknown type, a count beyond :data:`MAX_CHANNELS`,
    a sequence number outside uint32 or non-finite numbers (a sender never puts NaN on the wire)."""
    if frame_type not in FRAME_TYPES:
        raise ValueError(f"frame type: must be one of {FRAME_TYPES}, got {frame_type!r}")
    vals = [float(v) for v in values]
    if len(vals) > MAX_CHANNELS:
        raise ValueError(f"values: at most {MAX_CHANNELS} channels, got {len(vals)}")
    if not 0 <= int(seq) < SEQ_MOD:
        raise ValueError(f"seq: must be a uint32, got {seq!r}")
    ref = (NO_REF if frame_type == ACTUATOR_FRAME else 0) if ref_seq is None else int(ref_seq)
    if not 0 <= ref < SEQ_MOD:
        raise ValueError(f"ref_seq: must be a uint32, got {ref_seq!r}")
    if not math.isfinite(timestamp) or not all(math.isfinite(v) for v in vals):
        raise ValueError("timestamp and values: must be finite")
    body = HEADER.pack(MAGIC, VERSION, frame_type, len(vals), int(seq), ref, float(timestamp))
    body += struct.pack(f"<{len(vals)}d", *vals)
    return body + CRC.pack(zlib.crc32(body))


def decode(data: bytes) -> Frame:
    """Parse one datagram; raises :class:`DecodeError` (only) when it is not a valid frame."""
    try:
        buf = bytes(data)
    except (TypeError, ValueError) as exc:
        raise DecodeError("short", f"not bytes: {exc}") from None
    if len(buf) < MIN_SIZE:
        raise DecodeError("short", f"{len(buf)} bytes < {MIN_SIZE}")
    magic, version, ftype, n, seq, ref, ts = HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise DecodeError("magic", f"{magic!r} != {MAGIC!r}")
    if version != VERSION:
        raise DecodeError("version", f"version {version}, this end speaks {VERSION}")
    if ftype not in FRAME_TYPES:
        raise DecodeError("type", f"unknown frame type {ftype}")
    expected = MIN_SIZE + 8 * n
    if len(buf) != expected or n > MAX_CHANNELS:
        raise DecodeError("length", f"{len(buf)} bytes for {n} channels (expected {expected})")
    (crc,) = CRC.unpack_from(buf, expected - CRC.size)
    if crc != zlib.crc32(buf[:expected - CRC.size]):
        raise DecodeError("checksum", "CRC32 mismatch")
    if not math.isfinite(ts):
        raise DecodeError("timestamp", f"non-finite timestamp {ts!r}")
    values = struct.unpack_from(f"<{n}d", buf, HEADER_SIZE)
    if not all(math.isfinite(v) for v in values):
        raise DecodeError("value", "non-finite channel value")
    return Frame(ftype, seq, ts, values, ref)
