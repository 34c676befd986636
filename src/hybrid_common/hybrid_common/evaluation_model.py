"""Evaluation model: the testbed as it really is, not as the design model says (ROS-free; docs/evaluation_model.md).

An evaluation model file is YAML, strict like a model file (an unknown key is an error naming its place and the
nearest valid key).  It describes how the plant that a run meets differs from the design model:

* ``building``: another model file (``model``), per-story ``factors`` on the bare building's stiffness, damping
  and mass, and/or a ``random`` log-normal draw of those factors (``cov``, ``seed``);
  :func:`resolve_building` gives the building and a report of it (so a run says which building it met);
* ``sensors``: per channel kind (``position``, ``velocity``) noise RMS (absolute or % of ``range``), ``bias``,
  quantisation (``bits`` over ``+-range``) and a per-sample ``dropout`` probability;
* ``actuators``: first-order lag (``tau``) or second order (``omega_n``, ``zeta``), force, stroke and rate limits,
  dead band;
* ``delay``: transport delay of the commands in seconds (fractional samples allowed);
* ``table``: the ground motion as the table reproduces it, first-order (``tau``) or second-order (``omega_n``,
  ``zeta``) tracking filter with unit static gain.

Units are those of the design model (SI: m, m/s, N, s; rad/s for ``omega_n``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .model import BuildingModel, ModelError, _fmt, _num, check_keys, load_model, read_named_document

SENSOR_KINDS = ("position", "velocity")
DROPOUT_VALUES = ("hold", "nan")
FACTOR_KINDS = ("stiffness", "damping", "mass")

TOP_LEVEL_KEYS = ("name", "description", "design_model", "building", "sensors", "actuators", "delay", "table")
BUILDING_KEYS = ("model", "factors", "random")
FACTORS_KEYS = FACTOR_KINDS
RANDOM_KEYS = ("cov", "seed")
SENSOR_KEYS = ("noise", "noise_percent", "bias", "bits", "range", "dropout", "dropout_value")
ACTUATOR_KEYS = ("tau", "omega_n", "zeta", "force_limit", "stroke_limit", "rate_limit", "dead_band")
TABLE_KEYS = ("tau", "omega_n", "zeta")

#: Where the built-in evaluation models live (next to ``data/models``).
EVALUATION_MODEL_DIR = "evaluation_models"


@dataclass(frozen=True)
class SensorSpec:
    """Sensor model of one channel kind, in the signal's unit (m or m/s).

    ``noise`` Gaussian RMS; ``bias`` constant offset; ``range`` full scale ``+-range`` (values saturate there;
    0: none); ``bits`` quantisation over ``+-range`` (0: none; step ``2 range / 2^bits``, codes
    ``-2^(bits-1) .. 2^(bits-1) - 1``); ``dropout`` probability per sample and channel that a value is lost,
    replaced by the last reported value (``dropout_value = 'hold'``) or NaN.
    """

    noise: float = 0.0
    bias: float = 0.0
    bits: int = 0
    range: float = 0.0
    dropout: float = 0.0
    dropout_value: str = "hold"

    @property
    def step(self) -> float:
        """Quantisation step (signal unit), 0 without quantisation."""
        return 2.0 * self.range / 2 ** self.bits if self.bits else 0.0


@dataclass(frozen=True)
class ActuatorSpec:
    """Actuator model, the same for every actuator of the building (story forces in N).

    Dynamics from the (delayed) command ``c`` to the force ``s``: ideal (``s = c``), first order
    ``tau s' + s = c`` (``tau`` in s) or second order ``s'' + 2 zeta omega_n s' + omega_n^2 s = omega_n^2 c``
    (``omega_n`` in rad/s).  Applied to the command at each sample instant, in this order: ``dead_band`` (N;
    ``|c| <= b`` gives 0, beyond ``c - b sign(c)``), ``force_limit`` (N; clip), ``stroke_limit`` (m of actuator
    elongation ``drift cos(angle)``; a command pushing further out while ``|elongation| >= stroke_limit`` is set to
    0), ``rate_limit`` (N/s; change per sample at most ``rate_limit T``).  ``inf``/0 disable a limit/dead band.
    """

    tau: float = 0.0
    omega_n: float = 0.0
    zeta: float = 0.0
    force_limit: float = math.inf
    stroke_limit: float = math.inf
    rate_limit: float = math.inf
    dead_band: float = 0.0

    @property
    def order(self) -> int:
        """0 (ideal), 1 (``tau``) or 2 (``omega_n``, ``zeta``)."""
        return 2 if self.omega_n > 0 else 1 if self.tau > 0 else 0


@dataclass(frozen=True)
class TableSpec:
    """Tracking filter from the commanded ground acceleration to the table's: ideal, ``tau a' + a = a_g`` or
    ``a'' + 2 zeta omega_n a' + omega_n^2 a = omega_n^2 a_g`` (s, rad/s)."""

    tau: float = 0.0
    omega_n: float = 0.0
    zeta: float = 0.0

    @property
    def order(self) -> int:
        return 2 if self.omega_n > 0 else 1 if self.tau > 0 else 0


