"""Building model: the one source of truth for structure, passive devices, sensors, actuators and units.

Conventions (written once, used by every package):

* Floors are numbered 1 (lowest) to N (roof).  Story ``i`` joins floor ``i`` to floor ``i-1``; story 1
  joins floor 1 to the ground.
* ``q_i`` is the horizontal displacement of floor ``i`` relative to the ground; the state is
  ``x = [q_1 .. q_N, qdot_1 .. qdot_N]``.
* The equation of motion is that of docs/method.md section 1:
  ``E(p) (xdot - B1 w) = A(p) x + B2 u`` with ``E = diag(I, M)`` and ``A = [[0, I], [-K, -D]]``, i.e.
  ``M qddot + D qdot + K q = u + M 1 w``.  Hence the design disturbance ``w`` is the *negative* ground
  acceleration: ``w = -a_g``.  Norms do not depend on
  that sign; simulation does.
* ``u_j`` is the horizontal force on floor ``j`` (positive in the direction of positive ``q``), the
  equivalent floor force of the tendon/brace actuators.
* Signal names: ``floor_3.position``, ``floor_3.velocity``, ``floor_3.force``; device names
  ``story_2.stiffness``, ``story_2.damping``, ``floor_2.mass``.
* Units are stated by the model file: ``SI`` (kg, N/m, N s/m, m, m/s, m/s^2, N) or ``normalised``
  (dimensionless, as in the paper).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .constants import DEFAULT_SAMPLE_RATE_HZ

UNITS = ("SI", "normalised")
DEVICE_KINDS = ("stiffness", "damping", "mass")
SENSOR_QUANTITIES = ("position", "velocity")
PERFORMANCE_KINDS = ("drift", "acceleration")
ACCELERATION_READINGS = ("relative", "absolute")
ACTUATOR_TYPES = ("tendon", "brace")


class ModelError(ValueError):
    """A model file or model dictionary is invalid; the message names the field and the allowed range."""


def parameter_name(kind: str, location: int) -> str:
    """The name of a story (stiffness, damping) or floor (mass) parameter: ``story_2.damping``, ``floor_1.mass``."""
    prefix = "floor" if kind == "mass" else "story"
    return f"{prefix}_{location}.{kind}"


@dataclass(frozen=True)
class PassiveDevice:
    """A designable passive device: added story stiffness/damping or added floor mass.

    ``lower``/``upper`` bound the added value (units: N/m, N s/m, kg in SI; normalised otherwise).
    """

    kind: str
    location: int  # story number for stiffness/damping, floor number for mass
    lower: float
    upper: float

    @property
    def name(self) -> str:
        return parameter_name(self.kind, self.location)


@dataclass(frozen=True)
class Sensor:
    """A measured signal: a floor displacement or velocity relative to the ground."""

    floor: int
    quantity: str

    @property
    def name(self) -> str:
        return f"floor_{self.floor}.{self.quantity}"


@dataclass(frozen=True)
class Actuator:
    """An active device at story ``story`` (between floor ``story`` and ``story-1``).

    The design sees equivalent floor forces ``floor_j.force`` (one per floor listed in ``control_floors``);
    the hardware description here is what the controller node uses to map floor forces to device
    commands.  ``angle_deg`` is the tendon/brace inclination from the horizontal, ``force_limit`` the
    largest device force (N in SI), ``pretension`` the static tendon tension (tendons only).
    """

    story: int
    type: str = "brace"
    angle_deg: float = 0.0
    force_limit: float = float("inf")
    pretension: float = 0.0

    @property
    def name(self) -> str:
        return f"story_{self.story}.{self.type}"


@dataclass(frozen=True)
class PerformanceOutput:
    """One row of ``z1`` (the H-infinity channel).

    ``drift``: ``q_i - q_{i-1}`` of story ``location``.  ``acceleration``: floor ``location``;
    ``reading='relative'`` is ``qddot`` (the reading of docs/method.md section 2 that reproduces the paper,
    ``F2 xdot`` with feed-through ``F2 B1``), ``'absolute'`` is ``qddot + a_g`` (no feed-through).
    """

    kind: str
    location: int
    weight: float = 1.0
    reading: str = "relative"

    @property
    def name(self) -> str:
        if self.kind == "drift":
            return f"story_{self.location}.drift"
        return f"floor_{self.location}.{self.reading}_acceleration"


@dataclass(frozen=True)
class GroundFilter:
    """Kanai-Tajimi shaping filter from unit white noise to ground acceleration (H2 channel only).

    ``a_g(s) = sqrt(S0) (2 zeta_g omega_g s + omega_g^2) / (s^2 + 2 zeta_g omega_g s + omega_g^2) n(s)``
    with ``omega_g`` in rad/s (rad per normalised time unit) and ``S0`` the white-noise intensity.
    """

    omega_g: float
    zeta_g: float
    intensity: float = 1.0


@dataclass(frozen=True)
class BuildingModel:
    """An N-story shear building with designable devices, sensors, actuators and performance outputs."""

    name: str
    units: str
    masses: tuple[float, ...]
    story_stiffness: tuple[float, ...]
    story_damping: tuple[float, ...]
    devices: tuple[PassiveDevice, ...]
    sensors: tuple[Sensor, ...]
    control_floors: tuple[int, ...]
    performance: tuple[PerformanceOutput, ...]
    sensor_noise: float = 0.0
    control_weight: float = 1.0
    actuators: tuple[Actuator, ...] = ()
    ground_filter: GroundFilter | None = None
    description: str = ""
    sample_rate: float | None = None
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def testbed_sample_rate(self) -> float:
        """The rate (Hz) the testbed runs this model at: the file's ``sample_rate``, else the project default."""
        return DEFAULT_SAMPLE_RATE_HZ if self.sample_rate is None else float(self.sample_rate)

    @property
    def n_floors(self) -> int:
        return len(self.masses)

    @property
    def device_names(self) -> list[str]:
        return [d.name for d in self.devices]

    @property
    def sensor_names(self) -> list[str]:
        return [s.name for s in self.sensors]

    @property
    def input_names(self) -> list[str]:
        """Names of the actuated signals in the order of ``u``."""
        return [f"floor_{j}.force" for j in self.control_floors]

    @property
    def p_lower(self) -> np.ndarray:
        return np.array([d.lower for d in self.devices], dtype=float)

    @property
    def p_upper(self) -> np.ndarray:
        return np.array([d.upper for d in self.devices], dtype=float)

    def p_from_dict(self, values: dict[str, float] | None) -> np.ndarray:
        """Passive parameter vector in device order from ``{device_name: value}`` (a missing device gets no added
        value, ``0`` clipped into its box)."""
        values = dict(values or {})
        unknown = set(values) - set(self.device_names)
        if unknown:
            raise ModelError(f"p: unknown device name(s) {sorted(unknown)}; allowed: {self.device_names}")
        p = np.array([float(values.get(d.name, min(max(0.0, d.lower), d.upper))) for d in self.devices])
        check_p_in_box(self, p)
        return p

    def p_to_dict(self, p: np.ndarray) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.device_names, p)}

    def to_dict(self) -> dict[str, Any]:
        """The model as a plain dictionary in the file format (round-trips through :func:`model_from_dict`)."""
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "units": self.units,
            "floors": [
                {"mass": m, "story_stiffness": k, "story_damping": d}
                for m, k, d in zip(self.masses, self.story_stiffness, self.story_damping)
            ],
            "devices": [
                {"kind": d.kind, ("floor" if d.kind == "mass" else "story"): d.location,
                 "lower": d.lower, "upper": d.upper}
                for d in self.devices
            ],
            "sensors": {"signals": self.sensor_names, "noise": self.sensor_noise},
            "control": {"floors": list(self.control_floors), "weight": self.control_weight},
            "performance": [
                {"kind": z.kind, ("story" if z.kind == "drift" else "floor"): z.location,
                 "weight": z.weight, **({"reading": z.reading} if z.kind == "acceleration" else {})}
                for z in self.performance
            ],
            "actuators": [
                {"story": a.story, "type": a.type, "angle_deg": a.angle_deg,
                 "force_limit": a.force_limit, "pretension": a.pretension}
                for a in self.actuators
            ],
        }
        if self.sample_rate is not None:
            out["sample_rate"] = self.sample_rate
        if "identification" in self.extra:
            out["identification"] = self.extra["identification"]
        if self.ground_filter is not None:
            g = self.ground_filter
            out["ground_filter"] = {"type": "kanai_tajimi", "omega_g": g.omega_g, "zeta_g": g.zeta_g,
                                    "intensity": g.intensity}
        return out


