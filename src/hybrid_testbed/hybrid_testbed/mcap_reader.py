"""Reading an MCAP recording (ROS-free), also an unfinished or damaged one: :func:`read_messages` reads linearly
(no summary needed) and reports ``complete = False`` when the recording was not finished."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from .message_definitions import RecordingError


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
        for record in reader.records:
            yield record
            if isinstance(record, Footer):  # an unfinished file ends with a summary-less footer
                state["complete"] = record.summary_start != 0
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
        for record in _iter_records(fh, state):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                sc = schemas.get(ch.schema_id)
                msg = RecordedMessage(ch.topic, sc.name if sc else "", record.log_time, record.publish_time,
                                      record.data)
                if decode and sc is not None:
                    if ch.id not in decoders:
                        decoders[ch.id] = factory.decoder_for(ch.message_encoding, sc)
                    dec = decoders[ch.id]
                    msg.decoded = dec(record.data) if dec is not None else None
                out.append(msg)
    return ReadResult(out, bool(state["complete"]), state["error"])


def wait_for_messages(path: str | Path, expected: dict[str, int], alive: Callable[[], bool],
                      timeout: float) -> dict[str, str]:
    """Poll a (flushed, still unfinished) MCAP file until it holds ``expected`` messages per topic (its writer may
    lag behind), while ``alive()`` and at most ``timeout`` s; the topics still short then (``{topic: "got of n"}``,
    empty when none)."""
    end = time.monotonic() + timeout
    got: dict[str, int] = {}
    while alive():
        try:
            msgs = read_messages(path, list(expected), decode=False).messages
            got = {t: sum(1 for m in msgs if m.topic == t) for t in expected}
        except (RecordingError, OSError, ValueError):
            got = {}
        if all(got.get(t, 0) >= n for t, n in expected.items()) or time.monotonic() > end:
            break
        time.sleep(0.25)  # hybrid-record flushes every 0.25 s
    return {t: f"{got.get(t, 0)} of {n}" for t, n in expected.items() if got.get(t, 0) < n}
