"""The plant-side command watchdog (ROS-free), shared by ``structure_sim``, ``testbed_bridge`` and ``fake-daq``.

Time is counted in **plant samples**, where the force is applied.  The watchdog looks at the samples since the
last *accepted* command was received: over a sample more than ``timeout_samples = floor(command_timeout / dt)``
after it (default ``command_timeout``: 3 sample periods, but at least 100 ms, so that the scheduling jitter of a
loaded non-real-time OS is not a safety event; 50 samples at 500 Hz; a real testbed may set it lower), the
watchdog is *timed out*: the applied force is the held force times a factor that ramps linearly to zero over
``ramp_time`` (``0``: zero at once) and stays zero until a command is accepted again.  Each such stretch is one
*episode* (counted; the nodes log its start once).  Before the first command the held force is zero anyway: no
episode.  A command is accepted only if it answers one of the last ``window_samples = max(64,
timeout_samples)`` samples (an older or unknown one is *stale*: replayed, or hopelessly late); how late the
accepted ones are is the real-time accounting's business (:mod:`structure_sim.plant_record`), not the
watchdog's.  Counting in samples makes the watchdog independent of wall time, so a lock-step run whose commands
all arrive is never touched by it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: ``command_timeout`` = 0 stands for ``max(DEFAULT_TIMEOUT_PERIODS * dt, DEFAULT_TIMEOUT_MIN_S)``.
DEFAULT_TIMEOUT_PERIODS = 3
DEFAULT_TIMEOUT_MIN_S = 0.1
#: A command answering a sample older than ``max(MIN_WINDOW_SAMPLES, timeout_samples)`` is stale.
MIN_WINDOW_SAMPLES = 64


@dataclass
class WatchdogCounters:
    """``episodes`` (timed-out stretches), ``samples_zero_force`` (samples at zero force in an episode) and
    ``samples_ramp`` (samples on the ramp, force scaled down but not zero)."""

    episodes: int = 0
    samples_zero_force: int = 0
    samples_ramp: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"episodes": self.episodes, "samples_zero_force": self.samples_zero_force,
                "samples_ramp": self.samples_ramp}


class CommandWatchdog:
    """``dt``: sample period (s); ``command_timeout`` (s, 0 = the default, else at least one period); ``ramp_time`` (s,
    >= 0).  Raises ``ValueError`` naming the parameter when out of range."""

    def __init__(self, dt: float, command_timeout: float = 0.0, ramp_time: float = 0.0) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: must be > 0 s, got {dt!r}")
        timeout = (max(DEFAULT_TIMEOUT_PERIODS * dt, DEFAULT_TIMEOUT_MIN_S) if command_timeout == 0
                   else float(command_timeout))
        if not (math.isfinite(timeout) and timeout >= dt * (1 - 1e-9)):
            raise ValueError(f"command_timeout: must be at least one sample period ({dt:g} s) or 0 "
                             f"(the default), got {command_timeout!r}")
        if not (math.isfinite(ramp_time) and ramp_time >= 0):
            raise ValueError(f"ramp_time: must be >= 0 s, got {ramp_time!r}")
        self.dt = float(dt)
        self.timeout = timeout
        self.ramp_time = float(ramp_time)
        self.timeout_samples = int(math.floor(timeout / dt + 1e-9))
        self.window_samples = max(MIN_WINDOW_SAMPLES, self.timeout_samples)
        self.counters = WatchdogCounters()
        self.active = False
        self._steps = 0

    def accepts(self, age_samples: int) -> bool:
        """Whether a command answering the sample ``age_samples`` ago may be applied (else it is stale)."""
        return 0 <= age_samples <= self.window_samples

    def factor(self, since_samples: int | None) -> float:
        """Scale (0..1) of the held force over the current sample.

        ``since_samples``: current sample index minus the sample during which the last accepted command was
        received; ``None`` when none was (zero force held; an open episode stays open).
        """
        timed_out = (since_samples is not None and since_samples > self.timeout_samples) or (
            self.active and since_samples is None)
        if not timed_out:
            self.active = False
            return 1.0
        if not self.active:
            self.active = True
            self._steps = 0
            self.counters.episodes += 1
        else:
            self._steps += 1
        f = max(0.0, 1.0 - (self._steps + 1) * self.dt / self.ramp_time) if self.ramp_time > 0 else 0.0
        if f == 0.0:
            self.counters.samples_zero_force += 1
        else:
            self.counters.samples_ramp += 1
        return f

    def describe(self) -> str:
        """One line for the start-up log."""
        ramp = f"ramp {self.ramp_time:g} s" if self.ramp_time > 0 else "no ramp"
        return (f"command watchdog: zero force after {self.timeout:g} s ({self.timeout_samples} samples) without "
                f"a new command, {ramp}; commands answering a sample older than {self.window_samples} samples "
                "are stale")
