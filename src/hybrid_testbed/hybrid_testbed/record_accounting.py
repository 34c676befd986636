"""What ``hybrid-record`` received, per topic, and what it lost (ROS-free).

Every DDS writer numbers its samples 1, 2, 3, ... (the publication sequence number, which rclpy hands a
subscription callback that takes a second argument, the message info).  A recorder that sees 17 after 14 lost 15
and 16: :class:`TopicCount` counts them as a *gap* (``gaps`` messages in ``gap_events`` holes).  A number at or
below the last one is a new stream (the publisher restarted, or a second publisher on the topic): counted as
``restarts``, and counting goes on from there.  Messages published before the recorder matched the publisher
(``first_sequence - 1`` of them, e.g. a recorder started by hand mid-run) are ``before_start``: not a loss of
the recording, which starts where the recorder did, but reported.

The summary (:func:`summary`, keys :data:`RECORD_SUMMARY_KEYS`) is the JSON ``hybrid-record`` writes at exit
(``summary_file``) and stores in the MCAP file (metadata ``hybrid_record.counts``); its ``lost`` is the sum of
the gaps and of the messages received but not written (disk full).  ``hybrid-record`` exits
``ExitCode.SOLVER_OR_INCOMPLETE`` (4) when ``lost > 0``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

#: Keys of the recorder's summary file.
RECORD_SUMMARY_KEYS = ("node", "output", "run_id", "complete", "lost", "received", "written", "topics", "error")
#: Keys of one topic's entry (``topics[<absolute topic>]``).
TOPIC_COUNT_KEYS = ("received", "gaps", "gap_events", "restarts", "before_start", "first_sequence",
                    "last_sequence", "no_sequence")


@dataclass
class TopicCount:
    """Received messages of one topic and the holes in their publication sequence numbers."""

    received: int = 0
    gaps: int = 0  # messages missing between two received ones (sequence numbers skipped)
    gap_events: int = 0  # holes
    restarts: int = 0  # the sequence number went back: a new stream (publisher restart, or a second publisher)
    before_start: int = 0  # published before the recorder matched: first_sequence - 1 of each stream
    first_sequence: int | None = None
    last_sequence: int | None = None
    no_sequence: int = 0  # messages without a sequence number (the middleware gave none: gaps not countable)

    def update(self, sequence: int | None) -> int:
        """Account for one received message with publication sequence number ``sequence`` (``None``/0: unknown);
        returns the messages found missing just before it (0 when it is the next one)."""
        self.received += 1
        if not sequence:
            self.no_sequence += 1
            return 0
        seq = int(sequence)
        last = self.last_sequence
        self.last_sequence = seq
        if last is None or seq <= last:
            if last is not None:
                self.restarts += 1
            if self.first_sequence is None:
                self.first_sequence = seq
            self.before_start += seq - 1
            return 0
        missing = seq - last - 1
        if missing:
            self.gaps += missing
            self.gap_events += 1
        return missing

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class RecordCounts:
    """The :class:`TopicCount` of every recorded topic, plus what could not be written."""

    def __init__(self, topics: list[str]) -> None:
        self.topics = {t: TopicCount() for t in topics}
        self.written = 0
        self.not_written = 0  # received after a write failure (disk full): lost

    @property
    def gaps(self) -> int:
        return sum(c.gaps for c in self.topics.values())

    @property
    def lost(self) -> int:
        """Messages the recording misses: sequence gaps plus messages received but never written."""
        return self.gaps + self.not_written

    def lost_by_topic(self) -> dict[str, int]:
        """The topics with gaps -> their gap count."""
        return {t: c.gaps for t, c in self.topics.items() if c.gaps}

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