def _kind_entry(entry: Any, keys: Any, kinds: Any, where: str) -> str:
    """Check one list entry with a ``kind`` (a device, a performance output): a mapping, known keys only, a known
    kind; returns the kind."""
    if not isinstance(entry, dict):
        raise ModelError(f"{where}: expected a mapping")
    check_keys(entry, keys, where)
    kind = entry.get("kind")
    if not isinstance(kind, str) or kind not in kinds:
        raise ModelError(f"{where}.kind: must be one of {list(kinds)}, got {kind!r}")
    return kind


def check_p_in_box(model: BuildingModel, p: np.ndarray, tol: float = 1e-9) -> None:
    """Raise :class:`ModelError` naming the device if ``p`` leaves its box."""
    p = np.asarray(p, dtype=float)
    if p.shape != (len(model.devices),):
        raise ModelError(f"p: expected {len(model.devices)} values ({model.device_names}), got shape {p.shape}")
    for d, v in zip(model.devices, p):
        scale = max(1.0, abs(d.upper))
        if not np.isfinite(v) or v < d.lower - tol * scale or v > d.upper + tol * scale:
            raise ModelError(f"p[{d.name}] = {_fmt(v)} is outside its box [{_fmt(d.lower)}, {_fmt(d.upper)}]")


# ----------------------------------------------------------------------------------------------
# Parsing
# ----------------------------------------------------------------------------------------------


