"""Replay of a recording through the live feed (ROS-free): ``hybrid-live --replay run.mcap`` (docs/live.md).

:class:`Replay` sends the recording's messages of the feed's topics, in file order, at their recorded pace (log
times) times ``speed``, through the same :class:`hybrid_testbed.live_feed.LiveFeed` (and so the same decimation,
channels and page) as a live run.  Play / pause / speed come from the page (``POST /control``) or from Foxglove's
playback bar (the server's playback control); at the end the replay pauses at the last message (``ended``) and
``play`` starts it again from the beginning.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from hybrid_common import contract

from .live_feed import LIVE_TOPICS, LiveChannel, LiveError, LiveFeed, channel_table
from .mcap_reader import RecordedMessage, read_messages
from .message_definitions import RecordingError

#: Allowed replay speeds (factor of the recorded pace).
SPEED_RANGE = (0.01, 100.0)


def check_speed(speed: float, field: str = "--speed") -> float:
    s = float(speed)
    if not (s == s and SPEED_RANGE[0] <= s <= SPEED_RANGE[1]):
        raise LiveError(f"{field}: must be in [{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}] (a factor of the recorded "
                        f"pace), got {speed!r}")
    return s


def recording_namespace(topics: list[str]) -> str:
    """The testbed namespace of a recording ('' = the default): the prefix of its first contract topic."""
    for topic in topics:
        for t in LIVE_TOPICS:
            if topic.endswith("/" + t):
                return topic[: -len(t) - 1].strip("/")
    return ""


def load_recording(path: str | Path) -> tuple[list[RecordedMessage], list[LiveChannel], str]:
    """The messages of ``path`` on the feed's topics, their channels and the recording's namespace."""
    try:
        result = read_messages(path, decode=False)
    except RecordingError as exc:
        raise LiveError(f"--replay: {exc}") from None
    topics = list(dict.fromkeys(m.topic for m in result.messages))
    ns = recording_namespace(topics)
    wanted = {contract.resolve(ns, t): contract.TOPIC_TYPES[t] for t in LIVE_TOPICS}
    msgs = [m for m in result.messages if m.topic in wanted]
    if not msgs:
        raise LiveError(f"--replay: {str(path)!r} holds no message of the feed's topics {sorted(wanted)} "
                        f"(found {topics})")
    present = {m.topic for m in msgs}
    channels = [c for c in channel_table(ns) if c.topic in present]
    return msgs, channels, ns


class Replay:
    """Plays ``messages`` through ``feed`` on a daemon thread (:meth:`start`); :meth:`control` steers it."""

    def __init__(self, messages: list[RecordedMessage], feed: LiveFeed, speed: float = 1.0,
                 playing: bool = True) -> None:
        self.messages, self.feed = messages, feed
        self.speed = check_speed(speed)
        self.playing = bool(playing)
        self.index = 0
        self.ended = False
        self.sent = 0
        self._cond = threading.Condition()
        self._stop = False
        self._anchor = (time.monotonic(), messages[0].log_time_ns)  # (wall s, log ns) of the pace
        self.thread = threading.Thread(target=self._run, name="live-replay", daemon=True)

    @property
    def time_range(self) -> tuple[int, int]:
        return self.messages[0].log_time_ns, self.messages[-1].log_time_ns

    def start(self) -> None:
        self.thread.start()

    def state(self) -> dict[str, Any]:
        """``playing``, ``speed``, ``ended``, ``index`` / ``count`` (messages), ``time_ns`` (current log time)."""
        with self._cond:
            i = min(self.index, len(self.messages) - 1)
            return {"playing": self.playing, "speed": self.speed, "ended": self.ended, "index": self.index,
                    "count": len(self.messages), "time_ns": self.messages[i].log_time_ns}

    def control(self, command: str, speed: float | None = None) -> dict[str, Any]:
        """``play`` (from the start when ended), ``pause``, or ``speed`` (with ``speed``); returns :meth:`state`."""
        if command not in ("play", "pause", "speed"):
            raise LiveError(f"command: must be one of play, pause, speed; got {command!r}")
        with self._cond:
            if speed is not None:
                self.speed = check_speed(speed, "speed")
            if command == "play":
                if self.ended:
                    self.index, self.ended = 0, False
                self.playing = True
            elif command == "pause":
                self.playing = False
            self._reanchor()
            self._cond.notify_all()
        st = self.state()
        self.feed.broadcast_playback(st["playing"], st["time_ns"], st["speed"], st["ended"])
        return st

    def _reanchor(self) -> None:
        i = min(self.index, len(self.messages) - 1)
        self._anchor = (time.monotonic(), self.messages[i].log_time_ns)

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self.thread.is_alive():
            self.thread.join(timeout=2.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._stop and (not self.playing or self.index >= len(self.messages)):
                    self._cond.wait(0.5)
                if self._stop:
                    return
                m = self.messages[self.index]
                wall0, log0 = self._anchor
                wait = wall0 + (m.log_time_ns - log0) / 1e9 / self.speed - time.monotonic()
                if wait > 0:  # a control request wakes the wait and the pace is taken again
                    self._cond.wait(min(wait, 0.5))
                    continue
                self.index += 1
                last = self.index >= len(self.messages)
                if last:
                    self.ended, self.playing = True, False
            self.feed.publish(m.topic, m.data, m.log_time_ns)
            self.sent += 1
            if last:
                self.feed.broadcast_playback(False, m.log_time_ns, self.speed, True)
