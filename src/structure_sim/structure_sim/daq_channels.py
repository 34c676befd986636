"""The DAQ channel map (ROS-free): DAQ channel indices <-> the contract's signal names, with
``physical = scale * raw + offset`` per channel (:class:`ChannelMap`, :func:`load_channel_map`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike

from .daq_codec import MAX_CHANNELS


class ChannelMapError(ValueError):
    """A channel map is invalid for the model; the message names the entry."""


GROUND = "ground.acceleration"
RESPONSE_QUANTITIES = ("position", "velocity", "acceleration")


@dataclass(frozen=True)
class Channel:
    """One DAQ channel: ``physical = scale * raw + offset`` (physical in the model's units); ``range``: the
    channel's full scale ``(lo, hi)`` in raw DAQ units (a value there is saturated), ``None`` = not given."""

    channel: int
    signal: str
    scale: float = 1.0
    offset: float = 0.0
    range: tuple[float, float] | None = None


def response_names(n_floors: int) -> list[str]:
    """Response channel names ``response.floor_<i>.<position|velocity|acceleration>``, quantity-major."""
    return [f"response.floor_{i}.{q}" for q in RESPONSE_QUANTITIES for i in range(1, n_floors + 1)]


@dataclass(frozen=True)
class SensorSample:
    """A sensor frame in physical units: ``y`` (model sensor order), ``ground`` (``a_g``) and, if mapped,
    the true response ``q``, ``qdot``, ``abs_acc`` (floor 1 first)."""

    y: np.ndarray
    ground: float
    q: np.ndarray | None = None
    qdot: np.ndarray | None = None
    abs_acc: np.ndarray | None = None


class ChannelMap:
    """DAQ channel index <-> contract signal, for both frame types.

    Sensor frames must map every model sensor (``floor_<i>.position|velocity``) and ``ground.acceleration``;
    the response channels (:func:`response_names`) are optional, all or none.  Actuator frames must map every
    model actuator (``story_<i>.<tendon|brace>``, the story force in N).  Channels not mapped are ignored on
    receive and sent as 0.  ``sensor_channels`` / ``actuator_channels``: frame sizes (default max index + 1).
    """

    def __init__(self, model: Any, sensors: Sequence[Channel], actuators: Sequence[Channel],
                 sensor_channels: int | None = None, actuator_channels: int | None = None,
                 units: str | None = None) -> None:
        """``units``: the physical units the map scales to (``SI`` / ``normalised``); given, it must be the model's."""
        if units is not None and units != model.units:
            raise ChannelMapError(f"units: the channel map scales to {units!r} units, the model {model.name} is in "
                                  f"{model.units!r}")
        self.units = model.units if units is None else units
        self.model = model
        self.sensor_names = list(model.sensor_names)
        self.actuator_names = [a.name for a in model.actuators]
        self.n_floors = int(model.n_floors)
        self.sensors = tuple(sensors)
        self.actuators = tuple(actuators)
        self.n_sensor = self._size(self.sensors, sensor_channels, "sensor_frame")
        self.n_actuator = self._size(self.actuators, actuator_channels, "actuator_frame")
        by_sig = self._check(self.sensors, [*self.sensor_names, GROUND, *response_names(self.n_floors)],
                             "sensor_frame")
        missing = [s for s in [*self.sensor_names, GROUND] if s not in by_sig]
        if missing:
            raise ChannelMapError(f"sensor_frame: no channel for {missing}")
        resp = response_names(self.n_floors)
        have = [r for r in resp if r in by_sig]
        if have and len(have) != len(resp):
            raise ChannelMapError(f"sensor_frame: response channels must be all or none; missing "
                                  f"{[r for r in resp if r not in by_sig]}")
        self.has_response = bool(have)
        act = self._check(self.actuators, self.actuator_names, "actuator_frame")
        missing = [a for a in self.actuator_names if a not in act]
        if missing:
            raise ChannelMapError(f"actuator_frame: no channel for {missing}")
        # vectorised index/scale/offset arrays, in contract order
        order = [*self.sensor_names, GROUND, *(resp if self.has_response else [])]
        #: the physical sensor values' names, in the order of :meth:`physical`
        self.value_names = order
        #: per name of :attr:`value_names`, the channel's full scale (raw units), where the map gives one
        self.ranges: dict[str, tuple[float, float]] = {n: r for n in order if (r := by_sig[n].range) is not None}
        self._s_idx = np.array([by_sig[n].channel for n in order], dtype=int)
        self._s_scale = np.array([by_sig[n].scale for n in order])
        self._s_off = np.array([by_sig[n].offset for n in order])
        self._a_idx = np.array([act[n].channel for n in self.actuator_names], dtype=int)
        self._a_scale = np.array([act[n].scale for n in self.actuator_names])
        self._a_off = np.array([act[n].offset for n in self.actuator_names])

    @staticmethod
    def _size(chans: Sequence[Channel], n: int | None, where: str) -> int:
        top = max((c.channel for c in chans), default=-1) + 1
        if n is None:
            return top
        if not isinstance(n, int) or isinstance(n, bool) or not top <= n <= MAX_CHANNELS:
            raise ChannelMapError(f"{where}: channels must be an integer in [{top}, {MAX_CHANNELS}], got {n!r}")
        return n

    @staticmethod
    def _check(chans: Sequence[Channel], allowed: list[str], where: str) -> dict[str, Channel]:
        by_sig: dict[str, Channel] = {}
        used: set[int] = set()
        for c in chans:
            if c.signal not in allowed:
                raise ChannelMapError(f"{where}: unknown signal {c.signal!r}; allowed: {allowed}")
            if c.signal in by_sig:
                raise ChannelMapError(f"{where}: signal {c.signal!r} mapped twice")
            if c.channel in used:
                raise ChannelMapError(f"{where}: channel {c.channel} used twice")
            if not (math.isfinite(c.scale) and c.scale != 0 and math.isfinite(c.offset)):
                raise ChannelMapError(f"{where}: {c.signal}: scale must be finite and non-zero, offset finite "
                                      f"(got scale {c.scale!r}, offset {c.offset!r})")
            if c.range is not None and not (all(math.isfinite(v) for v in c.range) and c.range[0] < c.range[1]):
                raise ChannelMapError(f"{where}: {c.signal}: range must be [lo, hi] with finite lo < hi, got "
                                      f"{list(c.range)!r}")
            by_sig[c.signal] = c
            used.add(c.channel)
        return by_sig

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def default(cls, model: Any, with_response: bool = True) -> ChannelMap:
        """Sensors in model order, then ``ground.acceleration``, then (``with_response``) the response channels;
        actuators in model order; scale 1, offset 0 (the DAQ sends physical units)."""
        names = [*model.sensor_names, GROUND, *(response_names(model.n_floors) if with_response else [])]
        sensors = [Channel(i, n) for i, n in enumerate(names)]
        actuators = [Channel(i, a.name) for i, a in enumerate(model.actuators)]
        return cls(model, sensors, actuators)

    @classmethod
    def from_dict(cls, data: Any, model: Any) -> ChannelMap:
        """From the file format (see ``docs/daq_protocol.md``)."""
        if not isinstance(data, dict):
            raise ChannelMapError("channel map: expected a mapping with sensor_frame and actuator_frame")
        unknown = set(data) - {"sensor_frame", "actuator_frame", "units"}
        if unknown:
            raise ChannelMapError(f"channel map: unknown key(s) {sorted(unknown)}")
        units = data.get("units")
        if units is not None and not isinstance(units, str):
            raise ChannelMapError(f"units: expected SI or normalised, got {units!r}")

        def section(key: str) -> tuple[list[Channel], int | None]:
            sec = data.get(key)
            if sec is None:
                raise ChannelMapError(f"{key}: missing")
            if isinstance(sec, list):
                sec = {"map": sec}
            if not isinstance(sec, dict) or not isinstance(sec.get("map"), list):
                raise ChannelMapError(f"{key}: expected a list of channels or {{channels: n, map: [...]}}")
            out = []
            for i, e in enumerate(sec["map"]):
                if isinstance(e, str):
                    e = {"signal": e}
                if not isinstance(e, dict) or "signal" not in e:
                    raise ChannelMapError(f"{key}.map[{i}]: expected {{signal, channel, scale, offset}}")
                bad = set(e) - {"signal", "channel", "scale", "offset", "range"}
                if bad:
                    raise ChannelMapError(f"{key}.map[{i}]: unknown key(s) {sorted(bad)}")
                rng = e.get("range")
                if rng is not None:
                    if (not isinstance(rng, list) or len(rng) != 2
                            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in rng)):
                        raise ChannelMapError(f"{key}.map[{i}].range: expected [lo, hi] (raw units), got {rng!r}")
                    rng = (float(rng[0]), float(rng[1]))
                ch = e.get("channel", i)
                if isinstance(ch, bool) or not isinstance(ch, int) or not 0 <= ch < MAX_CHANNELS:
                    raise ChannelMapError(f"{key}.map[{i}].channel: integer in [0, {MAX_CHANNELS}), got {ch!r}")
                try:
                    scale, offset = float(e.get("scale", 1.0)), float(e.get("offset", 0.0))
                except (TypeError, ValueError):
                    raise ChannelMapError(f"{key}.map[{i}]: scale/offset must be numbers") from None
                out.append(Channel(ch, str(e["signal"]), scale, offset, rng))
            return out, sec.get("channels")

        s, ns = section("sensor_frame")
        a, na = section("actuator_frame")
        return cls(model, s, a, ns, na, units)

    def to_dict(self) -> dict[str, Any]:
        def sec(chans: tuple[Channel, ...], n: int) -> dict[str, Any]:
            return {"channels": n, "map": [{"channel": c.channel, "signal": c.signal, "scale": c.scale,
                                            "offset": c.offset, **({"range": list(c.range)} if c.range else {})}
                                           for c in chans]}
        return {"units": self.units, "sensor_frame": sec(self.sensors, self.n_sensor),
                "actuator_frame": sec(self.actuators, self.n_actuator)}

    # -- conversions -----------------------------------------------------------------------------
    def sensors_from_raw(self, raw: Sequence[float]) -> SensorSample:
        """Physical sensor sample from the raw values of a sensor frame (``n_sensor`` values)."""
        return self.sample_from_physical(self.physical(raw))

    def physical(self, raw: Sequence[float] | np.ndarray) -> np.ndarray:
        """The physical values (model units) of a sensor frame's raw values, in the order of :attr:`value_names`."""
        v = np.asarray(raw, dtype=float)
        if v.shape != (self.n_sensor,):
            raise ValueError(f"sensor frame: expected {self.n_sensor} channels, got {v.size}")
        return self._s_scale * v[self._s_idx] + self._s_off

    def raw_of(self, name: str, raw: np.ndarray) -> np.ndarray:
        """The raw values of the channel that carries ``name`` (one of :attr:`value_names`), from frames ``raw``
        of shape ``(..., n_sensor)``."""
        return np.asarray(raw)[..., self._s_idx[self.value_names.index(name)]]

    def sample_from_physical(self, phys: np.ndarray) -> SensorSample:
        """The :class:`SensorSample` of physical values in the order of :attr:`value_names`."""
        ns, N = len(self.sensor_names), self.n_floors
        y, ground = phys[:ns], float(phys[ns])
        if not self.has_response:
            return SensorSample(y, ground)
        r = phys[ns + 1:]
        return SensorSample(y, ground, r[:N], r[N:2 * N], r[2 * N:])

    def sensors_to_raw(self, y: ArrayLike, ground: float, q: ArrayLike | None = None,
                       qdot: ArrayLike | None = None, abs_acc: ArrayLike | None = None) -> np.ndarray:
        """Raw sensor-frame values (what a DAQ sends); response channels need ``q``, ``qdot``, ``abs_acc``."""
        phys = [*np.asarray(y, dtype=float).reshape(-1), float(ground)]
        if self.has_response:
            if q is None or qdot is None or abs_acc is None:
                raise ValueError("this channel map carries the response: give q, qdot and abs_acc")
            phys += [*np.asarray(q, float), *np.asarray(qdot, float), *np.asarray(abs_acc, float)]
        phys_a = np.asarray(phys)
        if phys_a.shape != self._s_idx.shape:
            raise ValueError(f"expected {len(self.sensor_names)} sensor values")
        raw = np.zeros(self.n_sensor)
        raw[self._s_idx] = (phys_a - self._s_off) / self._s_scale
        return raw

    def actuators_to_raw(self, story_forces: ArrayLike) -> np.ndarray:
        """Raw actuator-frame values from story forces (N, model actuator order)."""
        s = np.asarray(story_forces, dtype=float).reshape(-1)
        if s.shape != self._a_idx.shape:
            raise ValueError(f"expected {len(self.actuator_names)} story forces, got {s.size}")
        raw = np.zeros(self.n_actuator)
        raw[self._a_idx] = (s - self._a_off) / self._a_scale
        return raw

    def actuators_from_raw(self, raw: Sequence[float]) -> np.ndarray:
        """Story forces (N, model actuator order) from the raw values of an actuator frame."""
        v = np.asarray(raw, dtype=float)
        if v.shape != (self.n_actuator,):
            raise ValueError(f"actuator frame: expected {self.n_actuator} channels, got {v.size}")
        return self._a_scale * v[self._a_idx] + self._a_off


def load_channel_map(path: str | Path | None, model: Any, with_response: bool = True) -> ChannelMap:
    """The channel map of a YAML file, or the model's default map when ``path`` is empty/None."""
    if not path:
        return ChannelMap.default(model, with_response)
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ChannelMapError(f"channel map {str(path)!r}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ChannelMapError(f"channel map {str(path)!r}: cannot parse: {exc}") from None
    return ChannelMap.from_dict(data, model)