def _fmt(value: Any) -> str:
    """A value as a user wrote it: plain numbers (``5.0``, not ``np.float64(5.0)``), other values by ``repr``."""
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, (int, np.integer)):
        return repr(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return repr(value)


# Allowed keys of every mapping of the file format (an unknown key is an error: a typo must not silently
# design a different building).  ``story_heights`` is read by the testbed's evaluation (kept in ``extra``).
TOP_LEVEL_KEYS = ("name", "description", "units", "floors", "devices", "sensors", "control", "performance",
                  "actuators", "ground_filter", "story_heights", "sample_rate", "identification")
FLOOR_KEYS = ("mass", "story_stiffness", "story_damping")
DEVICE_KEYS = ("kind", "story", "floor", "lower", "upper")
SENSORS_KEYS = ("signals", "noise")
CONTROL_KEYS = ("floors", "weight")
PERFORMANCE_KEYS = ("kind", "story", "floor", "weight", "reading")
ACTUATOR_KEYS = ("story", "type", "angle_deg", "force_limit", "pretension")
GROUND_FILTER_KEYS = ("type", "omega_g", "zeta_g", "intensity")
# ``identification``: how ``hybrid-identify`` obtained the floors' values (kept in ``extra``; see
# docs/identification.md).  ``parameters`` maps ``story_<i>.stiffness`` / ``story_<i>.damping`` / ``floor_<i>.mass``
# to its value, nominal value and standard deviations (model units; ``.inf``: not identifiable).
IDENTIFICATION_KEYS = ("record", "method", "nominal_model", "fitted", "samples", "parameters", "fit_quality",
                       "modes", "warnings")
IDENTIFIED_PARAMETER_KEYS = ("value", "nominal", "sigma", "sigma_bootstrap")


def check_keys(mapping: dict[str, Any], allowed: tuple[str, ...], where: str,
               error: type[Exception] = ModelError) -> None:
    """Raise ``error`` (:class:`ModelError` unless given: the testbed configs raise their own) for the first key of
    ``mapping`` not in ``allowed``, naming the place and the nearest valid key (``floors[2].stifness: unknown key;
    did you mean story_stiffness?``)."""
    import difflib

    for key in mapping:
        if key in allowed:
            continue
        place = f"{where}.{key}" if where else str(key)
        near = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.5)
        hint = f"did you mean {near[0]}?" if near else f"allowed keys: {', '.join(allowed)}"
        raise error(f"{place}: unknown key; {hint}")


