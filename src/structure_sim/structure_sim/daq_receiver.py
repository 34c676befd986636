"""Receiver-side sequencing of DAQ datagrams (ROS-free): :class:`Receiver` delivers only frames of the current link
newer than the newest seen and counts lost, duplicated, reordered (late), replayed, foreign-link and corrupt
(including unauthenticated and forged) datagrams (:class:`ReceiverCounters`)."""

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
    consecutive in-order frames (dropped: forged or the first frames after a restart); ``resyncs`` (confirmed
    forward jumps of the current link: back after a long gap); ``replayed`` (frames of the current link more than
    the window behind the newest, or of a link replaced before: old frames sent again, never delivered);
    ``restarts`` (confirmed new link ids: the sender restarted); ``foreign_link`` (frames of another link id on a
    receiver that accepts no new link: dropped).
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
    replayed: int = 0
    restarts: int = 0
    foreign_link: int = 0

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
                "lost": self.lost, "unconfirmed": self.unconfirmed, "resyncs": self.resyncs,
                "replayed": self.replayed, "restarts": self.restarts, "foreign_link": self.foreign_link}


#: how many replaced link ids a receiver remembers (their frames are replays)
RETIRED_LINKS = 64


class Receiver:
    """Decode and sequence datagrams of one type: :meth:`feed` returns a frame to use, or ``None`` (counted).

    The first frame sets the *link* (its link id).  Only **fresh** frames of that link are delivered: frames at
    most ``max_gap`` ahead of the newest delivered one (a late or duplicated one is dropped and counted).  Sequence
    numbers compare modulo 2**32 (RFC 1982 serial arithmetic).  ``window``: how many recent sequence numbers are
    remembered to tell duplicates from late frames.  A frame of the link more than ``window`` behind is a replay
    (a sender does not go back on its own link: a restart comes with a new link id): never delivered.  A jump
    ahead by more than ``max_gap`` (a long outage) and a frame of a new link id (a restarted sender, when
    ``accept_new_links``) are *candidates*: delivered only once ``resync_frames`` consecutive in-order frames of
    the candidate arrived with no in-order frame of the current link in between (the earlier ones are dropped,
    counted ``unconfirmed``).  A confirmed new link replaces the current one, which is remembered (its frames
    are replays from then on).  Without ``accept_new_links`` frames of any other link id are dropped
    (``foreign_link``): the receiver stays with the first sender.  So a forged or replayed number can neither
    reach the application nor inflate ``lost``.  ``key``: the shared key of an authenticated link
    (:func:`~.daq_codec.decode`; datagrams without its tag are dropped, counted ``corrupt`` by reason).
    """

    def __init__(self, frame_type: int, n_channels: int | None = None, window: int = 1024, max_gap: int = 64,
                 resync_frames: int = 3, *, key: bytes | None = None, accept_new_links: bool = True) -> None:
        if int(resync_frames) < 1 or int(max_gap) < 1 or int(window) < 1:
            raise ValueError(f"resync_frames, max_gap, window: must be >= 1, got {resync_frames}, {max_gap}, "
                             f"{window}")
        self.frame_type = frame_type
        self.n_channels = n_channels
        self.window = int(window)
        self.max_gap = min(int(max_gap), self.window)
        self.resync_frames = int(resync_frames)
        self.key = key
        self.accept_new_links = bool(accept_new_links)
        self.link: int | None = None
        self.newest: int | None = None
        self.counters = ReceiverCounters()
        self._seen: set[int] = set()
        self._order: deque[int] = deque()
        self._missing: set[int] = set()
        self._retired: deque[int] = deque(maxlen=RETIRED_LINKS)
        self._candidate: tuple[int, int] | None = None  # (link, newest sequence number) of a candidate run
        self._candidate_run = 0
        self.last_error: str = ""

    def _remember(self, seq: int) -> None:
        self._seen.add(seq)
        self._order.append(seq)
        while len(self._order) > self.window:
            self._seen.discard(self._order.popleft())

    def _reset(self, link: int, seq: int) -> None:
        if self.link is not None and link != self.link:
            self._retired.append(self.link)
        self._seen.clear()
        self._order.clear()
        self._missing.clear()
        self._candidate, self._candidate_run = None, 0
        self.link, self.newest = link, seq
        self._remember(seq)

    def _confirmed(self, link: int, seq: int) -> bool:
        """Account a candidate frame (a new link, or a jump of the current one); True once it completes a run."""
        if (self._candidate is not None and self._candidate[0] == link
                and (seq - self._candidate[1]) % SEQ_MOD == 1):
            self._candidate_run += 1
        else:
            self._candidate_run = 1
        self._candidate = (link, seq)
        if self._candidate_run < self.resync_frames:
            self.counters.unconfirmed += 1
            self.last_error = (f"link {link:#010x} (restarted sender?) not confirmed yet" if link != self.link
                               else f"sequence jump to {seq} not confirmed yet (newest {self.newest})")
            return False
        return True

    def feed(self, data: bytes) -> Frame | None:
        """Account for one datagram; the frame if it is valid, of the right type and count, and new."""
        c = self.counters
        c.received += 1
        try:
            frame = decode(data, self.key)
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
        seq, link = frame.seq, frame.link
        if self.newest is None or self.link is None:
            self._reset(link, seq)
            c.accepted += 1
            return frame
        if link != self.link:
            return self._other_link(frame)
        ahead = (seq - self.newest) % SEQ_MOD
        if ahead == 0:
            c.duplicated += 1
            return None
        if ahead <= self.max_gap:  # newer: deliver; the skipped numbers are lost (until they turn up late)
            if ahead > 1:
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
        if ahead < SEQ_MOD // 2:  # far ahead: back after an outage (or forged): a candidate
            if not self._confirmed(link, seq):
                return None
            gap = ahead - self.resync_frames  # numbers skipped before the confirmed run
            if 0 < gap <= self.window:
                c.lost += gap
            c.resyncs += 1
            self._reset(link, seq)
            c.accepted += 1
            return frame
        if behind > self.window:  # far behind on the same link: old frames sent again
            c.replayed += 1
            self.last_error = f"frame {seq} of the current link replayed (newest {self.newest})"
            return None
        if seq in self._seen:
            c.duplicated += 1
        else:
            c.reordered += 1
            if seq in self._missing:
                self._missing.discard(seq)
                c.lost -= 1
            self._remember(seq)
        return None

    def _other_link(self, frame: Frame) -> Frame | None:
        """A frame of another link id: a replay of a replaced link, a foreign sender, or a restarted one."""
        c = self.counters
        if frame.link in self._retired:
            c.replayed += 1
            self.last_error = f"frame of the replaced link {frame.link:#010x} replayed"
            return None
        if not self.accept_new_links:
            c.foreign_link += 1
            self.last_error = f"frame of link {frame.link:#010x}, this receiver is bound to link {self.link:#010x}"
            return None
        if not self._confirmed(frame.link, frame.seq):
            return None
        c.restarts += 1
        self._reset(frame.link, frame.seq)
        c.accepted += 1
        return frame
