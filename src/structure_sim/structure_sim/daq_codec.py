"""UDP datagram codec between a (real or fake) DAQ and the testbed bridge (ROS-free): :func:`encode`, :func:`decode`.

Layout (``docs/daq_protocol.md``, version 2; little-endian, no padding, 32 + 8 n bytes, + 32 when authenticated)::

    offset  size  field
    0       4     magic       b"HSDQ"
    4       1     version     uint8, 2
    5       1     type        uint8, 1 = sensor frame (DAQ -> bridge), 2 = actuator frame (bridge -> DAQ)
    6       2     n           uint16, number of channels
    8       4     link        uint32, the sender's link id: chosen at random when it starts (:func:`new_link_id`)
    12      4     seq         uint32, sender's sequence number (+1 per datagram, wraps at 2**32)
    16      4     ref_seq     uint32, actuator frames: seq of the sensor frame answered (NO_REF if none);
                              sensor frames: 0
    20      8     timestamp   float64, seconds on the DAQ clock (actuator frames: the answered frame's)
    28      8 n   values      float64 x n, raw channel values (DAQ units, see :class:`ChannelMap`)
    28+8n   4     crc32       uint32, zlib.crc32 of bytes [0, 28 + 8 n)
    32+8n   32    tag         only on an authenticated link: HMAC-SHA256 (shared key) of bytes [0, 32 + 8 n)

:func:`decode` never raises anything but :class:`DecodeError` (with a short ``reason`` code) whatever the
bytes.  Sequencing is :mod:`structure_sim.daq_receiver`, the channel map :mod:`structure_sim.daq_channels`,
the shared key :func:`load_key`.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

MAGIC = b"HSDQ"
VERSION = 2
SENSOR_FRAME = 1
ACTUATOR_FRAME = 2
FRAME_TYPES = (SENSOR_FRAME, ACTUATOR_FRAME)
NO_REF = 0xFFFFFFFF
HEADER = struct.Struct("<4sBBHIIId")
CRC = struct.Struct("<I")
HEADER_SIZE = HEADER.size  # 28
MIN_SIZE = HEADER_SIZE + CRC.size  # 32
TAG_SIZE = hashlib.sha256().digest_size  # 32: the HMAC-SHA256 tag of an authenticated link
#: shared key length limits (bytes)
KEY_MIN_BYTES, KEY_MAX_BYTES = 16, 1024
MAX_CHANNELS = 4096  # 32 796-byte datagram: well inside one UDP payload
SEQ_MOD = 1 << 32

#: reasons :func:`decode` can give (``DecodeError.reason``)
DECODE_REASONS = ("short", "magic", "version", "type", "length", "checksum", "timestamp", "value",
                  "unauthenticated", "forged")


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
    link: int = 0


def new_link_id() -> int:
    """A random non-zero uint32: a sender's link id, chosen once when it starts (a restarted sender has another)."""
    while True:
        link = secrets.randbits(32)
        if link:
            return link


def load_key(path: str, field: str = "key file") -> bytes:
    """The shared key of an authenticated link: the bytes of the file ``path`` without surrounding whitespace
    (e.g. ``openssl rand -hex 32 > daq.key``), :data:`KEY_MIN_BYTES` to :data:`KEY_MAX_BYTES` bytes.  Raises
    ``ValueError`` naming ``field`` when the file cannot be read or its key is too short or too long."""
    try:
        with open(path, "rb") as fh:
            key = fh.read(KEY_MAX_BYTES + 4096).strip()
    except OSError as exc:
        raise ValueError(f"{field}: cannot read {path!r}: {exc.strerror or exc}") from None
    if not KEY_MIN_BYTES <= len(key) <= KEY_MAX_BYTES:
        raise ValueError(f"{field}: {path!r} holds a key of {len(key)} bytes; it must be {KEY_MIN_BYTES} to "
                         f"{KEY_MAX_BYTES} bytes (e.g. openssl rand -hex 32)")
    return key


def _tag(key: bytes, body: bytes) -> bytes:
    return hmac.digest(key, body, "sha256")


