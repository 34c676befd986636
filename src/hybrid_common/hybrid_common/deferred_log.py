"""Log lines from the hot path, written by another thread (ROS-free: any logger with ``info`` / ``warning`` /
``error``).

rclpy's logger finds its caller's file and line on every call, throttled or not: ``inspect.getframeinfo`` reads
the source lines and resolves every path component, 0.3-2 ms of CPU per call here.  On the thread that answers
the samples that is more than a 1 kHz period's slack: the first armed samples of a DAQ-mode run, which log the
arming, were answered 2-6 ms late.  So the hot path hands its lines to a :class:`DeferredLog` (a few hundred
nanoseconds: a throttle check, a queue append) and the node's executor writes them (:meth:`DeferredLog.flush`,
from a timer, and once more at shutdown), in order, at most :data:`FLUSH_PERIOD_S` later.

Throttling is :class:`DeferredLog`'s own, as rclpy's ``throttle_duration_sec``: per calling line, the first line
is kept and the next ones within the duration are dropped (counted, :attr:`DeferredLog.throttled`).  The queue
holds :data:`QUEUE_LINES` lines; beyond that the oldest go (counted, :attr:`DeferredLog.dropped`, and said in the
next flush).
"""

from __future__ import annotations

import collections
import math
import sys
import time
from typing import Any, Protocol

#: Period (s) of the timer that writes the queued lines.
FLUSH_PERIOD_S = 0.1
#: Lines the queue holds (a burst of faults logs a few per sample at most, each throttled).
QUEUE_LINES = 1000


class Logger(Protocol):
    """What :class:`DeferredLog` writes to (rclpy's ``RcutilsLogger`` is one)."""

    def info(self, message: str) -> Any: ...  # noqa: ANN401 - rclpy returns bool
    def warning(self, message: str) -> Any: ...  # noqa: ANN401
    def error(self, message: str) -> Any: ...  # noqa: ANN401


class DeferredLog:
    """Queue lines on the hot path (:meth:`info`, :meth:`warning`, :meth:`error`); write them with :meth:`flush`."""

    def __init__(self, logger: Logger, lines: int = QUEUE_LINES) -> None:
        self.logger = logger
        self._queue: collections.deque[tuple[str, str]] = collections.deque(maxlen=lines)
        self._last: dict[tuple[Any, int], float] = {}
        #: lines dropped by their throttle, and lost because the queue was full
        self.throttled = 0
        self.dropped = 0
        self._dropped_said = 0

    def info(self, message: str, throttle_duration_sec: float = 0.0) -> None:
        self._put("info", message, throttle_duration_sec)

    def warning(self, message: str, throttle_duration_sec: float = 0.0) -> None:
        self._put("warning", message, throttle_duration_sec)

    def error(self, message: str, throttle_duration_sec: float = 0.0) -> None:
        self._put("error", message, throttle_duration_sec)

    def _put(self, level: str, message: str, throttle_s: float) -> None:
        if throttle_s > 0:
            caller = sys._getframe(2)  # the line that logs (a frame attribute read, not inspect)
            key, now = (caller.f_code, caller.f_lineno), time.monotonic()
            if now - self._last.get(key, -math.inf) < throttle_s:
                self.throttled += 1
                return
            self._last[key] = now
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append((level, message))

    def flush(self) -> None:
        """Write the queued lines, oldest first (not on the hot path: rclpy's logger is slow)."""
        if self.dropped != self._dropped_said:
            self.logger.warning(f"{self.dropped - self._dropped_said} log line(s) of the hot path lost (queue full)")
            self._dropped_said = self.dropped
        while self._queue:
            try:
                level, message = self._queue.popleft()
            except IndexError:  # emptied meanwhile by another flush
                return
            # one call site per severity: rclpy refuses a second severity from the same line
            if level == "info":
                self.logger.info(message)
            elif level == "warning":
                self.logger.warning(message)
            else:
                self.logger.error(message)
