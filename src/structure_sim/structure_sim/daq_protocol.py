"""UDP datagram protocol between a (real or fake) DAQ and the testbed bridge (ROS-free).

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
bytes.  :class:`Receiver` sequences decoded frames: it delivers only frames newer than the newest seen and
counts lost, duplicated, reordered (late) and corrupt datagrams.  :class:`ChannelMap` maps DAQ channel
indices to the contract's signal names with ``physical = scale * raw + offset`` per channel.
"""

from __future__ import annotations

import ipaddress
import math
import struct
import zlib
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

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


class ChannelMapError(ValueError):
    """A channel map is invalid for the model; the message names the entry."""


@dataclass(frozen=True)
class Frame:
    """One decoded datagram.  ``values`` are raw channel values (DAQ units)."""

    type: int
    seq: int
    timestamp: float
    values: tuple[float, ...]
    ref_seq: int = 0


def encode(frame_type: int, seq: int, timestamp: float, values: Sequence[float], ref_seq: int | None = None) -> bytes:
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


# ----------------------------------------------------------------------------------------------
# Receiver-side sequencing
# ----------------------------------------------------------------------------------------------


@dataclass
class ReceiverCounters:
    """Datagram counts at one receiver.

    ``received`` datagrams in total; ``accepted`` delivered frames; ``corrupt`` per :data:`DECODE_REASONS`;
    ``wrong_type`` / ``wrong_count`` valid frames of the other type or with another channel count than the map's;
    ``duplicated`` (a sequence number seen before); ``reordered`` (late: older than the newest, not seen before);
    ``lost`` sequence numbers skipped between delivered in-order frames and never received intact (a late
    arrival moves one from ``lost`` to ``reordered``; a confirmed forward resync adds its gap if it is within the
    window, a backward one nothing); ``unconfirmed`` frames of a jump not (yet) confirmed by ``resync_frames``
    consecutive in-order frames (dropped: replayed, forged or the first frames after a restart); ``resyncs``
    (confirmed jumps: the sender restarted or came back after a long gap).
    """

    received: int = 0
    accepted: int = 0
    corrupt: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DECODE_REASONS, 0))
    wrong_type: int = 0
    wrong_count: int = 0
    duplicated: int = 0
    reordered: int = 0
    lost: int = 0
    unconfirmed: int = 0
    resyncs: int = 0

    @property
    def corrupt_total(self) -> int:
        return sum(self.corrupt.values())

    @property
    def dropped(self) -> int:
        """Datagrams received but not delivered."""
        return self.received - self.accepted

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "accepted": self.accepted, "corrupt": self.corrupt_total,
                "corrupt_by_reason": {k: v for k, v in self.corrupt.items() if v}, "wrong_type": self.wrong_type,
                "wrong_count": self.wrong_count, "duplicated": self.duplicated, "reordered": self.reordered,
                "lost": self.lost, "unconfirmed": self.unconfirmed, "resyncs": self.resyncs}


