"""Sensors that stop telling the truth: stuck channels, a frozen stream, sign or scale faults (ROS-free).

Three detectors run on every sample that passed the other checks (parsed, finite, stamps in order, plausible);
each answers with a fault kind (zero force, counted) and a detail naming the signal:

* ``stuck_channel``: a signal has not changed by more than its noise floor for ``stuck_time`` s while the structure
  moves (another signal changed by more than its motion threshold within the same ``stuck_time``).  Detected at the
  first sample ``stuck_time`` s after the channel's last change; clears when the channel changes again.
* ``frozen_sensors``: no signal changed by more than its noise floor for ``frozen_time`` s while frames keep
  coming, and the freeze is physically impossible: it began while the structure moved (a signal changed by more
  than its motion threshold within ``frozen_time`` s before the last change) or a velocity signal reads beyond its
  motion threshold (a structure cannot hold a nonzero velocity).  A structure at rest (no motion before the last
  change, zero velocity) is not a fault.  Detected at the first sample ``frozen_time`` s after the last change;
  clears when a signal changes again.
* ``inconsistent_sensors``: for every floor whose displacement *and* velocity are measured, the change of the
  displacement over the last ``consistency_window`` s, ``dx``, is compared with the trapezoidal integral of the
  velocity over the same samples, ``dv``: ``|dx - dv| > tolerance * max(|dx|, |dv|) + allowance`` (the allowance
  covers the sensor noise and the floor's noise floor) is a fault.  A sign flip gives ``|dx - dv| = 2 |dx|``, a
  scale error ``a`` gives ``|1 - a| / max(1, |a|)`` of the larger change: both caught once the floor moves by more
  than ``allowance / (2 - tolerance)`` and ``CONSISTENCY_MIN_FRACTION`` of its plausibility limit within the
  window.  Detected at most ``consistency_window`` s after the
  fault begins (the window then holds only faulty samples); a floor is judged only while both its channels changed
  beyond their noise floor within the last 2.5 sample periods, and for a whole window since (a channel that repeats
  its value is the stuck and frozen checks' case, and a window over a freeze is no evidence of a sign fault);
  latched (a sign or gain error does not heal by itself) until :meth:`SensorTruth.reset` (a new stream after stale
  sensors, or new settings).

Thresholds (model units, m or m/s): ``noise_floor_i = max(noise_sigmas * sensor_noise, resolution * limit_i)`` with
``limit_i`` the signal's plausibility limit (so a noise-free model still has a floor far below any real motion),
``motion_i = motion_factor * noise_floor_i``.  Times are stamp times (s).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

FAULT_STUCK_CHANNEL = "stuck_channel"
FAULT_FROZEN_SENSORS = "frozen_sensors"
FAULT_INCONSISTENT_SENSORS = "inconsistent_sensors"
#: The sensor-truth fault kinds (keys of the controller's counts).
TRUTH_FAULTS = (FAULT_STUCK_CHANNEL, FAULT_FROZEN_SENSORS, FAULT_INCONSISTENT_SENSORS)
#: A consistency window is judged only when the displacement or the integrated velocity changed by more than this
#: fraction of the displacement's plausibility limit (about a sixth of the expected peak at the design PGA: real
#: sensors' noise and bias, which the model does not know of, stay well inside the tolerance of such a change).
CONSISTENCY_MIN_FRACTION = 0.05


@dataclass(frozen=True)
class TruthSettings:
    """Settings of :class:`SensorTruth` (times in s; a time of 0 turns that detector off).

    ``noise_floor`` and ``motion`` are per signal (model sensor order, model units); ``pairs`` the
    ``(displacement index, velocity index, floor)`` of every floor with both measured; ``noise`` the sensor noise
    standard deviation (model units) the consistency allowance covers; ``period`` the sample period (s): the
    velocity is integrated on the sample clock (``period`` times the whole number of periods between two stamps),
    so stamp jitter and bursts of late samples do not look like a scale fault; ``min_change`` per pair the
    displacement change (model units) below which a window is not judged (``CONSISTENCY_MIN_FRACTION`` of the
    displacement's plausibility limit: sensor noise the model does not know of, at rest, is no sign fault).
    """

    names: tuple[str, ...]
    noise_floor: np.ndarray
    motion: np.ndarray
    is_velocity: np.ndarray
    pairs: tuple[tuple[int, int, int], ...]
    stuck_time: float
    frozen_time: float
    consistency_window: float
    consistency_tolerance: float
    period: float
    noise: float = 0.0
    min_change: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def describe(self) -> str:
        """One line for the start-up log and the status."""
        parts = [f"stuck_time {self.stuck_time:g} s" if self.stuck_time else "stuck check off",
                 f"frozen_time {self.frozen_time:g} s" if self.frozen_time else "frozen check off"]
        if self.consistency_window and self.pairs:
            parts.append(f"displacement/velocity consistency on floors {[f for _, _, f in self.pairs]} over "
                         f"{self.consistency_window:g} s (tolerance {self.consistency_tolerance:g})")
        else:
            parts.append("consistency check off" + ("" if self.pairs else " (no floor has both measured)"))
        return "; ".join(parts)


def truth_settings(names: Sequence[str], quantities: Sequence[str], floors: Sequence[int], limits: np.ndarray,
                   sensor_noise: float, stuck_time: float, frozen_time: float, consistency_window: float,
                   consistency_tolerance: float, period: float, noise_sigmas: float = 1.0,
                   resolution: float = 1e-6, motion_factor: float = 10.0,
                   min_fraction: float | None = None) -> TruthSettings:
    """Settings for sensors ``names`` (``quantities`` 'position' / 'velocity', ``floors`` 1-based) with
    plausibility ``limits`` (model units) at sample ``period`` (s) by the rules of the module docstring.  Raises
    ``ValueError`` naming the parameter for a negative time or a tolerance outside (0, 1)."""
    for name, v in (("stuck_time", stuck_time), ("frozen_time", frozen_time),
                    ("consistency_window", consistency_window)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: must be a finite number >= 0 s (0 = off), got {v!r}")
    if not (0.0 < consistency_tolerance < 1.0):
        raise ValueError(f"consistency_tolerance: must be in (0, 1), got {consistency_tolerance!r}")
    limits = np.asarray(limits, dtype=float)
    floor = np.maximum(noise_sigmas * float(sensor_noise), resolution * limits)
    pos = {f: i for i, (q, f) in enumerate(zip(quantities, floors)) if q == "position"}
    pairs = tuple((pos[f], i, f) for i, (q, f) in enumerate(zip(quantities, floors)) if q == "velocity" and f in pos)
    return TruthSettings(tuple(names), floor, motion_factor * floor,
                         np.array([q == "velocity" for q in quantities]), pairs, float(stuck_time),
                         float(frozen_time), float(consistency_window), float(consistency_tolerance),
                         float(period), float(sensor_noise),
                         np.array([(CONSISTENCY_MIN_FRACTION if min_fraction is None else min_fraction) * limits[ix]
                                   for ix, _, _ in pairs]))


class SensorTruth:
    """The three detectors of the module docstring over one stream of samples (model sensor order).

    The state is kept in Python floats and lists, not arrays: a sample costs a few microseconds for a lab
    building (8 signals), where the same work in small NumPy operations (one to three microseconds each, whatever
    the size) cost 50-60 us, on the path that answers the sample.  The consistency window is a deque of the
    samples' running integrals, so a sample adds one entry and drops the ones that left the window (O(1)
    amortised), and a window is judged in full only when its displacement and integrated velocity differ by more
    than the allowance (the fault's necessary condition).
    """

    def __init__(self, settings: TruthSettings) -> None:
        self.settings = settings
        self.reset()

    @property
    def settings(self) -> TruthSettings:
        """The settings in force; setting new ones (same ``pairs``) keeps what the detectors saw."""
        return self._settings

    @settings.setter
    def settings(self, settings: TruthSettings) -> None:
        s = settings
        self._settings = s
        self._n = len(s.names)
        self._floor = [float(v) for v in s.noise_floor]
        self._motion = [float(v) for v in s.motion]
        self._velocity = [i for i, q in enumerate(s.is_velocity) if q]
        self._ix = [ix for ix, _, _ in s.pairs]
        self._iv = [iv for _, iv, _ in s.pairs]
        self._check_consistency = bool(s.consistency_window and s.pairs)
        # the noise-floor part of each floor's allowance (constant; the rest depends on the window's span)
        self._floor_allowance = [2.0 * self._floor[ix] for ix in self._ix]
        self._min_change = [float(v) for v in s.min_change] if len(s.min_change) else [0.0] * len(s.pairs)
        self._eps = 1e-6 * s.period  # stamps and the sample clock are sums of periods: round-off

    def reset(self) -> None:
        """Forget the stream (a new one starts: after stale sensors, a restart or new settings)."""
        n, m = self._n, len(self._ix)
        self._ref = [0.0] * n
        self._motion_ref = [0.0] * n
        self._t_change = [-math.inf] * n
        self._t_motion = [-math.inf] * n
        self._last_change = -math.inf  # the last stamp at which any signal changed beyond its noise floor (s)
        self._last_motion = -math.inf  # ... beyond its motion threshold (s)
        self._started = False
        self._t_prev = 0.0
        self._clock = 0.0  # the sample clock of the consistency check (s)
        self._v_prev = [0.0] * m
        self._integral = [0.0] * m
        self._path = [0.0] * m  # integral of |velocity| (m)
        self._live_since = [0.0] * m  # sample clock since which both channels change (s)
        # (sample clock s, displacements, velocity integrals, |velocity| integrals)
        self._hist: deque[tuple[float, list[float], list[float], list[float]]] = deque()
        self.latched: tuple[str, str] | None = None

    def update(self, y: np.ndarray, t: float) -> tuple[str, str] | None:
        """Feed sample ``y`` (model units) stamped ``t`` (s, increasing); ``None`` or ``(fault kind, detail)``."""
        yl: list[float] = y.tolist()
        if self._started and t < self._t_prev:  # stamps went back: a new stream (plant or DAQ restart)
            self.reset()
        if not self._started:
            self._started = True
            self._ref = yl[:]
            self._motion_ref = yl[:]
            self._t_change = [t] * self._n
            self._last_change = t
            self._t_prev = t
            self._v_prev = [yl[iv] for iv in self._iv]
            self._push_history(yl)
            return self.latched
        ref, mref, floor, motion = self._ref, self._motion_ref, self._floor, self._motion
        t_change, t_motion = self._t_change, self._t_motion
        for i in range(self._n):
            yi = yl[i]
            if abs(yi - ref[i]) > floor[i]:
                ref[i] = yi
                t_change[i] = t
                self._last_change = t
            if abs(yi - mref[i]) > motion[i]:
                mref[i] = yi
                t_motion[i] = t
                self._last_motion = t
        oldest_change = min(t_change)
        bad = self._consistency(yl, t, oldest_change) if self._check_consistency else None
        self._t_prev = t
        if bad is not None and self.latched is None:
            self.latched = bad
        if self.latched is not None:
            return self.latched
        return self._frozen(yl, t) or self._stuck(t, oldest_change)

    def _frozen(self, yl: list[float], t: float) -> tuple[str, str] | None:
        s = self.settings
        if not s.frozen_time:
            return None
        last_change = self._last_change
        if t - last_change < s.frozen_time - self._eps:
            return None
        moving_before = self._last_motion >= last_change - s.frozen_time
        moving = [i for i in self._velocity if abs(yl[i]) > self._motion[i]]
        if not (moving_before or moving):
            return None
        why = ("the structure was moving when they stopped" if moving_before else
               f"{s.names[moving[0]]} reads {yl[moving[0]]:.6g} (a velocity cannot stay nonzero)")
        return FAULT_FROZEN_SENSORS, (f"no signal changed beyond its noise floor for {t - last_change:.3f} s "
                                      f"(frozen_time {s.frozen_time:g} s) while frames keep coming; {why}")

    def _stuck(self, t: float, oldest_change: float) -> tuple[str, str] | None:
        s = self.settings
        stuck_time = s.stuck_time
        if not stuck_time or t - oldest_change < stuck_time - self._eps:
            return None
        t_change, t_motion = self._t_change, self._t_motion
        moving = [j for j in range(self._n) if t - t_motion[j] <= stuck_time]
        for i in range(self._n):
            if t - t_change[i] < stuck_time - self._eps:
                continue
            others = [j for j in moving if j != i]
            if others:
                j = others[0]
                return FAULT_STUCK_CHANNEL, (f"{s.names[i]} has not changed beyond its noise floor "
                                             f"{s.noise_floor[i]:.3g} for {t - t_change[i]:.3f} s (stuck_time "
                                             f"{stuck_time:g} s) while {s.names[j]} moves")
        return None

    def _push_history(self, yl: list[float]) -> None:
        """Keep the samples of the last ``consistency_window`` s of the sample clock (the oldest at least that old)."""
        if not self._check_consistency:
            return
        hist = self._hist
        t = self._clock
        hist.append((t, [yl[ix] for ix in self._ix], self._integral[:], self._path[:]))
        window = self.settings.consistency_window
        while len(hist) > 2 and t - hist[1][0] >= window:
            hist.popleft()

    def _consistency(self, yl: list[float], t: float, oldest_change: float) -> tuple[str, str] | None:
        s = self.settings
        period = s.period
        dt = period * max(1.0, round((t - self._t_prev) / period))
        self._clock += dt
        half = 0.5 * dt
        integral, path, v_prev = self._integral, self._path, self._v_prev
        for k, iv in enumerate(self._iv):
            v, vp = yl[iv], v_prev[k]
            integral[k] += half * (v + vp)
            path[k] += half * (abs(v) + abs(vp))
            v_prev[k] = v
        self._push_history(yl)
        live_for = 2.5 * period
        if t - oldest_change > live_for:  # some signal repeats its value: is a pair's channel among them?
            t_change = self._t_change
            for k, (ix, iv) in enumerate(zip(self._ix, self._iv)):
                if not (t - t_change[ix] <= live_for and t - t_change[iv] <= live_for):
                    self._live_since[k] = self._clock
        t0, x0, c0, path0 = self._hist[0]
        span = self._clock - t0
        if span < s.consistency_window:
            return None
        noise_allowance = 4.0 * (math.sqrt(2.0) * s.noise + s.noise * span / math.sqrt(len(self._hist)))
        x_now = self._hist[-1][1]
        worst, worst_k = 0.0, -1
        for k in range(len(self._ix)):
            dx = x_now[k] - x0[k]
            dv = integral[k] - c0[k]
            miss = abs(dx - dv)
            allowance = noise_allowance + self._floor_allowance[k]
            if miss <= allowance:  # the fault's necessary condition (the tolerance term is >= 0)
                continue
            # a channel that repeats its value is judged by the stuck and frozen checks; a floor is judged again once
            # a whole window lies after its channels changed again (a window over a freeze is no evidence of a sign
            # fault); too little motion is not judged
            if t - self._t_change[self._ix[k]] > live_for or t - self._t_change[self._iv[k]] > live_for:
                continue
            if t0 < self._live_since[k] - 1e-6 * period or max(abs(dx), abs(dv)) <= self._min_change[k]:
                continue
            scale = max(abs(dx), abs(dv), path[k] - path0[k])
            excess = miss - (s.consistency_tolerance * scale + allowance)
            if excess > 0 and (worst_k < 0 or excess > worst):
                worst, worst_k = excess, k
        if worst_k < 0:
            return None
        k = worst_k
        dx, dv = x_now[k] - x0[k], integral[k] - c0[k]
        ix, iv, floor = s.pairs[k]
        ratio = dv / dx if dx else math.inf
        return FAULT_INCONSISTENT_SENSORS, (
            f"floor {floor}: {s.names[ix]} changed by {dx:.6g} in {span:.3f} s but the integral of {s.names[iv]} "
            f"is {dv:.6g} (ratio {ratio:.3g}; a sign or scale fault of one of them; tolerance "
            f"{s.consistency_tolerance:g})")
