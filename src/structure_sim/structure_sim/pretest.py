"""Pre-test checks and the tare of a DAQ-mode run (ROS-free).

Before a single force is commanded the bridge watches the DAQ at rest for ``check_s`` seconds (the *check*
phase), then measures the sensor offsets over ``tare_s`` seconds (the *tare* phase); every frame of both is
answered with zero force.  Each check is a :class:`Check` ``{name, value, limit, ok}`` with ``ok = value <=
limit`` (``value`` None: it could not be measured, not ok) and a ``reason`` when it fails:

* ``frame_rate``: ``|f / sample_rate - 1|`` with ``f`` the frame rate the control PC measured (the inverse slope
  of a Theil-Sen line -- the median of the pairwise slopes -- through the arrival times over the sample index:
  a burst of frames delayed by the network or the OS and then caught up does not tilt it, a DAQ running at
  another rate does), limit :data:`RATE_TOLERANCE` (0.5 %);
* ``frame_gap``: sample indices missing in the check phase (lost frames), limit 0;
* ``channel_count``: frames refused for another channel count than the channel map's, limit 0;
* ``finite``: frames refused for a non-finite value or timestamp, limit 0;
* ``alive``: the controller's inputs (the model's sensors) constant over the check phase, limit 0 (the ground and
  true-response channels of a simulated DAQ are noise-free, constant at rest: not checked);
* ``saturated``: channels at or beyond their ``range`` (the channel map's full scale, raw units), limit 0;
* ``noise_floor``: the largest ratio of a channel's standard deviation at rest to its tare limit, limit 1 (the
  noise floor per channel is reported as ``noise_floor``);
* ``tare``: the largest ratio of a channel's offset (mean over the tare phase) to its tare limit, limit 1;
* ``round_trip``: p99 of the control PC's turnaround (a frame's arrival to its answer leaving, s) over the
  check phase, limit half a period;
* ``channel_map`` (checked before anything starts, :func:`channel_map_check`): the channel map fits the design's
  model (every sensor and actuator, no unknown signal, the units), limit 0 mismatches.

The tare limit of a channel is by its kind (:func:`signal_kind`): ``position``, ``velocity`` or ``acceleration``
(ground and floor accelerations), model units.  :class:`DaqSession` runs the phases frame by frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hybrid_common.contract import CONTROL_MODES, CONTROL_RUN_MODES

from .daq_channels import ChannelMap, ChannelMapError, load_channel_map

MODE_CHECK, MODE_TARE, MODE_ARMED, MODE_SAFE_HOLD, MODE_SHADOW, MODE_DISARMING = (
    CONTROL_MODES.index(m) for m in ("check", "tare", "armed", "safe_hold", "shadow", "disarming"))
#: The mode indices of the run phase (``hybrid_common.contract.CONTROL_RUN_MODES``).
RUN_MODES = tuple(CONTROL_MODES.index(m) for m in CONTROL_RUN_MODES)
#: Largest relative deviation of the measured frame rate from ``sample_rate``.
RATE_TOLERANCE = 0.005
#: Fewest frames the rate and noise checks need.
MIN_CHECK_FRAMES = 10
#: Frames (evenly spread over the check phase) the frame rate's Theil-Sen line is fitted through.
RATE_FIT_POINTS = 400
KINDS = ("position", "velocity", "acceleration")


@dataclass(frozen=True)
class Check:
    """One pre-test check: ``ok`` when ``value`` is measured and ``<= limit``; ``reason`` says why not."""

    name: str
    value: float | None
    limit: float
    ok: bool
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "value": self.value, "limit": self.limit, "ok": self.ok, "reason": self.reason}


def _check(name: str, value: float | None, limit: float, why: str) -> Check:
    ok = value is not None and math.isfinite(value) and value <= limit
    return Check(name, None if value is None else float(value), float(limit), bool(ok), "" if ok else why)


def signal_kind(name: str) -> str:
    """``position``, ``velocity`` or ``acceleration`` of a channel map signal name (``floor_1.position``,
    ``ground.acceleration``, ``response.floor_2.velocity``)."""
    kind = name.rsplit(".", 1)[-1]
    if kind not in KINDS:
        raise ValueError(f"{name}: not a position, velocity or acceleration signal")
    return kind


@dataclass(frozen=True)
class TareLimits:
    """The largest sensor offset the tare accepts, per kind of signal (model units: m, m/s, m/s^2 for SI)."""

    position: float
    velocity: float
    acceleration: float

    def of(self, name: str) -> float:
        return float(getattr(self, signal_kind(name)))


def import_check_libraries() -> None:
    """Import what the checks compute with (``scipy.stats``, about a second) now: a :class:`DaqSession` with the
    pre-test checks does so when it is made, at configure.  Imported at the end of the check phase it held the
    bridge's reader thread for as long, and the DAQ's frames of the tare phase overflowed the socket's buffer (279
    of 500 lost in a clean-clone suite).  The launcher, which imports this module for the channel-map check, does
    not pay for it."""
    import scipy.stats  # noqa: F401


def frame_rate_check(sample: np.ndarray, t_arrival: np.ndarray, sample_rate: float) -> Check:
    """``frame_rate`` from the arrival times (s) of the frames with DAQ sample indices ``sample``."""
    if sample.size < MIN_CHECK_FRAMES:
        return _check("frame_rate", None, RATE_TOLERANCE, f"only {sample.size} frames arrived in the check phase")
    from scipy.stats import theilslopes

    # at most RATE_FIT_POINTS frames, evenly spread over the phase (the pairwise slopes grow with the square)
    pick = np.unique(np.linspace(0, sample.size - 1, min(sample.size, RATE_FIT_POINTS)).round().astype(int))
    slope = float(theilslopes(t_arrival[pick] - t_arrival[0], sample[pick].astype(float) - sample[0])[0])
    rate = 1.0 / slope if slope > 0 else math.inf
    dev = abs(rate / sample_rate - 1.0)
    return _check("frame_rate", dev, RATE_TOLERANCE, f"the DAQ's frames arrive at {rate:.6g} Hz, not "
                                                     f"sample_rate {sample_rate:g} Hz")


def gap_check(sample: np.ndarray) -> Check:
    """``frame_gap``: sample indices missing between the first and the last frame of the check phase."""
    missing = 0 if sample.size == 0 else int(sample[-1] - sample[0] + 1 - np.unique(sample).size)
    return _check("frame_gap", missing, 0, f"{missing} frames missing in the check phase")


def count_check(refused: int, detail: str) -> Check:
    """``channel_count``: frames refused for their channel count."""
    return _check("channel_count", refused, 0, f"{refused} frames with another channel count than the channel "
                                               f"map's ({detail})")


def finite_check(refused: int) -> Check:
    """``finite``: frames refused for a non-finite value or timestamp."""
    return _check("finite", refused, 0, f"{refused} frames with a non-finite value or timestamp")


def alive_check(values: np.ndarray, names: list[str], required: list[str]) -> Check:
    """``alive``: which of the ``required`` channels (of ``values``' columns ``names``) never changed."""
    dead = [n for n in required if values.shape[0] < 2 or float(np.ptp(values[:, names.index(n)])) == 0.0]
    return _check("alive", len(dead), 0, f"constant over the check phase (dead): {', '.join(dead)}")


def saturation_check(cmap: ChannelMap, raw: np.ndarray) -> Check:
    """``saturated``: channels whose raw value reached an end of their ``range`` (raw frames ``(n, channels)``)."""
    sat = []
    for name, (lo, hi) in cmap.ranges.items():
        r = cmap.raw_of(name, raw)
        if r.size and (float(r.min()) <= lo or float(r.max()) >= hi):
            sat.append(name)
    return _check("saturated", len(sat), 0, f"at the end of their range: {', '.join(sat)}")


def noise_floor(values: np.ndarray, names: list[str]) -> dict[str, float]:
    """Per channel, the standard deviation at rest (model units)."""
    return {n: float(np.std(values[:, i])) if values.shape[0] else math.nan for i, n in enumerate(names)}


def noise_check(noise: dict[str, float], limits: TareLimits) -> Check:
    """``noise_floor``: the largest noise standard deviation over its channel's tare limit."""
    ratios = {n: s / limits.of(n) for n, s in noise.items()}
    worst = max(ratios, key=lambda n: ratios[n]) if ratios else ""
    value = ratios[worst] if worst else None
    return _check("noise_floor", value, 1.0, f"{worst}: noise {noise.get(worst, math.nan):.4g} at rest is beyond "
                                             f"its tare limit {limits.of(worst) if worst else math.nan:g}")


def tare_check(tare: dict[str, float], limits: TareLimits) -> Check:
    """``tare``: the largest offset over its channel's tare limit; names every channel beyond."""
    ratios = {n: abs(v) / limits.of(n) for n, v in tare.items()}
    beyond = [f"{n} {tare[n]:.4g} (limit {limits.of(n):g})" for n, r in ratios.items() if not r <= 1.0]
    value = max(ratios.values()) if ratios else None
    return _check("tare", value, 1.0, f"offsets beyond the tare limit: {', '.join(beyond)}")


def round_trip_check(t_arrival: np.ndarray, t_sent: np.ndarray, dt: float) -> Check:
    """``round_trip``: p99 of ``t_sent - t_arrival`` (s) of the answered frames, limit ``dt / 2``."""
    d = (t_sent - t_arrival)[np.isfinite(t_sent)]
    if d.size == 0:
        return _check("round_trip", None, 0.5 * dt, "no frame of the check phase was answered")
    p99 = float(np.percentile(d, 99))
    return _check("round_trip", p99, 0.5 * dt, f"answers leave {1e6 * p99:.0f} us after their frame (p99), more "
                                               f"than half a period ({5e5 * dt:.0f} us)")


def channel_map_check(path: str, model: Any, with_response: bool = True) -> tuple[Check, ChannelMap | None]:
    """``channel_map``: the channel map file (``''``: the model's default map) against the design's model."""
    try:
        cmap = load_channel_map(path, model, with_response=with_response)
    except ChannelMapError as exc:
        return _check("channel_map", 1, 0, f"{path or 'default map'}: {exc}"), None
    return _check("channel_map", 0, 0, ""), cmap


def refusal(checks: list[Check]) -> str:
    """The reason of the first failed check ('' when all passed)."""
    bad = [c for c in checks if not c.ok]
    return "" if not bad else f"pre-test check {bad[0].name} failed: {bad[0].reason}"


@dataclass
class PhaseFrames:
    """The frames of the check and tare phases, kept for the checks."""

    sample: list[int] = field(default_factory=list)
    t_arrival: list[float] = field(default_factory=list)
    raw: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)

    def add(self, sample: int, t_arrival: float, raw: np.ndarray, values: np.ndarray) -> None:
        self.sample.append(sample)
        self.t_arrival.append(t_arrival)
        self.raw.append(np.array(raw, dtype=float))
        self.values.append(np.array(values, dtype=float))

    def arrays(self, n_raw: int, n_values: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return (np.asarray(self.sample, dtype=np.int64), np.asarray(self.t_arrival, dtype=float),
                np.asarray(self.raw, dtype=float).reshape(-1, n_raw),
                np.asarray(self.values, dtype=float).reshape(-1, n_values))