class Receiver:
    """Decode and sequence datagrams of one type: :meth:`feed` returns a frame to use, or ``None`` (counted).

    Only **fresh** frames are delivered: the first frame, then frames at most ``max_gap`` ahead of the newest
    delivered one (a late, duplicated or replayed frame is dropped and counted).  Sequence numbers compare modulo
    2**32 (RFC 1982 serial arithmetic).  ``window``: how many recent sequence numbers are remembered to tell
    duplicates from late frames.  Any other sequence number (a jump ahead by more than ``max_gap``, or back by
    more than ``window``: a restarted sender, a long outage, or replayed/forged frames) is a resync *candidate*:
    it is delivered only once ``resync_frames`` consecutive in-order frames of the new sequence arrived with no
    in-order frame of the current one in between (the earlier ones are dropped, counted ``unconfirmed``).  So a
    forged number can neither reach the application on its own nor inflate ``lost``.
    """

    def __init__(self, frame_type: int, n_channels: int | None = None, window: int = 1024, max_gap: int = 64,
                 resync_frames: int = 3) -> None:
        if int(resync_frames) < 1 or int(max_gap) < 1 or int(window) < 1:
            raise ValueError(f"resync_frames, max_gap, window: must be >= 1, got {resync_frames}, {max_gap}, "
                             f"{window}")
        self.frame_type = frame_type
        self.n_channels = n_channels
        self.window = int(window)
        self.max_gap = min(int(max_gap), self.window)
        self.resync_frames = int(resync_frames)
        self.newest: int | None = None
        self.counters = ReceiverCounters()
        self._seen: set[int] = set()
        self._order: deque[int] = deque()
        self._missing: set[int] = set()
        self._candidate: int | None = None  # newest sequence number of a resync candidate run
        self._candidate_run = 0
        self.last_error: str = ""

    def _remember(self, seq: int) -> None:
        self._seen.add(seq)
        self._order.append(seq)
        while len(self._order) > self.window:
            self._seen.discard(self._order.popleft())

    def _reset(self, seq: int) -> None:
        self._seen.clear()
        self._order.clear()
        self._missing.clear()
        self._candidate, self._candidate_run = None, 0
        self.newest = seq
        self._remember(seq)

    def _resync_candidate(self, seq: int) -> bool:
        """Account a frame off the current sequence; True once it completes a confirmed run."""
        if self._candidate is not None and (seq - self._candidate) % SEQ_MOD == 1:
            self._candidate_run += 1
        else:
            self._candidate_run = 1
        self._candidate = seq
        if self._candidate_run < self.resync_frames:
            self.counters.unconfirmed += 1
            self.last_error = f"sequence jump to {seq} not confirmed yet (newest {self.newest})"
            return False
        return True

    def feed(self, data: bytes) -> Frame | None:
        """Account for one datagram; the frame if it is valid, of the right type and count, and new."""
        c = self.counters
        c.received += 1
        try:
            frame = decode(data)
        except DecodeError as exc:
            c.corrupt[exc.reason] += 1
            self.last_error = str(exc)
            return None
        if frame.type != self.frame_type:
            c.wrong_type += 1
            self.last_error = f"frame type {frame.type}, expected {self.frame_type}"
            return None
        if self.n_channels is not None and len(frame.values) != self.n_channels:
            c.wrong_count += 1
            self.last_error = f"{len(frame.values)} channels, the channel map expects {self.n_channels}"
            return None
        seq = frame.seq
        if self.newest is None:
            self._reset(seq)
            c.accepted += 1
            return frame
        ahead = (seq - self.newest) % SEQ_MOD
        if ahead == 0:
            c.duplicated += 1
            return None
        if ahead <= self.max_gap:  # newer: deliver; the skipped numbers are lost (until they turn up late)
            c.lost += ahead - 1
            self._missing.update((self.newest + d) % SEQ_MOD for d in range(1, ahead))
            if len(self._missing) > 2 * self.window:  # forget ancient gaps (they stay counted as lost)
                self._missing = {s for s in self._missing if (seq - s) % SEQ_MOD <= self.window}
            self.newest = seq
            self._remember(seq)
            self._candidate, self._candidate_run = None, 0
            c.accepted += 1
            return frame
        behind = (self.newest - seq) % SEQ_MOD
        if behind > self.window or ahead < SEQ_MOD // 2:  # off the current sequence: a resync candidate
            if not self._resync_candidate(seq):
                return None
            gap = (seq - self.newest) % SEQ_MOD - self.resync_frames  # numbers skipped before the confirmed run
            if ahead < SEQ_MOD // 2 and 0 < gap <= self.window:
                c.lost += gap
            c.resyncs += 1
            self._reset(seq)
            c.accepted += 1
            return frame
        if seq in self._seen:
            c.duplicated += 1
        else:
            c.reordered += 1
            if seq in self._missing:
                self._missing.discard(seq)
                c.lost -= 1
            self._remember(seq)
        return None


# ----------------------------------------------------------------------------------------------
# Channel map
# ----------------------------------------------------------------------------------------------

GROUND = "ground.acceleration"
RESPONSE_QUANTITIES = ("position", "velocity", "acceleration")


@dataclass(frozen=True)
class Channel:
    """One DAQ channel: ``physical = scale * raw + offset`` (physical in the model's units)."""

    channel: int
    signal: str
    scale: float = 1.0
    offset: float = 0.0


def response_names(n_floors: int) -> list[str]:
    """Response channel names ``response.floor_<i>.<position|velocity|acceleration>``, quantity-major."""
    return [f"response.floor_{i}.{q}" for q in RESPONSE_QUANTITIES for i in range(1, n_floors + 1)]


@dataclass(frozen=True)
class SensorSample:
    """A sensor frame in physical units: ``y`` (model sensor order), ``ground`` (``a_g``) and, if mapped,
    the true response ``q``, ``qdot``, ``abs_acc`` (floor 1 first)."""

    y: np.ndarray
    ground: float
    q: np.ndarray | None = None
    qdot: np.ndarray | None = None
    abs_acc: np.ndarray | None = None