def _num(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{where}: expected a number, got {_fmt(value)}") from None
    if not np.isfinite(v) and not (where.endswith("force_limit") and v == float("inf")):
        raise ModelError(f"{where}: must be finite, got {_fmt(value)}")
    if positive and not v > 0:
        raise ModelError(f"{where}: must be > 0, got {v}")
    if nonneg and v < 0:
        raise ModelError(f"{where}: must be >= 0, got {v}")
    return v


def _int_in(value: Any, where: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= int(value) <= hi:
        raise ModelError(f"{where}: must be an integer in [{lo}, {hi}], got {_fmt(value)}")
    return int(value)


def _parse_signal(name: Any, where: str, n: int, suffixes: tuple[str, ...]) -> tuple[int, str]:
    if not isinstance(name, str) or "." not in name or not name.startswith("floor_"):
        raise ModelError(f"{where}: expected 'floor_<i>.<{'|'.join(suffixes)}>', got {name!r}")
    head, quantity = name.split(".", 1)
    try:
        floor = int(head[len("floor_"):])
    except ValueError:
        raise ModelError(f"{where}: bad floor number in {name!r}") from None
    if not 1 <= floor <= n:
        raise ModelError(f"{where}: floor {floor} in {name!r} does not exist (floors 1..{n})")
    if quantity not in suffixes:
        raise ModelError(f"{where}: quantity {quantity!r} in {name!r} not one of {list(suffixes)}")
    return floor, quantity


def model_from_dict(data: dict[str, Any]) -> BuildingModel:
    """Build and validate a :class:`BuildingModel` from the file format (see ``data/models/*.yaml``)."""
    if not isinstance(data, dict):
        raise ModelError("model: expected a mapping at the top level")
    check_keys(data, TOP_LEVEL_KEYS, "")
    name = str(data.get("name", "unnamed"))
    units = data.get("units")
    if units not in UNITS:
        raise ModelError(f"units: must be one of {list(UNITS)}, got {units!r}")
    floors = data.get("floors")
    if not isinstance(floors, list) or not floors:
        raise ModelError("floors: expected a non-empty list of {mass, story_stiffness, story_damping}")
    n = len(floors)
    masses, ks, ds = [], [], []
    for i, f in enumerate(floors, start=1):
        if not isinstance(f, dict):
            raise ModelError(f"floors[{i}]: expected a mapping")
        check_keys(f, FLOOR_KEYS, f"floors[{i}]")
        masses.append(_num(f.get("mass"), f"floors[{i}].mass", positive=True))
        ks.append(_num(f.get("story_stiffness"), f"floors[{i}].story_stiffness", positive=True))
        ds.append(_num(f.get("story_damping", 0.0), f"floors[{i}].story_damping", nonneg=True))

    devices = []
    seen = set()
    for j, d in enumerate(data.get("devices", []) or []):
        where = f"devices[{j}]"
        kind = _kind_entry(d, DEVICE_KEYS, DEVICE_KINDS, where)
        key = "floor" if kind == "mass" else "story"
        wrong = "story" if key == "floor" else "floor"
        if wrong in d:
            raise ModelError(f"{where}.{wrong}: unknown key for a {kind} device; did you mean {key}?")
        loc = _int_in(d.get(key), f"{where}.{key}", 1, n)
        lo = _num(d.get("lower", 0.0), f"{where}.lower")
        hi = _num(d.get("upper"), f"{where}.upper")
        if lo > hi:
            raise ModelError(f"{where}: lower bound {lo} is above upper bound {hi}")
        dev = PassiveDevice(kind, loc, lo, hi)
        if dev.name in seen:
            raise ModelError(f"{where}: device {dev.name} listed twice")
        seen.add(dev.name)
        if kind == "mass" and masses[loc - 1] + lo <= 0:
            raise ModelError(f"{where}: floor {loc} mass + lower bound must stay > 0 (E(p) invertible)")
        if kind != "mass" and lo < 0:
            k0 = (ks if kind == "stiffness" else ds)[loc - 1]
            if k0 + lo < 0:
                raise ModelError(f"{where}: story {loc} {kind} + lower bound {lo} would be negative")
        devices.append(dev)

    sens = data.get("sensors", {}) or {}
    if isinstance(sens, dict):
        check_keys(sens, SENSORS_KEYS, "sensors")
    if not isinstance(sens, dict) or not isinstance(sens.get("signals"), list) or not sens["signals"]:
        raise ModelError("sensors.signals: expected a non-empty list like ['floor_1.position', ...]")
    sensors = []
    for j, s in enumerate(sens["signals"]):
        floor, quantity = _parse_signal(s, f"sensors.signals[{j}]", n, SENSOR_QUANTITIES)
        sensors.append(Sensor(floor, quantity))
    if len(set(sensors)) != len(sensors):
        raise ModelError("sensors.signals: a signal is listed twice")
    noise = _num(sens.get("noise", 0.0), "sensors.noise", nonneg=True)

    ctrl = data.get("control", {}) or {}
    if not isinstance(ctrl, dict):
        raise ModelError("control: expected a mapping {floors, weight}")
    check_keys(ctrl, CONTROL_KEYS, "control")
    cfloors = ctrl.get("floors", list(range(1, n + 1)))
    if not isinstance(cfloors, list) or not cfloors:
        raise ModelError("control.floors: expected a non-empty list of floor numbers")
    control_floors = tuple(_int_in(f, f"control.floors[{j}]", 1, n) for j, f in enumerate(cfloors))
    if len(set(control_floors)) != len(control_floors):
        raise ModelError("control.floors: a floor is listed twice (B2 must have full column rank)")
    cweight = _num(ctrl.get("weight", 1.0), "control.weight", positive=True)

    perf = []
    for j, z in enumerate(data.get("performance", []) or []):
        where = f"performance[{j}]"
        kind = _kind_entry(z, PERFORMANCE_KEYS, PERFORMANCE_KINDS, where)
        key = "story" if kind == "drift" else "floor"
        for wrong in (("story",) if kind == "acceleration" else ("floor", "reading")):
            if wrong in z:
                near = {"story": "floor", "floor": "story"}.get(wrong)
                hint = f"did you mean {near}?" if near else "only acceleration outputs have a reading"
                raise ModelError(f"{where}.{wrong}: unknown key for a {kind} output; {hint}")
        loc = _int_in(z.get(key), f"{where}.{key}", 1, n)
        weight = _num(z.get("weight", 1.0), f"{where}.weight", positive=True)
        reading = z.get("reading", "relative")
        if kind == "acceleration" and reading not in ACCELERATION_READINGS:
            raise ModelError(f"{where}.reading: must be one of {list(ACCELERATION_READINGS)}, got {reading!r}")
        perf.append(PerformanceOutput(kind, loc, weight, reading if kind == "acceleration" else "relative"))
    if not perf:
        raise ModelError("performance: expected at least one drift or acceleration output")

    acts = []
    for j, a in enumerate(data.get("actuators", []) or []):
        where = f"actuators[{j}]"
        if not isinstance(a, dict):
            raise ModelError(f"{where}: expected a mapping")
        check_keys(a, ACTUATOR_KEYS, where)
        story = _int_in(a.get("story"), f"{where}.story", 1, n)
        typ = a.get("type", "brace")
        if typ not in ACTUATOR_TYPES:
            raise ModelError(f"{where}.type: must be one of {list(ACTUATOR_TYPES)}, got {typ!r}")
        angle = _num(a.get("angle_deg", 0.0), f"{where}.angle_deg")
        if not 0.0 <= angle < 90.0:
            raise ModelError(f"{where}.angle_deg: must be in [0, 90), got {angle}")
        limit = _num(a.get("force_limit", float("inf")), f"{where}.force_limit", positive=True)
        pre = _num(a.get("pretension", 0.0), f"{where}.pretension", nonneg=True)
        acts.append(Actuator(story, typ, angle, limit, pre))

    gf = data.get("ground_filter")
    ground_filter = None
    if gf is not None:
        if not isinstance(gf, dict) or gf.get("type", "kanai_tajimi") != "kanai_tajimi":
            raise ModelError("ground_filter: expected {type: kanai_tajimi, omega_g, zeta_g, intensity}")
        check_keys(gf, GROUND_FILTER_KEYS, "ground_filter")
        ground_filter = GroundFilter(
            _num(gf.get("omega_g"), "ground_filter.omega_g", positive=True),
            _num(gf.get("zeta_g"), "ground_filter.zeta_g", positive=True),
            _num(gf.get("intensity", 1.0), "ground_filter.intensity", positive=True),
        )

    if data.get("identification") is not None:
        _check_identification(data["identification"], masses, ks, ds)

    model = BuildingModel(
        name=name, units=units, masses=tuple(masses), story_stiffness=tuple(ks), story_damping=tuple(ds),
        devices=tuple(devices), sensors=tuple(sensors), control_floors=control_floors,
        performance=tuple(perf), sensor_noise=noise, control_weight=cweight, actuators=tuple(acts),
        ground_filter=ground_filter, description=str(data.get("description", "")),
        sample_rate=None if data.get("sample_rate") is None else _num(data["sample_rate"], "sample_rate",
                                                                        positive=True),
        extra={k: v for k, v in data.items() if k not in _PARSED_KEYS},
    )
    return model


def _check_identification(block: Any, masses: list[float], ks: list[float], ds: list[float]) -> None:
    """Validate the ``identification`` block: known keys, and every identified parameter an existing story/floor
    whose ``value`` is the one in ``floors``."""
    if not isinstance(block, dict):
        raise ModelError("identification: expected a mapping {record, method, parameters, fit_quality, ...}")
    check_keys(block, IDENTIFICATION_KEYS, "identification")
    params = block.get("parameters", {}) or {}
    if not isinstance(params, dict):
        raise ModelError("identification.parameters: expected a mapping {story_1.stiffness: {value, sigma, ...}}")
    floors = {"stiffness": ks, "damping": ds, "mass": masses}
    for pname, entry in params.items():
        where = f"identification.parameters.{pname}"
        head, _, kind = str(pname).partition(".")
        prefix = "floor_" if kind == "mass" else "story_"
        try:
            loc = int(head[len(prefix):]) if head.startswith(prefix) else 0
        except ValueError:
            loc = 0
        if kind not in floors or not 1 <= loc <= len(masses):
            raise ModelError(f"{where}: not a parameter of this model (story_<1..{len(masses)}>.stiffness|damping "
                             f"or floor_<1..{len(masses)}>.mass)")
        if not isinstance(entry, dict):
            raise ModelError(f"{where}: expected a mapping {{{', '.join(IDENTIFIED_PARAMETER_KEYS)}}}")
        check_keys(entry, IDENTIFIED_PARAMETER_KEYS, where)
        value = _num(entry.get("value"), f"{where}.value", positive=True)
        if abs(value - floors[kind][loc - 1]) > 1e-9 * abs(value):
            raise ModelError(f"{where}.value: {value} differs from floors[{loc}] ({floors[kind][loc - 1]})")
        for key in ("nominal", "sigma", "sigma_bootstrap"):
            v = entry.get(key)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0):
                raise ModelError(f"{where}.{key}: must be a number >= 0 (.inf: not identifiable), got {_fmt(v)}")


_PARSED_KEYS = {"name", "units", "floors", "devices", "sensors", "control", "performance", "actuators",
                "ground_filter", "description", "sample_rate"}


def builtin_model_names() -> list[str]:
    """Names of the models shipped in ``hybrid_common/data/models``."""
    root = resources.files("hybrid_common") / "data" / "models"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def read_named_document(name_or_path: str | Path, data_dir: str, what: str, builtin_names: Callable[[], list[str]]
                        ) -> Any:  # noqa: ANN401 - the parsed YAML/JSON document
    """The parsed document of a built-in file ``hybrid_common/data/<data_dir>/<name>.yaml`` (by name) or of a
    YAML/JSON file (by path); :class:`ModelError` naming ``what`` for a missing, unreadable (binary) or
    unparseable file."""
    s = str(name_or_path)
    path = Path(s)
    try:
        if path.suffix in (".yaml", ".yml", ".json") or path.exists():
            if not path.is_file():
                raise ModelError(f"{what}: file {s!r} does not exist")
            text = path.read_text()
        else:
            res = resources.files("hybrid_common") / "data" / data_dir / f"{s}.yaml"
            if not res.is_file():
                raise ModelError(f"{what}: {s!r} is neither a file nor a built-in {what} ({builtin_names()})")
            text = res.read_text()
    except UnicodeDecodeError as exc:
        raise ModelError(f"{what}: {s!r} is not a text file ({exc.reason} at byte {exc.start})") from None
    try:
        return json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (yaml.YAMLError, json.JSONDecodeError) as exc:
        raise ModelError(f"{what}: cannot parse {s!r}: {exc}") from None


def load_model(name_or_path: str | Path) -> BuildingModel:
    """Load a built-in model by name (e.g. ``lu-skelton-5story``) or a YAML/JSON file by path."""
    return model_from_dict(read_named_document(name_or_path, "models", "model", builtin_model_names))
