"""The bridge's ``structure/realtime_status`` counted beside the hot path (ROS-free: the publication is a function).

Counting a status (:class:`~.control_record.ControlRealtimeCounter` over about two seconds of the control PC's
record: copies, a rolling minimum) costs the thread that answers the DAQ's frames 0.3-1.2 ms of CPU, more than a
sample period's slack at 1 kHz: the frame after it was answered late (host-late) ten times a second.  So the reader
thread only *asks* for a status at its sample (:meth:`RealtimeStatusPublisher.request`: the stamp, the record's row
count then, the watchdog's episodes -- a few attribute reads) and a thread of its own counts and publishes it.

The figures are those the reader thread would have counted at that sample: a request fixes the rows it counts (the
record's rows then), a row's fields are written once (the sensor fields when it is appended, the answer within
:data:`~.control_record.FIND_WINDOW` frames, before the row is counted), and the requests are counted in their
order, the last (``final``) over every row.  :meth:`flush` and :meth:`close` count and publish what was asked
before they return.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from dataclasses import dataclass

from .control_record import ControlRealtimeCounter, ControlRecord
from .plant_messages import realtime_status

#: Longest wait (s) of :meth:`RealtimeStatusPublisher.close` for the requests still to count.
CLOSE_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class StatusRequest:
    """One ``structure/realtime_status`` asked for: the record, header stamp ``(sec, nanosec)``, the record's rows
    then, the command watchdog's safe-hold episodes then, and whether it is the run's last (every row counted)."""

    record: ControlRecord
    sec: int
    nanosec: int
    rows: int
    safe_hold_episodes: int
    final: bool


class RealtimeStatusPublisher:
    """Counts and publishes the requested statuses in order on a thread named ``realtime_status``.

    ``publish(message)`` gets each serialized ``DiagnosticArray``; :attr:`published` counts them (the summary's
    ``realtime_status_published``)."""

    def __init__(self, counter: ControlRealtimeCounter, node_name: str, publish: Callable[[bytes], None]) -> None:
        self.counter, self.node_name, self._publish = counter, node_name, publish
        self.published = 0
        #: statuses whose counting or publication raised (logged by the owner from :attr:`last_error`)
        self.errors = 0
        self.last_error = ""
        self._previous = (0, 0)  # (samples, on time) at the previous status
        self._requests: collections.deque[StatusRequest] = collections.deque()
        self._wake = threading.Condition()
        self._closing = False
        self._busy = False
        self._thread = threading.Thread(target=self._run, name="realtime_status", daemon=True)
        self._thread.start()

    def request(self, record: ControlRecord, sec: int, nanosec: int, safe_hold_episodes: int,
                final: bool = False) -> None:
        """Ask for a status counted over ``record``'s rows now (cheap: called on the hot path)."""
        with self._wake:
            self._requests.append(StatusRequest(record, sec, nanosec, record.rows, safe_hold_episodes, final))
            self._wake.notify()

    def _run(self) -> None:
        while True:
            with self._wake:
                self._busy = False
                self._wake.notify_all()  # flush() waits for an empty queue and nothing in hand
                while not self._requests and not self._closing:
                    self._wake.wait()
                if not self._requests:
                    return
                req = self._requests.popleft()
                self._busy = True
            self._one(req)

    def _one(self, req: StatusRequest) -> None:
        try:
            figures = self.counter.update(req.record, req.final, rows=req.rows)
            msg, self._previous = realtime_status(req.sec, req.nanosec, self.node_name, figures, self._previous,
                                                  req.safe_hold_episodes, None)
            self._publish(msg)
            self.published += 1
        except Exception as exc:  # noqa: BLE001 - a status lost is counted, the run goes on
            self.errors += 1
            self.last_error = repr(exc)

    def flush(self, timeout: float = CLOSE_TIMEOUT_S) -> bool:
        """Wait until every request made so far is counted and published (at most ``timeout`` s); whether it is."""
        with self._wake:
            return self._wake.wait_for(lambda: not (self._requests or self._busy) or not self._thread.is_alive(),
                                       timeout)

    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Count and publish the requests made so far, then stop the thread (at most ``timeout`` s)."""
        with self._wake:
            self._closing = True
            self._wake.notify()
        self._thread.join(timeout)