class ChannelMap:
    """DAQ channel index <-> contract signal, for both frame types.

    Sensor frames must map every model sensor (``floor_<i>.position|velocity``) and ``ground.acceleration``;
    the response channels (:func:`response_names`) are optional, all or none.  Actuator frames must map every
    model actuator (``story_<i>.<tendon|brace>``, the story force in N).  Channels not mapped are ignored on
    receive and sent as 0.  ``sensor_channels`` / ``actuator_channels``: frame sizes (default max index + 1).
    """

    def __init__(self, model: Any, sensors: Sequence[Channel], actuators: Sequence[Channel],
                 sensor_channels: int | None = None, actuator_channels: int | None = None) -> None:
        self.model = model
        self.sensor_names = list(model.sensor_names)
        self.actuator_names = [a.name for a in model.actuators]
        self.n_floors = int(model.n_floors)
        self.sensors = tuple(sensors)
        self.actuators = tuple(actuators)
        self.n_sensor = self._size(self.sensors, sensor_channels, "sensor_frame")
        self.n_actuator = self._size(self.actuators, actuator_channels, "actuator_frame")
        by_sig = self._check(self.sensors, [*self.sensor_names, GROUND, *response_names(self.n_floors)],
                             "sensor_frame")
        missing = [s for s in [*self.sensor_names, GROUND] if s not in by_sig]
        if missing:
            raise ChannelMapError(f"sensor_frame: no channel for {missing}")
        resp = response_names(self.n_floors)
        have = [r for r in resp if r in by_sig]
        if have and len(have) != len(resp):
            raise ChannelMapError(f"sensor_frame: response channels must be all or none; missing "
                                  f"{[r for r in resp if r not in by_sig]}")
        self.has_response = bool(have)
        act = self._check(self.actuators, self.actuator_names, "actuator_frame")
        missing = [a for a in self.actuator_names if a not in act]
        if missing:
            raise ChannelMapError(f"actuator_frame: no channel for {missing}")
        # vectorised index/scale/offset arrays, in contract order
        order = [*self.sensor_names, GROUND, *(resp if self.has_response else [])]
        self._s_idx = np.array([by_sig[n].channel for n in order], dtype=int)
        self._s_scale = np.array([by_sig[n].scale for n in order])
        self._s_off = np.array([by_sig[n].offset for n in order])
        self._a_idx = np.array([act[n].channel for n in self.actuator_names], dtype=int)
        self._a_scale = np.array([act[n].scale for n in self.actuator_names])
        self._a_off = np.array([act[n].offset for n in self.actuator_names])

    @staticmethod
    def _size(chans: Sequence[Channel], n: int | None, where: str) -> int:
        top = max((c.channel for c in chans), default=-1) + 1
        if n is None:
            return top
        if not isinstance(n, int) or isinstance(n, bool) or not top <= n <= MAX_CHANNELS:
            raise ChannelMapError(f"{where}: channels must be an integer in [{top}, {MAX_CHANNELS}], got {n!r}")
        return n

    @staticmethod
    def _check(chans: Sequence[Channel], allowed: list[str], where: str) -> dict[str, Channel]:
        by_sig: dict[str, Channel] = {}
        used: set[int] = set()
        for c in chans:
            if c.signal not in allowed:
                raise ChannelMapError(f"{where}: unknown signal {c.signal!r}; allowed: {allowed}")
            if c.signal in by_sig:
                raise ChannelMapError(f"{where}: signal {c.signal!r} mapped twice")
            if c.channel in used:
                raise ChannelMapError(f"{where}: channel {c.channel} used twice")
            if not (math.isfinite(c.scale) and c.scale != 0 and math.isfinite(c.offset)):
                raise ChannelMapError(f"{where}: {c.signal}: scale must be finite and non-zero, offset finite "
                                      f"(got scale {c.scale!r}, offset {c.offset!r})")
            by_sig[c.signal] = c
            used.add(c.channel)
        return by_sig

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def default(cls, model: Any, with_response: bool = True) -> ChannelMap:
        """Sensors in model order, then ``ground.acceleration``, then (``with_response``) the response channels;
        actuators in model order; scale 1, offset 0 (the DAQ sends physical units)."""
        names = [*model.sensor_names, GROUND, *(response_names(model.n_floors) if with_response else [])]
        sensors = [Channel(i, n) for i, n in enumerate(names)]
        actuators = [Channel(i, a.name) for i, a in enumerate(model.actuators)]
        return cls(model, sensors, actuators)

    @classmethod
    def from_dict(cls, data: Any, model: Any) -> ChannelMap:
        """From the file format (see ``docs/daq_protocol.md``)."""
        if not isinstance(data, dict):
            raise ChannelMapError("channel map: expected a mapping with sensor_frame and actuator_frame")
        unknown = set(data) - {"sensor_frame", "actuator_frame"}
        if unknown:
            raise ChannelMapError(f"channel map: unknown key(s) {sorted(unknown)}")

        def section(key: str) -> tuple[list[Channel], int | None]:
            sec = data.get(key)
            if sec is None:
                raise ChannelMapError(f"{key}: missing")
            if isinstance(sec, list):
                sec = {"map": sec}
            if not isinstance(sec, dict) or not isinstance(sec.get("map"), list):
                raise ChannelMapError(f"{key}: expected a list of channels or {{channels: n, map: [...]}}")
            out = []
            for i, e in enumerate(sec["map"]):
                if isinstance(e, str):
                    e = {"signal": e}
                if not isinstance(e, dict) or "signal" not in e:
                    raise ChannelMapError(f"{key}.map[{i}]: expected {{signal, channel, scale, offset}}")
                bad = set(e) - {"signal", "channel", "scale", "offset"}
                if bad:
                    raise ChannelMapError(f"{key}.map[{i}]: unknown key(s) {sorted(bad)}")
                ch = e.get("channel", i)
                if isinstance(ch, bool) or not isinstance(ch, int) or not 0 <= ch < MAX_CHANNELS:
                    raise ChannelMapError(f"{key}.map[{i}].channel: integer in [0, {MAX_CHANNELS}), got {ch!r}")
                try:
                    scale, offset = float(e.get("scale", 1.0)), float(e.get("offset", 0.0))
                except (TypeError, ValueError):
                    raise ChannelMapError(f"{key}.map[{i}]: scale/offset must be numbers") from None
                out.append(Channel(ch, str(e["signal"]), scale, offset))
            return out, sec.get("channels")

        s, ns = section("sensor_frame")
        a, na = section("actuator_frame")
        return cls(model, s, a, ns, na)

    def to_dict(self) -> dict[str, Any]:
        def sec(chans: tuple[Channel, ...], n: int) -> dict[str, Any]:
            return {"channels": n, "map": [{"channel": c.channel, "signal": c.signal, "scale": c.scale,
                                            "offset": c.offset} for c in chans]}
        return {"sensor_frame": sec(self.sensors, self.n_sensor), "actuator_frame": sec(self.actuators,
                                                                                          self.n_actuator)}

    # -- conversions -----------------------------------------------------------------------------
    def sensors_from_raw(self, raw: Sequence[float]) -> SensorSample:
        """Physical sensor sample from the raw values of a sensor frame (``n_sensor`` values)."""
        v = np.asarray(raw, dtype=float)
        if v.shape != (self.n_sensor,):
            raise ValueError(f"sensor frame: expected {self.n_sensor} channels, got {v.size}")
        phys = self._s_scale * v[self._s_idx] + self._s_off
        ns, N = len(self.sensor_names), self.n_floors
        y, ground = phys[:ns], float(phys[ns])
        if not self.has_response:
            return SensorSample(y, ground)
        r = phys[ns + 1:]
        return SensorSample(y, ground, r[:N], r[N:2 * N], r[2 * N:])

    def sensors_to_raw(self, y: Sequence[float], ground: float, q: Sequence[float] | None = None,
                       qdot: Sequence[float] | None = None, abs_acc: Sequence[float] | None = None) -> np.ndarray:
        """Raw sensor-frame values (what a DAQ sends); response channels need ``q``, ``qdot``, ``abs_acc``."""
        phys = [*np.asarray(y, dtype=float).reshape(-1), float(ground)]
        if self.has_response:
            if q is None or qdot is None or abs_acc is None:
                raise ValueError("this channel map carries the response: give q, qdot and abs_acc")
            phys += [*np.asarray(q, float), *np.asarray(qdot, float), *np.asarray(abs_acc, float)]
        phys_a = np.asarray(phys)
        if phys_a.shape != self._s_idx.shape:
            raise ValueError(f"expected {len(self.sensor_names)} sensor values")
        raw = np.zeros(self.n_sensor)
        raw[self._s_idx] = (phys_a - self._s_off) / self._s_scale
        return raw

    def actuators_to_raw(self, story_forces: Sequence[float]) -> np.ndarray:
        """Raw actuator-frame values from story forces (N, model actuator order)."""
        s = np.asarray(story_forces, dtype=float).reshape(-1)
        if s.shape != self._a_idx.shape:
            raise ValueError(f"expected {len(self.actuator_names)} story forces, got {s.size}")
        raw = np.zeros(self.n_actuator)
        raw[self._a_idx] = (s - self._a_off) / self._a_scale
        return raw

    def actuators_from_raw(self, raw: Sequence[float]) -> np.ndarray:
        """Story forces (N, model actuator order) from the raw values of an actuator frame."""
        v = np.asarray(raw, dtype=float)
        if v.shape != (self.n_actuator,):
            raise ValueError(f"actuator frame: expected {self.n_actuator} channels, got {v.size}")
        return self._a_scale * v[self._a_idx] + self._a_off


def load_channel_map(path: str | Path | None, model: Any, with_response: bool = True) -> ChannelMap:
    """The channel map of a YAML file, or the model's default map when ``path`` is empty/None."""
    if not path:
        return ChannelMap.default(model, with_response)
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ChannelMapError(f"channel map {str(path)!r}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ChannelMapError(f"channel map {str(path)!r}: cannot parse: {exc}") from None
    return ChannelMap.from_dict(data, model)


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (127.0.0.0/8, ::1 or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
