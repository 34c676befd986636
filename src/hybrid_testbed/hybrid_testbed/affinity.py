"""CPU affinity of the testbed's hot path: the plant (sim, or fake DAQ + bridge) on one core, the controller on
another (``os.sched_setaffinity`` on every thread of the child processes, Linux), and optionally real-time
scheduling for both (``SCHED_FIFO`` at ``--realtime-priority``, every thread) with a CPU wake-up latency request
(:class:`CpuLatencyRequest`: ``/dev/cpu_dma_latency`` = 0 us while the run lasts, so idle cores poll instead of
halting; a halted core here takes 50-250 us longer to answer a sample).  Reported, never required: where it cannot
be applied the run goes on and the report says why."""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybrid_common.hot_path_thread import HOT_PATH_THREAD_NAME, thread_name


@dataclass
class AffinityPlan:
    """Cores for the plant and the controller (empty: not pinned) and why not, if so."""

    requested: bool
    plant: list[int] = field(default_factory=list)
    controller: list[int] = field(default_factory=list)
    reason: str = ""
    errors: list[str] = field(default_factory=list)
    realtime_priority: int = 0  # SCHED_FIFO priority of the plant and controller threads (0: not requested)
    realtime_errors: list[str] = field(default_factory=list)
    cpu_latency: dict[str, Any] = field(default_factory=dict)  # CpuLatencyRequest.to_dict() once requested

    @property
    def enabled(self) -> bool:
        return bool(self.plant and self.controller)

    def to_dict(self) -> dict[str, Any]:
        """``run.cpu_affinity`` of the JSON summary."""
        return {"requested": self.requested, "enabled": self.enabled, "plant_cores": self.plant,
                "controller_cores": self.controller, "reason": self.reason or None, "errors": self.errors,
                "realtime_priority": self.realtime_priority,
                "realtime_applied": bool(self.realtime_priority) and not self.realtime_errors,
                "realtime_errors": self.realtime_errors, "cpu_latency": self.cpu_latency or None}


def available_cores() -> list[int]:
    """The cores this process may run on."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return list(range(os.cpu_count() or 1))


def plan_affinity(setting: bool | None, cores: list[int] | None = None) -> AffinityPlan:
    """``setting``: True/False from ``--cpu-affinity`` / ``--no-cpu-affinity``, None = on where there are at least
    2 cores.  The plant gets the first core, the controller the second."""
    cores = available_cores() if cores is None else sorted(cores)
    requested = len(cores) >= 2 if setting is None else bool(setting)
    if not requested:
        return AffinityPlan(False, reason="off (--no-cpu-affinity)" if setting is False else f"{len(cores)} core(s)")
    if not hasattr(os, "sched_setaffinity"):
        return AffinityPlan(True, reason="os.sched_setaffinity is not available on this system")
    if len(cores) < 2:
        return AffinityPlan(True, reason=f"needs at least 2 cores, this process may use {len(cores)}")
    return AffinityPlan(True, plant=[cores[0]], controller=[cores[1]])


def _threads(pid: int) -> list[int]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return [pid]


def pin(pid: int, cores: list[int]) -> str:
    """Pin every thread of process ``pid`` to ``cores`` (threads created later inherit it); '' or the error."""
    errors = []
    for tid in _threads(pid):
        try:
            os.sched_setaffinity(tid, cores)
        except OSError as exc:
            if Path(f"/proc/{pid}").exists():  # a thread that just ended is no error
                errors.append(f"pid {pid} thread {tid}: {exc.strerror}")
    return "; ".join(errors)


def hot_path_tid(pid: int) -> int:
    """The thread of process ``pid`` that answers the samples: the one named
    :data:`hybrid_common.hot_path_thread.HOT_PATH_THREAD_NAME` (the bridge's DAQ reader, the composed sim's sample
    clock), else the main thread (a sim's ticks in its own process, a controller's sensor callback and the fake DAQ's
    clock run on the executor's, the main, thread)."""
    for tid in _threads(pid):
        if thread_name(pid, tid) == HOT_PATH_THREAD_NAME:
            return tid
    return pid


def thread_priority(tid: int, hot_tid: int, priority: int) -> int:
    """The ``SCHED_FIFO`` priority of thread ``tid`` in a run at ``priority``: one step higher (at most 99) for the
    hot path ``hot_tid`` (:func:`hot_path_tid`), so it preempts the other threads of its process on their core."""
    return min(priority + 1, 99) if tid == hot_tid else priority


def set_fifo(pid: int, priority: int) -> str:
    """``SCHED_FIFO`` at ``priority`` for every thread of process ``pid``, the hot path one step higher
    (:func:`thread_priority`); '' or the error (e.g. not permitted)."""
    if not hasattr(os, "SCHED_FIFO"):
        return "SCHED_FIFO is not available on this system"
    errors = []
    hot = hot_path_tid(pid)
    for tid in _threads(pid):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(thread_priority(tid, hot, priority)))
        except OSError as exc:
            if Path(f"/proc/{pid}").exists():
                errors.append(f"pid {pid} thread {tid}: {exc.strerror}")
    return "; ".join(errors)


def apply(plan: AffinityPlan, plant_pids: list[int], controller_pids: list[int], realtime: bool = False) -> None:
    """Pin the plant's and the controller's processes (again after start-up: threads made since then), and give
    them real-time scheduling when requested."""
    if realtime and plan.realtime_priority > 0:
        for pid in (*plant_pids, *controller_pids):
            err = set_fifo(pid, plan.realtime_priority)
            if err and err not in plan.realtime_errors:
                plan.realtime_errors.append(err)
    if not plan.enabled:
        return
    for pids, cores in ((plant_pids, plan.plant), (controller_pids, plan.controller)):
        for pid in pids:
            err = pin(pid, cores)
            if err and err not in plan.errors:
                plan.errors.append(err)


#: The PM QoS device of Linux: while a process holds it open with a value written, no core sleeps deeper than that.
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


class CpuLatencyRequest:
    """A CPU wake-up latency request (Linux PM QoS, ``/dev/cpu_dma_latency``), held while the object is open: with
    0 us an idle core polls instead of halting.  Standard practice on real-time control PCs (``cyclictest`` does
    the same); it costs power, not CPU time of the run's processes.  :meth:`open` never raises."""

    def __init__(self, latency_us: int = 0, device: str = CPU_LATENCY_DEVICE) -> None:
        self.latency_us = int(latency_us)
        self.device = device
        self._fd: int | None = None
        self.error = ""

    def open(self) -> bool:
        """Make the request; True when it holds ('' :attr:`error`), else the reason is in :attr:`error`."""
        if self._fd is not None:
            return True
        try:
            fd = os.open(self.device, os.O_WRONLY)
        except OSError as exc:
            self.error = f"{self.device}: {exc.strerror}"
            return False
        try:
            os.write(fd, struct.pack("i", self.latency_us))
        except OSError as exc:
            os.close(fd)
            self.error = f"{self.device}: {exc.strerror}"
            return False
        self._fd, self.error = fd, ""
        return True

    @property
    def held(self) -> bool:
        """The request is in force."""
        return self._fd is not None

    def close(self) -> None:
        """End the request (the kernel drops it when the file is closed)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def to_dict(self) -> dict[str, Any]:
        """``run.cpu_affinity.cpu_latency`` of the JSON summary."""
        return {"device": self.device, "latency_us": self.latency_us, "applied": self.held,
                "error": self.error or None}
