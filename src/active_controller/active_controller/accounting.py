"""The controller's own accounting (ROS-free): latency histogram, CPU share, summary keys.

Latency is the time from the sensor callback's entry to the command's publication (s in, us out).  It goes
into a fixed histogram of 1 us bins (the run's percentiles, no allocation per sample) and a ring of the last
``RING`` samples (the status topic's recent figures).  The summary file has the keys :data:`SUMMARY_KEYS`
(written by :func:`hybrid_common.atomic_files.write_json_atomically`).
"""

from __future__ import annotations

import math
import time

import numpy as np

#: Keys of the controller summary file (``summary_file`` parameter).
SUMMARY_KEYS = ("node", "design_id", "run_id", "samples", "commands", "valid", "latency_us", "cpu_percent",
                "cpu_window_s",
                "faults", "stale_episodes", "saturated_samples", "state_resets", "rejected_K", "internal_errors",
                "repeats_answered",
                "sample_rate", "measured_rate", "monitor_rate", "mode", "armed_at_input", "disarmed_at_input",
                "passive_emulation", "plausibility", "status_published")
#: Latency histogram range (1 us bins; the last bin collects everything from HIST_US on).
HIST_US = 100_000
#: Samples kept for the recent figures of the status topic.
RING = 5000


class Accounting:
    """Latency and CPU accounting of the sensor callback."""

    def __init__(self) -> None:
        self.hist = np.zeros(HIST_US + 1, dtype=np.int64)
        self.ring = np.zeros(RING)
        self.n = 0
        self.max_s = 0.0
        self.commands = 0
        self._cpu0: float | None = None
        self._wall0: float | None = None

    def start_window(self) -> None:
        """Open the CPU window (at the first sample): process CPU time over wall time from here on."""
        if self._cpu0 is None:
            self._cpu0, self._wall0 = time.process_time(), time.monotonic()

    def record(self, latency_s: float) -> None:
        """One sample's latency (s)."""
        us = int(latency_s * 1e6)
        self.hist[us if us < HIST_US else HIST_US] += 1
        self.ring[self.n % RING] = latency_s
        self.n += 1
        if latency_s > self.max_s:
            self.max_s = latency_s

    def percentiles_us(self) -> dict[str, float]:
        """``{p50, p99, max}`` over the whole run (us; bin centres of the 1 us histogram, exact max)."""
        total = int(self.hist.sum())
        if total == 0:
            return {"p50": math.nan, "p99": math.nan, "max": math.nan}
        cum = np.cumsum(self.hist)
        out = {f"p{q}": float(np.searchsorted(cum, q / 100.0 * total) + 0.5) for q in (50, 99)}
        out["max"] = self.max_s * 1e6
        return out

    def recent_us(self) -> dict[str, float] | None:
        """``{p50, p99, max, samples}`` over the last ``RING`` samples (us), None before the first."""
        if self.n == 0:
            return None
        lat = self.ring[:min(self.n, RING)] * 1e6
        p50, p99 = np.percentile(lat, (50, 99))  # one call: one partition of the ring for both
        return {"p50": float(p50), "p99": float(p99), "max": float(lat.max()), "samples": float(len(lat))}

    def cpu(self) -> tuple[float, float]:
        """``(cpu percent of one core, window s)`` since :meth:`start_window` (NaN, 0 before it)."""
        if self._cpu0 is None or self._wall0 is None:
            return math.nan, 0.0
        wall = time.monotonic() - self._wall0
        return (100.0 * (time.process_time() - self._cpu0) / wall if wall > 0 else math.nan), wall