@dataclass(frozen=True)
class BuildingSpec:
    """Which building a run meets: ``model`` (name or path; ``''`` = the design model), per-story ``factors``
    (``{kind: (f_1..f_N)}``, story/floor 1 first) and a ``random`` log-normal draw with coefficients of variation
    ``cov`` (``{kind: c}``, mean factor 1) from generator ``seed``."""

    model: str = ""
    factors: dict[str, tuple[float, ...]] = field(default_factory=dict)
    cov: dict[str, float] = field(default_factory=dict)
    seed: int = 0


@dataclass(frozen=True)
class EvaluationModel:
    """A parsed evaluation model file."""

    name: str
    description: str = ""
    design_model: str = ""
    building: BuildingSpec = field(default_factory=BuildingSpec)
    sensors: dict[str, SensorSpec] = field(default_factory=dict)
    actuators: ActuatorSpec = field(default_factory=ActuatorSpec)
    delay: float = 0.0
    table: TableSpec = field(default_factory=TableSpec)

    def sensor(self, kind: str) -> SensorSpec:
        """The sensor model of ``kind`` (an ideal sensor when the file gives none)."""
        return self.sensors.get(kind, SensorSpec())


# ----------------------------------------------------------------------------------------------
# Parsing
# ----------------------------------------------------------------------------------------------


