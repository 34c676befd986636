"""What ``hybrid-record`` received, per topic, and what it lost (ROS-free).

Every DDS writer numbers its samples 1, 2, 3, ... (the publication sequence number, which rclpy hands a
subscription callback that takes a second argument, the message info).  A recorder that sees 17 after 14 lost 15
and 16: :class:`TopicCount` counts them as a *gap* (``gaps`` messages in ``gap_events`` holes).  rclpy does not
say which writer a message came from, so with several writers on one topic (a restarted publisher, a second one)
each number goes to the *stream* whose last number is the nearest below it; a number at or below every stream's
last one starts a new stream (counted as ``restarts``).  Two writers whose counters run within a few numbers of
each other, or a writer first seen after one whose numbers are below its own, can be confused (a false gap then
shows): the testbed has one writer per topic, and a foreign or restarted one starts below it.
Messages a publisher sent before the recorder matched it
(``first_sequence - 1`` of each stream, e.g. a recorder started by hand mid-run, or one the plant did not wait
for) are ``before_start``: missing from the recording too, so they count as lost, except on the latched topics
(``hybrid_design/*``, ``testbed_bridge/pretest``: the last value is what is recorded).  On a latched topic a gap is
not a loss either: its writer keeps the last value only (keep-last 1, ``contract.latched_qos``) and by design replaces
one the recorder has not acknowledged yet (a push status superseded within milliseconds); such gaps are counted
(``gaps``) but the topic's ``lost`` stays 0.

The summary (:func:`summary`, keys :data:`RECORD_SUMMARY_KEYS`) is the JSON ``hybrid-record`` writes at exit
(``summary_file``) and stores in the MCAP file (metadata ``hybrid_record.counts``); its ``lost`` is the sum of
the gaps and of ``before_start`` (topics not latched) and of the messages received but not written (disk full).
``hybrid-record`` exits ``ExitCode.SOLVER_OR_INCOMPLETE`` (4) when ``lost > 0``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

#: Keys of the recorder's summary file.
RECORD_SUMMARY_KEYS = ("node", "output", "run_id", "complete", "lost", "received", "written", "topics", "error")
#: Keys of one topic's entry (``topics[<absolute topic>]``).
TOPIC_COUNT_KEYS = ("received", "lost", "gaps", "gap_events", "restarts", "before_start", "first_sequence",
                    "last_sequence", "no_sequence", "latched", "streams")


@dataclass
class TopicCount:
    """Received messages of one topic and the holes in their publication sequence numbers."""

    received: int = 0
    gaps: int = 0  # messages missing between two received ones (sequence numbers skipped)
    gap_events: int = 0  # holes
    restarts: int = 0  # streams after the first (a publisher restart, or a second publisher)
    before_start: int = 0  # published before the recorder matched: first_sequence - 1 of each stream
    first_sequence: int | None = None
    last_sequence: int | None = None
    no_sequence: int = 0  # messages without a sequence number (the middleware gave none: gaps not countable)
    latched: bool = False  # a latched topic: what came before the recorder, or was superseded, is not lost
    streams: list[int] = field(default_factory=list)  # the last sequence number of each stream (writer)

    @property
    def lost(self) -> int:
        """Messages of the publishers seen that the recording misses (a latched topic: none, its writer keeps only
        the last value, see the module docstring)."""
        return 0 if self.latched else self.gaps + self.before_start

    def update(self, sequence: int | None) -> int:
        """Account for one received message with publication sequence number ``sequence`` (``None``/0: unknown);
        returns the messages found missing just before it, on its stream (0 when it is the next one)."""
        self.received += 1
        if not sequence:
            self.no_sequence += 1
            return 0
        seq = int(sequence)
        self.last_sequence = seq
        if self.first_sequence is None:
            self.first_sequence = seq
        streams = self.streams
        best = -1  # the stream whose last number is the nearest below seq
        for i, last in enumerate(streams):
            if last < seq and (best < 0 or last > streams[best]):
                best = i
        if best < 0:  # a new stream: the first message, a restarted publisher or another one
            if streams:
                self.restarts += 1
            streams.append(seq)
            self.before_start += seq - 1
            return 0
        missing = seq - streams[best] - 1
        streams[best] = seq
        if missing:
            self.gaps += missing
            self.gap_events += 1
        return missing

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["streams"] = len(self.streams)
        return {**out, "lost": self.lost}


class RecordCounts:
    """The :class:`TopicCount` of every recorded topic, plus what could not be written."""

    def __init__(self, topics: list[str], latched: frozenset[str] = frozenset()) -> None:
        self.topics = {t: TopicCount(latched=t in latched) for t in topics}
        self.written = 0
        self.not_written = 0  # received after a write failure (disk full): lost

    @property
    def lost(self) -> int:
        """Messages the recording misses: sequence gaps and messages before the start (:attr:`TopicCount.lost`),
        plus messages received but never written."""
        return sum(c.lost for c in self.topics.values()) + self.not_written

    def lost_by_topic(self) -> dict[str, int]:
        """The topics that lost messages -> how many."""
        return {t: c.lost for t, c in self.topics.items() if c.lost}

    def summary(self, node: str, output: str, run_id: str = "", error: str = "") -> dict[str, Any]:
        """The summary file's JSON (:data:`RECORD_SUMMARY_KEYS`)."""
        return {"node": node, "output": output, "run_id": run_id, "complete": self.lost == 0 and not error,
                "lost": self.lost, "received": sum(c.received for c in self.topics.values()),
                "written": self.written, "topics": {t: c.as_dict() for t, c in self.topics.items()},
                "error": error}


def lost_text(counts: RecordCounts) -> str:
    """One line naming what the recording lost: ``123 messages lost (/structure/sensors: 100, ...)``."""
    parts = [f"{t}: {n}" for t, n in counts.lost_by_topic().items()]
    if counts.not_written:
        parts.append(f"not written after the write error: {counts.not_written}")
    return f"{counts.lost} messages lost ({', '.join(parts)})"
