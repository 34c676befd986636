"""Receiver-side sequencing of DAQ datagrams (ROS-free): :class:`Receiver` delivers only frames newer than the
newest seen and counts lost, duplicated, reordered (late) and corrupt datagrams (:class:`ReceiverCounters`)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from .daq_codec import DECODE_REASONS, SEQ_MOD, DecodeError, Frame, decode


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