def _mapping(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ModelError(f"{where}: expected a mapping")
    return value


def _optional(d: dict[str, Any], key: str, where: str, default: float, **kw: bool) -> float:
    return default if d.get(key) is None else _num(d[key], f"{where}.{key}", **kw)


def _limit(d: dict[str, Any], key: str, where: str) -> float:
    """A limit: a number > 0, or absent / ``.inf`` for none."""
    if d.get(key) is None:
        return math.inf
    try:
        v = float(d[key])
    except (TypeError, ValueError):
        raise ModelError(f"{where}.{key}: expected a number > 0 or .inf, got {_fmt(d[key])}") from None
    if not v > 0 or math.isnan(v):
        raise ModelError(f"{where}.{key}: must be > 0 (or .inf for no limit), got {_fmt(d[key])}")
    return v


def _dynamics(d: dict[str, Any], where: str) -> tuple[float, float, float]:
    """``(tau, omega_n, zeta)`` of a first- or second-order filter (at most one form)."""
    tau = _optional(d, "tau", where, 0.0, positive=True)
    omega = _optional(d, "omega_n", where, 0.0, positive=True)
    zeta = _optional(d, "zeta", where, 0.0, positive=True)
    if tau and omega:
        raise ModelError(f"{where}: give either tau (first order) or omega_n and zeta (second order), not both")
    if (zeta > 0) != (omega > 0):
        raise ModelError(f"{where}: a second-order model needs both omega_n (rad/s) and zeta (> 0)")
    return tau, omega, zeta


def _sensor(data: Any, where: str) -> SensorSpec:
    d = _mapping(data, where)
    check_keys(d, SENSOR_KEYS, where)
    rng = _optional(d, "range", where, 0.0, positive=True)
    bits = d.get("bits", 0) or 0
    if isinstance(bits, bool) or not isinstance(bits, int) or not 0 <= bits <= 32:
        raise ModelError(f"{where}.bits: must be an integer in [1, 32] (or 0: no quantisation), got {_fmt(bits)}")
    if bits and not rng:
        raise ModelError(f"{where}.bits: quantisation needs the full scale {where}.range (> 0)")
    if d.get("noise") is not None and d.get("noise_percent") is not None:
        raise ModelError(f"{where}: give noise (absolute RMS) or noise_percent (% of range), not both")
    noise = _optional(d, "noise", where, 0.0, nonneg=True)
    if d.get("noise_percent") is not None:
        pct = _num(d["noise_percent"], f"{where}.noise_percent", nonneg=True)
        if not rng:
            raise ModelError(f"{where}.noise_percent: a noise in % of range needs {where}.range (> 0)")
        noise = pct / 100.0 * rng
    dropout = _optional(d, "dropout", where, 0.0, nonneg=True)
    if dropout >= 1.0:
        raise ModelError(f"{where}.dropout: must be a probability in [0, 1), got {dropout}")
    value = d.get("dropout_value", "hold")
    if value not in DROPOUT_VALUES:
        raise ModelError(f"{where}.dropout_value: must be one of {list(DROPOUT_VALUES)}, got {value!r}")
    return SensorSpec(noise, _optional(d, "bias", where, 0.0), int(bits), rng, dropout, value)


def _factor_list(value: Any, where: str, kind: str) -> tuple[float, ...]:
    """A scalar (every story) or a list (story/floor 1 first; length checked against the building later)."""
    values = value if isinstance(value, list) else [value]
    if not values:
        raise ModelError(f"{where}: expected a number or a non-empty list of numbers")
    lo_ok = kind == "damping"  # zero damping is a building; zero stiffness or mass is not
    out = []
    for i, v in enumerate(values):
        place = f"{where}[{i}]" if isinstance(value, list) else where
        out.append(_num(v, place, nonneg=lo_ok, positive=not lo_ok))
    return tuple(out)


def _building(data: Any) -> BuildingSpec:
    d = _mapping(data, "building")
    check_keys(d, BUILDING_KEYS, "building")
    model = d.get("model", "") or ""
    if not isinstance(model, str):
        raise ModelError(f"building.model: expected a built-in model name or a file path, got {_fmt(model)}")
    fac = _mapping(d.get("factors"), "building.factors")
    check_keys(fac, FACTORS_KEYS, "building.factors")
    factors = {k: _factor_list(v, f"building.factors.{k}", k) for k, v in fac.items()}
    rnd = _mapping(d.get("random"), "building.random")
    check_keys(rnd, RANDOM_KEYS, "building.random")
    cov_map = _mapping(rnd.get("cov"), "building.random.cov")
    check_keys(cov_map, FACTOR_KINDS, "building.random.cov")
    cov = {k: _num(v, f"building.random.cov.{k}", nonneg=True) for k, v in cov_map.items()}
    seed = rnd.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ModelError(f"building.random.seed: must be an integer >= 0, got {_fmt(seed)}")
    if rnd and not cov:
        raise ModelError("building.random.cov: a random draw needs at least one coefficient of variation "
                         f"({', '.join(FACTOR_KINDS)})")
    return BuildingSpec(model, factors, cov, int(seed))


def evaluation_model_from_dict(data: Any) -> EvaluationModel:
    """Build and validate an :class:`EvaluationModel` from the file format (``data/evaluation_models/*.yaml``)."""
    if not isinstance(data, dict):
        raise ModelError("evaluation model: expected a mapping at the top level")
    check_keys(data, TOP_LEVEL_KEYS, "")
    sensors_in = _mapping(data.get("sensors"), "sensors")
    check_keys(sensors_in, SENSOR_KINDS, "sensors")
    sensors = {k: _sensor(v, f"sensors.{k}") for k, v in sensors_in.items()}
    act = _mapping(data.get("actuators"), "actuators")
    check_keys(act, ACTUATOR_KEYS, "actuators")
    tau, omega, zeta = _dynamics(act, "actuators")
    actuators = ActuatorSpec(tau, omega, zeta, _limit(act, "force_limit", "actuators"),
                             _limit(act, "stroke_limit", "actuators"), _limit(act, "rate_limit", "actuators"),
                             _optional(act, "dead_band", "actuators", 0.0, nonneg=True))
    delay = data.get("delay", 0.0)
    if isinstance(delay, dict):
        raise ModelError("delay: expected the transport delay of the commands in seconds (a number >= 0)")
    delay = 0.0 if delay is None else _num(delay, "delay", nonneg=True)
    tab = _mapping(data.get("table"), "table")
    check_keys(tab, TABLE_KEYS, "table")
    table = TableSpec(*_dynamics(tab, "table"))
    design_model = data.get("design_model", "") or ""
    if not isinstance(design_model, str):
        raise ModelError(f"design_model: expected a model name or path, got {_fmt(design_model)}")
    return EvaluationModel(str(data.get("name", "unnamed")), str(data.get("description", "")).strip(),
                           design_model, _building(data.get("building")), sensors, actuators, delay, table)


def builtin_evaluation_model_names() -> list[str]:
    """Names of the evaluation models shipped in ``hybrid_common/data/evaluation_models``."""
    root = resources.files("hybrid_common") / "data" / EVALUATION_MODEL_DIR
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def load_evaluation_model(name_or_path: str | Path) -> EvaluationModel:
    """Load a built-in evaluation model by name (e.g. ``lab-5story-si-table``) or a YAML/JSON file by path."""
    return evaluation_model_from_dict(read_named_document(name_or_path, EVALUATION_MODEL_DIR, "evaluation model",
                                                          builtin_evaluation_model_names))


# ----------------------------------------------------------------------------------------------
# The building a run meets
# ----------------------------------------------------------------------------------------------


def _same_interface(design: BuildingModel, other: BuildingModel) -> None:
    """The evaluation building must keep the topic contract: same sensors, inputs, actuators and devices."""
    for what, a, b in (("sensors", design.sensor_names, other.sensor_names),
                       ("control floors", design.input_names, other.input_names),
                       ("actuators", [x.name for x in design.actuators], [x.name for x in other.actuators]),
                       ("devices", design.device_names, other.device_names)):
        if a != b:
            raise ModelError(f"building.model: its {what} {b} differ from the design model's {a} "
                             "(the evaluation building must keep the topic contract)")


def resolve_building(evaluation: EvaluationModel, design: BuildingModel, seed: int | None = None
                     ) -> tuple[BuildingModel, dict[str, Any]]:
    """The building a run meets and its report.

    Start from ``building.model`` (or ``design``), multiply the bare story stiffness, damping and floor masses by
    ``building.factors`` and then by a log-normal draw with mean 1 and coefficient of variation ``cov`` (one
    independent factor per story and kind, ``sigma = sqrt(ln(1 + cov^2))``) from ``seed`` (default
    ``building.random.seed``).  The passive devices, sensors and actuators are the design model's.  The report
    gives the source, the seed (``None`` without a draw), the total factors per kind relative to the base and the
    resolved story values.
    """
    spec = evaluation.building
    if evaluation.design_model and evaluation.design_model != design.name:
        raise ModelError(f"design_model: evaluation model {evaluation.name!r} describes the testbed of "
                         f"{evaluation.design_model!r}, but the design model is {design.name!r}")
    base = load_model(spec.model) if spec.model else design
    if spec.model:
        _same_interface(design, base)
    n = base.n_floors
    total = {k: np.ones(n) for k in FACTOR_KINDS}
    for kind, vals in spec.factors.items():
        if len(vals) not in (1, n):
            raise ModelError(f"building.factors.{kind}: expected one number or {n} (one per "
                             f"{'floor' if kind == 'mass' else 'story'}), got {len(vals)}")
        total[kind] = total[kind] * np.asarray(vals, dtype=float)
    draw_seed = None
    if spec.cov:
        draw_seed = spec.seed if seed is None else int(seed)
        rng = np.random.default_rng([draw_seed, 16])
        for kind in FACTOR_KINDS:  # fixed order: the same seed gives the same building
            z = rng.standard_normal(n)
            c = spec.cov.get(kind, 0.0)
            sigma = math.sqrt(math.log1p(c * c))
            total[kind] = total[kind] * np.exp(sigma * z - 0.5 * sigma * sigma)
    building = replace(
        base,
        name=f"{base.name} [{evaluation.name}]",
        masses=tuple(float(v) for v in np.asarray(base.masses) * total["mass"]),
        story_stiffness=tuple(float(v) for v in np.asarray(base.story_stiffness) * total["stiffness"]),
        story_damping=tuple(float(v) for v in np.asarray(base.story_damping) * total["damping"]),
        devices=design.devices, sensors=design.sensors, actuators=design.actuators,
        control_floors=design.control_floors,
    )
    report = {
        "evaluation_model": evaluation.name,
        "base": base.name,
        "seed": draw_seed,
        "factors": {k: [float(v) for v in total[k]] for k in FACTOR_KINDS},
        "masses": list(building.masses),
        "story_stiffness": list(building.story_stiffness),
        "story_damping": list(building.story_damping),
    }
    return building, report
