"""The free-running sim's sample clock: its accounting and, composed, its own thread (ROS-free).

Free-running, the sample clock is the wall clock, as a DAQ's: sample ``k`` is due at ``t0 + k T`` (``T`` the
period, s).  :class:`FreeRunningClock` is the accounting both ways of driving it share:

* a sim in its own process ticks it from an executor timer (:meth:`structure_sim.node.StructureSimNode._on_tick`);
* composed with the controller (:mod:`hybrid_testbed.control_host`), :class:`SampleClockThread` ticks it on a
  thread of its own, named the hot path (:func:`hybrid_common.hot_path_thread.mark_hot_path_thread`: the launcher
  gives it a ``SCHED_FIFO`` priority one step above the process's other threads), sleeping to each sample's
  absolute deadline and taking the samples under the plant's lock, which the controller shares
  (:func:`hybrid_testbed.control_host.link`).  The executor's callbacks (the controller's ``set_parameters``, its
  status, the stale check) then run beside the sample clock instead of in front of it, and never in the middle of
  a sample (they take the lock only to read or swap state).

A tick that comes late takes the samples that are due, up to ``max_catch_up`` at once; those taken more than a
period after they were due are counted (``late``, the summary's ``samples_late``).  A longer stall re-anchors the
clock at now and is counted (``lost``, the summary's ``tick_overruns``: sample periods not taken).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager

from hybrid_common.hot_path_thread import mark_hot_path_thread

#: The OS-independent name of the composed sim's sample-clock thread (Python's; the OS name is the hot path's).
CLOCK_THREAD_NAME = "sim_sample_clock"
#: The longest single sleep (s) of the clock thread, so a stop is seen within it whatever the period.
MAX_SLEEP_S = 0.05


class FreeRunningClock:
    """Sample ``k`` due at ``t0 + k period`` (monotonic s); the late and lost samples counted."""

    def __init__(self, period: float, max_catch_up: int) -> None:
        """``period``: s between samples (> 0); ``max_catch_up``: the most samples one tick takes (>= 1)."""
        if not period > 0 or max_catch_up < 1:
            raise ValueError(f"period {period!r} must be > 0 s and max_catch_up {max_catch_up!r} >= 1")
        self.period = float(period)
        self.max_catch_up = int(max_catch_up)
        self.t0 = 0.0
        self.done = 0  # samples taken since t0 (the first due one period after it)
        self.late = 0  # taken more than a period after they were due
        self.lost = 0  # sample periods lost to stalls longer than the catch-up (the clock moved on)

    def start(self, now: float) -> None:
        """The clock runs from ``now`` (monotonic s): the first tick's sample is due one period later."""
        self.t0, self.done = float(now), 0

    def next_due(self) -> float:
        """When (monotonic s) the next sample is due."""
        return self.t0 + (self.done + 1) * self.period

    def tick(self, now: float, take: Callable[[], bool]) -> int:
        """Take the samples due at ``now`` (monotonic s): ``take()`` once per sample, up to ``max_catch_up``; it
        returns False when the run is over (nothing more is taken or counted).  Returns the sample periods lost in
        this tick (0 when on time); the clock then moves on from ``now``."""
        due = int((now - self.t0) / self.period + 1e-6)  # + 1e-6: a tick at the deadline takes its sample
        taken = 0
        while self.done < due and taken < self.max_catch_up:
            if now - self.t0 - (self.done + 1) * self.period > self.period:  # due more than a period ago
                self.late += 1
            self.done += 1
            taken += 1
            if not take():
                return 0
        behind = due - self.done
        if behind <= 0:
            return 0
        self.lost += behind  # a stall longer than the catch-up: the clock moves on from now
        self.t0 += behind * self.period
        return behind


class SampleClockThread:
    """Ticks a :class:`FreeRunningClock` on a thread of its own (made at construction, waiting for :meth:`go`, so
    a launcher that sets the process's priorities before the run finds it by its name), each tick under ``lock``.

    ``tick()`` takes the samples due (under ``lock``, called with it held) and returns False once the run is over;
    ``on_error(exc)`` is called (under ``lock``) if it raises and decides: True goes on, False ends the thread.
    ``on_unmarked(why)`` gets why the thread could not be named the hot path (not Linux, no ``prctl``).
    """

    def __init__(self, clock: FreeRunningClock, lock: AbstractContextManager[object], tick: Callable[[], bool],
                 on_error: Callable[[BaseException], bool], on_unmarked: Callable[[str], None]) -> None:
        self.clock = clock
        self._lock = lock
        self._tick = tick
        self._on_error = on_error
        self._on_unmarked = on_unmarked
        self._go = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=CLOCK_THREAD_NAME, daemon=True)
        self._thread.start()

    def go(self) -> None:
        """The run started (call with the first sample taken, the clock started): tick from now on."""
        self._go.set()

    def stop(self, timeout_s: float = 2.0) -> bool:
        """End the thread (not holding ``lock``) and wait for it up to ``timeout_s``; True once it ended."""
        self._stop.set()
        self._go.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)
        return not self._thread.is_alive()

    def alive(self) -> bool:
        """The thread runs (waiting for the start or ticking)."""
        return self._thread.is_alive()

    def _run(self) -> None:
        why = mark_hot_path_thread()
        if why:
            self._on_unmarked(why)
        self._go.wait()
        while not self._stop.is_set():
            left = self.clock.next_due() - time.monotonic()
            if left > 0:  # an absolute deadline: the time the tick itself took is not added to the period
                time.sleep(min(left, MAX_SLEEP_S))
                continue
            with self._lock:
                if self._stop.is_set():
                    return
                try:
                    if not self._tick():
                        return
                except Exception as exc:  # noqa: BLE001 - the caller decides (log, count, end the run safely)
                    if not self._on_error(exc):
                        return
