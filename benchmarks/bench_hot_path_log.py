"""Benchmark: what one log line costs the thread that answers the samples, rclpy's logger against the hot path's
:class:`hybrid_common.deferred_log.DeferredLog`.

rclpy's logger finds its caller (``inspect.getframeinfo``: the source lines read, every path component resolved)
before it decides anything, so a throttled call that writes nothing costs as much as one that does.  Printed per
way: the median and p99 cost of one call (us) over ``--calls`` calls, throttled (nothing written) and, for the
deferred log, the cost of writing its lines later (:meth:`~hybrid_common.deferred_log.DeferredLog.flush`, off the
hot path) to an rclpy logger below its level.

Usage: ``.venv/bin/python benchmarks/bench_hot_path_log.py [--calls 2000]``.  Prints figures; not a test.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import rclpy.logging
from hybrid_common.deferred_log import DeferredLog


def per_call(fn, calls: int) -> np.ndarray:  # noqa: ANN001
    out = np.zeros(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    logger = rclpy.logging.get_logger("bench_hot_path_log")
    logger.set_level(rclpy.logging.LoggingSeverity.ERROR)
    deferred = DeferredLog(logger, lines=args.calls + 1)
    rows = {
        "rclpy, throttled (writes nothing)": per_call(lambda: logger.error("e", throttle_duration_sec=3600.0),
                                                      args.calls),
        "rclpy, below its level": per_call(lambda: logger.info("i"), args.calls),
        "deferred, throttled": per_call(lambda: deferred.error("e", throttle_duration_sec=3600.0), args.calls),
        "deferred, queued": per_call(lambda: deferred.info("i"), args.calls),
    }
    t0 = time.perf_counter()
    deferred.flush()
    flush_us = (time.perf_counter() - t0) * 1e6
    print(f"one log call on the hot path, {args.calls} calls (us):")
    for name, us in rows.items():
        print(f"  {name:36s} p50 {np.median(us):8.2f}  p99 {np.percentile(us, 99):8.2f}")
    print(f"  deferred flush of {args.calls} queued lines to an rclpy logger below its level, off the hot path: "
          f"{flush_us / args.calls:.2f} us per line")
    return 0


if __name__ == "__main__":
    sys.exit(main())