def encode(frame_type: int, seq: int, timestamp: float, values: Iterable[float], ref_seq: int | None = None, *,
           link: int = 0, key: bytes | None = None) -> bytes:
    """Bytes of one frame from the sender with link id ``link``, tagged with HMAC-SHA256 when ``key`` is given.
    Raises ``ValueError`` for an unknown type, a count beyond :data:`MAX_CHANNELS`, a sequence number or link id
    outside uint32 or non-finite numbers (a sender never puts NaN on the wire)."""
    if frame_type not in FRAME_TYPES:
        raise ValueError(f"frame type: must be one of {FRAME_TYPES}, got {frame_type!r}")
    vals = list(map(float, values))
    if len(vals) > MAX_CHANNELS:
        raise ValueError(f"values: at most {MAX_CHANNELS} channels, got {len(vals)}")
    if not 0 <= int(seq) < SEQ_MOD:
        raise ValueError(f"seq: must be a uint32, got {seq!r}")
    ref = (NO_REF if frame_type == ACTUATOR_FRAME else 0) if ref_seq is None else int(ref_seq)
    if not 0 <= ref < SEQ_MOD:
        raise ValueError(f"ref_seq: must be a uint32, got {ref_seq!r}")
    if not 0 <= int(link) < SEQ_MOD:
        raise ValueError(f"link: must be a uint32, got {link!r}")
    if not math.isfinite(timestamp) or not all(map(math.isfinite, vals)):
        raise ValueError("timestamp and values: must be finite")
    body = HEADER.pack(MAGIC, VERSION, frame_type, len(vals), int(link), int(seq), ref, float(timestamp))
    body += struct.pack(f"<{len(vals)}d", *vals)
    body += CRC.pack(zlib.crc32(body))
    return body + _tag(key, body) if key is not None else body


def decode(data: bytes, key: bytes | None = None) -> Frame:
    """Parse one datagram; raises :class:`DecodeError` (only) when it is not a valid frame.  With ``key`` (an
    authenticated link) only a datagram carrying the right HMAC-SHA256 tag is one: without a tag it is
    ``unauthenticated``, with another tag ``forged`` (checked before anything else of its content is trusted)."""
    try:
        buf = bytes(data)
    except (TypeError, ValueError) as exc:
        raise DecodeError("short", f"not bytes: {exc}") from None
    if len(buf) < MIN_SIZE:
        raise DecodeError("short", f"{len(buf)} bytes < {MIN_SIZE}")
    magic, version, ftype, n, link, seq, ref, ts = HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise DecodeError("magic", f"{magic!r} != {MAGIC!r}")
    if version != VERSION:
        raise DecodeError("version", f"version {version}, this end speaks {VERSION}")
    if ftype not in FRAME_TYPES:
        raise DecodeError("type", f"unknown frame type {ftype}")
    expected = MIN_SIZE + 8 * n
    if n > MAX_CHANNELS:
        raise DecodeError("length", f"{n} channels > {MAX_CHANNELS}")
    if key is not None:
        if len(buf) == expected:
            raise DecodeError("unauthenticated", "no authentication tag on an authenticated link")
        if len(buf) != expected + TAG_SIZE:
            raise DecodeError("length", f"{len(buf)} bytes for {n} channels (expected {expected + TAG_SIZE})")
        if not hmac.compare_digest(buf[expected:], _tag(key, buf[:expected])):
            raise DecodeError("forged", "the authentication tag does not match the shared key")
        buf = buf[:expected]
    elif len(buf) != expected:
        why = " (an authentication tag? this end has no key)" if len(buf) == expected + TAG_SIZE else ""
        raise DecodeError("length", f"{len(buf)} bytes for {n} channels (expected {expected}){why}")
    (crc,) = CRC.unpack_from(buf, expected - CRC.size)
    if crc != zlib.crc32(buf[:expected - CRC.size]):
        raise DecodeError("checksum", "CRC32 mismatch")
    if not math.isfinite(ts):
        raise DecodeError("timestamp", f"non-finite timestamp {ts!r}")
    values = struct.unpack_from(f"<{n}d", buf, HEADER_SIZE)
    if not all(map(math.isfinite, values)):
        raise DecodeError("value", "non-finite channel value")
    return Frame(ftype, seq, ts, values, ref, link)
