"""Benchmark: this machine's own timing floor for a free-running loop (a Python ``cyclictest``).

A free-running testbed can be on time only as often as its operating system wakes a thread on time.  This runs,
at once, one bare loop per hot-path core (as the testbed pins the DAQ and the control host), each sleeping to its
next period boundary (``t0 + k T``) and recording how late it woke; with the testbed's real-time settings
(``SCHED_FIFO`` 50, one core each, ``/dev/cpu_dma_latency`` = 0 us) and without them, side by side.  Nothing is
computed in the loop: a period that wakes more than one period late would have missed its deadline whatever the
software did.  Settings the OS does not permit are reported and skipped.

Usage: ``.venv/bin/python benchmarks/bench_wake_jitter.py [--rate 1000] [--seconds 20]``.  Prints figures; not a
test.  Machine load from other processes shows up in the numbers.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import struct
import sys
import time

import numpy as np


def loop(core: int, realtime: bool, rate: float, seconds: float, out: mp.Queue) -> None:
    """One bare loop at ``rate`` Hz for ``seconds`` s; puts ``(core, lateness_us array, notes)`` on ``out``."""
    notes = []
    if realtime:
        try:
            os.sched_setaffinity(0, [core])
        except OSError as exc:
            notes.append(f"affinity: {exc.strerror}")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        except (OSError, AttributeError) as exc:
            notes.append(f"SCHED_FIFO: {getattr(exc, 'strerror', exc)}")
    period, n = 1.0 / rate, int(rate * seconds)
    late = np.zeros(n)
    t0 = time.monotonic() + 0.1
    for k in range(n):
        due = t0 + (k + 1) * period
        left = due - time.monotonic()
        if left > 0:
            time.sleep(left)
        late[k] = time.monotonic() - due
    out.put((core, late * 1e6, notes))


def run(realtime: bool, rate: float, seconds: float, cores: list[int]) -> list[tuple[int, np.ndarray, list[str]]]:
    """The loops on ``cores`` at once (with the wake-up latency request held when ``realtime``)."""
    fd, notes = None, []
    if realtime:
        try:
            fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
            os.write(fd, struct.pack("i", 0))
        except OSError as exc:
            notes.append(f"/dev/cpu_dma_latency: {exc.strerror}")
    q: mp.Queue = mp.Queue()
    procs = [mp.Process(target=loop, args=(c, realtime, rate, seconds, q)) for c in cores]
    for p in procs:
        p.start()
    results = [q.get() for _ in procs]
    for p in procs:
        p.join()
    if fd is not None:
        os.close(fd)
    return [(c, late, notes + n) for c, late, n in sorted(results, key=lambda r: r[0])]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="loop rate (Hz)")
    ap.add_argument("--seconds", type=float, default=20.0, help="duration of each run (s)")
    args = ap.parse_args()
    cores = sorted(os.sched_getaffinity(0))[:2]
    period_us = 1e6 / args.rate
    print(f"{len(cores)} loop(s) at {args.rate:g} Hz for {args.seconds:g} s, one per core {cores}; lateness of each "
          "wake-up after its period boundary (us)")
    print(f"{'settings':22s} {'core':>4s} {'p50':>6s} {'p99':>7s} {'p99.9':>8s} {'max':>8s} "
          f"{'> 1 period':>10s} {'on time':>8s}")
    for realtime in (False, True):
        for core, late, notes in run(realtime, args.rate, args.seconds, cores):
            q = np.percentile(late, [50, 99, 99.9])
            missed = int((late > period_us).sum())
            label = "FIFO 50 + pin + 0 us" if realtime else "default"
            print(f"{label:22s} {core:4d} {q[0]:6.0f} {q[1]:7.0f} {q[2]:8.0f} {late.max():8.0f} {missed:10d} "
                  f"{100.0 * (1 - missed / late.size):7.3f}%" + (f"  ({'; '.join(notes)})" if notes else ""),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
