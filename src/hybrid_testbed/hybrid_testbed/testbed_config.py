"""Testbed configs of ``hybrid-testbed``: built-in ``data/testbed/*.yaml`` or a YAML file, and the command-line
overrides.  ROS-free; every invalid field raises :class:`ConfigError` naming the field and the allowed range."""

from __future__ import annotations

import argparse
import math
import os
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from hybrid_common.constants import DEFAULT_MODEL, DEFAULT_SAMPLE_RATE_HZ, G_STD
from hybrid_common.model import ModelError, check_keys, load_model

DEFAULT_CONFIG = "lu-skelton-5story"
PLANTS = ("sim", "bridge")
PLANT_ENV = "HYBRID_TESTBED_PLANT"
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")


class ConfigError(ValueError):
    """Invalid testbed config or arguments; the message names the field."""


def builtin_configs() -> list[str]:
    """Names of the built-in testbed configs."""
    root = resources.files("hybrid_testbed") / "data" / "testbed"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


#: Monitoring rate (Hz) of a free-running run unless set (``--monitor-rate``).
FREE_RUNNING_MONITOR_RATE_HZ = 50.0
#: SCHED_FIFO priority of the plant and controller in a free-running run unless set (``--realtime-priority``).
FREE_RUNNING_RT_PRIORITY = 50


@dataclass
class TestbedConfig:
    """A testbed run.  Units are the model's (SI: s, Hz, m/s^2; ``pga_g`` in g)."""

    name: str
    model: str
    design_file: str = ""
    design_mode: str = "hybrid"
    gamma1: float = 10.0
    ground_motion: dict[str, Any] = field(default_factory=dict)
    sample_rate: float = DEFAULT_SAMPLE_RATE_HZ
    lockstep: bool = True
    lockstep_timeout: float = 2.0
    real_time_factor: float = 1.0
    discretisation: str = "zoh"
    startup_timeout: float = 60.0
    run_timeout: float = 0.0  # wall s; 0 = automatic
    plant: str = "sim"  # sim | bridge (fake DAQ behind testbed-bridge)
    record: str = ""  # MCAP path written by hybrid-record; '' = no recording
    namespace: str = ""  # ROS namespace of every node of the testbed ('' = the default namespace)
    cpu_affinity: bool | None = None  # plant and controller on their own cores; None = where >= 2 cores
    monitor_rate: float | None = None  # Hz of the monitoring topics; 0 = every sample; None = automatic
    realtime_priority: int | None = None  # SCHED_FIFO priority (1-99) of the plant/controller threads; 0 = off
    composition: bool | None = None  # plant interface + controller in one process; None = when free-running
    arm: str = "auto"  # ARM_MODES: arm when the checks pass, or wait for the operator (shadow meanwhile)
    passive: str = "installed"  # PASSIVE_MODES: the design's devices installed, or emulated by the actuators
    source: str = ""

    def effective_composition(self) -> bool:
        """The plant interface and the controller in one process (``hybrid-control-host``, the hot path an
        in-process call): as set, else free-running, where the 1 ms of a 1 kHz sample is less than the DDS round
        trip between two processes; lock-step runs keep separate processes (validated)."""
        if self.composition is not None:
            return bool(self.composition)
        return not self.lockstep

    def effective_monitor_rate(self) -> float:
        """Rate (Hz) of the monitoring topics (``structure/response``, ``structure/ground_acceleration``,
        ``controller/floor_forces``, ``actuators/tendon_tension``): as set, else every sample (0) in lock-step and
        ``FREE_RUNNING_MONITOR_RATE_HZ`` free-running, where the hot path must stay one message each way (the
        table comes from the plant's own record either way)."""
        if self.monitor_rate is not None:
            return float(self.monitor_rate)
        return 0.0 if self.lockstep else min(FREE_RUNNING_MONITOR_RATE_HZ, float(self.sample_rate))

    def effective_realtime_priority(self) -> int:
        """``SCHED_FIFO`` priority of the plant and controller threads: as set, else ``FREE_RUNNING_RT_PRIORITY``
        free-running (where the OS permits; reported, never required) and 0 (off) in lock-step, which needs none."""
        if self.realtime_priority is not None:
            return int(self.realtime_priority)
        return 0 if self.lockstep else FREE_RUNNING_RT_PRIORITY

    def ground_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`structure_sim.ground_motion.make_ground_motion` (same as the sim's)."""
        g = self.ground_motion
        pga = float(g.get("pga", 0.0) or 0.0)
        pga_g = float(g.get("pga_g", 0.0) or 0.0)
        if pga_g > 0:
            pga = pga_g * G_STD
        return {"dt": 1.0 / self.sample_rate, "duration": float(g.get("duration", 0.0) or 0.0),
                "pga": pga if pga > 0 else None, "time_scale": float(g.get("time_scale", 1.0)),
                "component": str(g.get("component", "hor1")), "seed": int(g.get("seed", 0)),
                "path": str(g.get("file", "")), "file_units": str(g.get("file_units", "m/s^2"))}

    def sim_ground_params(self) -> dict[str, Any]:
        g = self.ground_motion
        out: dict[str, Any] = {"ground_motion": str(g.get("kind", "el_centro")),
                               "component": str(g.get("component", "hor1")),
                               "time_scale": float(g.get("time_scale", 1.0)),
                               "duration": float(g.get("duration", 0.0) or 0.0), "seed": int(g.get("seed", 0))}
        if g.get("pga_g"):
            out["pga_g"] = float(g["pga_g"])
        elif g.get("pga"):
            out["pga"] = float(g["pga"])
        if g.get("file"):
            out["ground_motion_file"] = str(g["file"])
            out["file_units"] = str(g.get("file_units", "m/s^2"))
        return out


#: The keys of a testbed config file (an unknown key is an error naming the nearest valid one: a typo must not
#: silently run the defaults), of its ``design:`` and its ``ground_motion:`` section.  docs/config.md documents
#: each (tests/test_testbed_config_strict.py checks both ways).
CONFIG_KEYS = ("name", "model", "design", "ground_motion", "sample_rate", "lockstep", "lockstep_timeout",
               "real_time_factor", "discretisation", "startup_timeout", "run_timeout", "plant", "record", "namespace",
               "cpu_affinity", "monitor_rate", "realtime_priority", "composition", "arm",
               "passive")
DESIGN_KEYS = ("file", "mode", "gamma1")
GROUND_MOTION_KEYS = ("kind", "component", "pga", "pga_g", "time_scale", "duration", "seed", "file", "file_units")
#: :class:`TestbedConfig` field -> the config key it comes from (``None``: set by the loader, not a key).
FIELD_KEYS: dict[str, str | None] = {
    "name": "name", "model": "model", "design_file": "design.file", "design_mode": "design.mode",
    "gamma1": "design.gamma1", "ground_motion": "ground_motion", "sample_rate": "sample_rate", "lockstep": "lockstep",
    "lockstep_timeout": "lockstep_timeout", "real_time_factor": "real_time_factor",
    "discretisation": "discretisation", "startup_timeout": "startup_timeout", "run_timeout": "run_timeout",
    "plant": "plant", "record": "record", "namespace": "namespace", "cpu_affinity": "cpu_affinity",
    "monitor_rate": "monitor_rate", "realtime_priority": "realtime_priority", "composition": "composition",
    "arm": "arm", "passive": "passive", "source": None}
#: Values of ``arm`` (``--arm``): ``auto`` arms the plant and the controller before the first sample once they are
#: configured; ``manual`` runs in shadow until the operator arms (hybrid_testbed.run).
ARM_MODES = ("auto", "manual")
#: Values of ``passive`` (``--passive``): the design's passive devices ``p`` are ``installed`` in the building (the
#: sim and the fake DAQ simulate them; the report lists them for the operator), or ``emulated`` by the actuators
#: (the building is bare; the controller adds ``-k_i drift_i - c_i drift_rate_i``, active_controller.passive_emulation).
PASSIVE_MODES = ("installed", "emulated")


def _pos(v: Any, where: str, allow_zero: bool = False) -> float:
    """``v`` as a finite number > 0 (``>= 0`` with ``allow_zero``); a bool or a string is no number."""
    if isinstance(v, (bool, str)) or v is None:
        raise ConfigError(f"{where}: expected a number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a number, got {v!r}") from None
    if not math.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        raise ConfigError(f"{where}: must be a finite number {'>=' if allow_zero else '>'} 0, got {v!r}")
    return f


def _opt_bool(v: Any, where: str) -> bool | None:
    if v is None or isinstance(v, bool):
        return v
    raise ConfigError(f"{where}: expected true, false or nothing (automatic), got {v!r}")


def _bool(v: Any, where: str) -> bool:
    if isinstance(v, bool):
        return v
    raise ConfigError(f"{where}: expected true or false, got {v!r}")


def _str(v: Any, where: str, empty_ok: bool = True) -> str:
    """``v`` as a string (``None`` = ''); a number or a mapping is refused."""
    if v is None:
        v = ""
    if not isinstance(v, str) or (not empty_ok and not v):
        raise ConfigError(f"{where}: expected {'a' if empty_ok else 'a non-empty'} string, got {v!r}")
    return v


def _int_in(v: Any, where: str, lo: int, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
        rng = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ConfigError(f"{where}: must be an integer {rng}, got {v!r}")
    return v


def _check_ground_motion(gm: dict[str, Any]) -> dict[str, Any]:
    """The ``ground_motion:`` section, every value of the right type (ranges: :func:`validate_config`)."""
    check_keys(gm, GROUND_MOTION_KEYS, "ground_motion", error=ConfigError)
    for key in ("kind", "component", "file", "file_units"):
        if key in gm:
            _str(gm[key], f"ground_motion.{key}", empty_ok=key == "file")
    if "seed" in gm:
        _int_in(gm["seed"], "ground_motion.seed", 0)
    return dict(gm)


def _resolve(path: str, base: Path) -> str:
    return path if not path or Path(path).is_absolute() else str(base / path)


def _read_mapping(name_or_path: str) -> tuple[dict[str, Any], str, Path]:
    """The config's YAML mapping, its source (``path`` / ``built-in NAME``) and the directory its relative paths
    are resolved against (the file's; the current directory for a built-in)."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ConfigError(f"config: file {name_or_path!r} does not exist")
        text, src, base = path.read_text(), str(path), path.resolve().parent
    else:
        res = resources.files("hybrid_testbed") / "data" / "testbed" / f"{name_or_path}.yaml"
        if not res.is_file():
            raise ConfigError(f"config: {name_or_path!r} is neither a file nor a built-in config ({builtin_configs()})")
        text, src, base = res.read_text(), f"built-in {name_or_path}", Path.cwd()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"config {src}: cannot parse: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config {src}: expected a mapping of the keys of docs/config.md, got {type(data).__name__}")
    if "floors" in data:  # a building model (hybrid_common.model's file format), not a testbed config
        raise ConfigError(f"config {src}: this is a building model file (it has floors:), not a testbed config; "
                          f"name it in a config as `model: {name_or_path}`, or run `hybrid-testbed --model "
                          f"{name_or_path}` (docs/config.md)")
    return data, src, base


def load_config(name_or_path: str) -> TestbedConfig:
    """A built-in config by name or a YAML file (schema: docs/config.md; built-ins: ``data/testbed/*.yaml``).

    Strict: an unknown key (also in ``design:`` and ``ground_motion:``) names its place and the nearest valid key,
    a value of the wrong type or out of range names the field and the allowed range (:class:`ConfigError`); a
    building model file given as a config is refused with the hint to name it as ``model:``."""
    data, src, base = _read_mapping(name_or_path)
    try:
        cfg = _config_from_mapping(data, Path(name_or_path).stem, base)
        validate_config(cfg)
    except ConfigError as exc:
        raise ConfigError(f"config {src}: {exc}") from None
    cfg.source = src
    return cfg


def _model_sample_rate(model: str) -> float:
    """The rate (Hz) the testbed runs ``model`` at (its model file's ``sample_rate``): a config without
    ``sample_rate`` uses it.  An unloadable model falls back to the default here; the run reports the model error."""
    try:
        return load_model(model).testbed_sample_rate
    except ModelError:
        return DEFAULT_SAMPLE_RATE_HZ


def _config_from_mapping(data: dict[str, Any], stem: str, base: Path) -> TestbedConfig:
    check_keys(data, CONFIG_KEYS, "", error=ConfigError)
    design = data.get("design", {}) or {}
    if isinstance(design, str):
        design = {"file": design}
    if not isinstance(design, dict):
        raise ConfigError(f"design: expected {{file: path}} or {{mode, gamma1}}, got {design!r}")
    check_keys(design, DESIGN_KEYS, "design", error=ConfigError)
    gm = data.get("ground_motion", {}) or {}
    if not isinstance(gm, dict):
        raise ConfigError(f"ground_motion: expected a mapping of {', '.join(GROUND_MOTION_KEYS)}, got {gm!r}")
    model = _str(data.get("model", DEFAULT_MODEL), "model", empty_ok=False)
    if model.endswith((".yaml", ".yml")):  # a model file: relative to the config, as design.file and record
        model = _resolve(model, base)
    opt = data.get
    gm = _check_ground_motion(gm)
    if gm.get("file"):  # a (t, a_g) file: relative to the config too
        gm["file"] = _resolve(gm["file"], base)
    cfg = TestbedConfig(
        name=_str(opt("name", stem), "name", empty_ok=False), model=model,
        design_file=_resolve(_str(design.get("file", ""), "design.file"), base),
        design_mode=_str(design.get("mode", "hybrid"), "design.mode"),
        gamma1=_pos(design.get("gamma1", 10.0), "design.gamma1"), ground_motion=gm,
        sample_rate=(_model_sample_rate(model) if opt("sample_rate") is None
                     else _pos(opt("sample_rate"), "sample_rate")),
        lockstep=_bool(opt("lockstep", True), "lockstep"),
        lockstep_timeout=_pos(opt("lockstep_timeout", 2.0), "lockstep_timeout"),
        real_time_factor=_pos(opt("real_time_factor", 1.0), "real_time_factor"),
        discretisation=_str(opt("discretisation", "zoh"), "discretisation"),
        startup_timeout=_pos(opt("startup_timeout", 60.0), "startup_timeout"),
        run_timeout=_pos(opt("run_timeout", 0.0), "run_timeout", allow_zero=True),
        plant=_str(opt("plant", "sim"), "plant") or "sim", record=_resolve(_str(opt("record", ""), "record"), base),
        namespace=_str(opt("namespace", ""), "namespace"),
        cpu_affinity=_opt_bool(opt("cpu_affinity"), "cpu_affinity"),
        monitor_rate=(None if opt("monitor_rate") is None
                      else _pos(opt("monitor_rate"), "monitor_rate", allow_zero=True)),
        realtime_priority=(None if opt("realtime_priority") is None
                           else _int_in(opt("realtime_priority"), "realtime_priority", 0, 99)),
        composition=_opt_bool(opt("composition"), "composition"),
        arm=_choice(opt("arm", "auto"), "arm", ARM_MODES),
        passive=_choice(opt("passive", "installed"), "passive", PASSIVE_MODES))
    return cfg


def _choice(v: Any, where: str, choices: tuple[str, ...]) -> str:
    if v not in choices:
        raise ConfigError(f"{where}: must be one of {', '.join(choices)}, got {v!r}")
    return str(v)


_NS_TOKEN = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def check_namespace(ns: str, where: str) -> str:
    """A ROS namespace without its leading/trailing ``/`` ('' = the default one); tokens of letters, digits and
    ``_`` starting with a letter, joined by ``/``."""
    ns = ns.strip().strip("/")
    if ns and not all(_NS_TOKEN.fullmatch(tok) for tok in ns.split("/")):
        raise ConfigError(f"{where}: {ns!r} is not a ROS namespace (tokens of letters, digits and _ starting with "
                          "a letter, separated by /)")
    return ns


def validate_config(cfg: TestbedConfig) -> None:
    """Raise :class:`ConfigError` for an invalid field of ``cfg``."""
    if cfg.design_mode not in ("active", "passive", "hybrid"):
        raise ConfigError(f"design.mode: must be active, passive or hybrid, got {cfg.design_mode!r}")
    if cfg.discretisation not in ("zoh", "tustin"):
        raise ConfigError(f"discretisation: must be zoh or tustin, got {cfg.discretisation!r}")
    if cfg.plant not in PLANTS:
        raise ConfigError(f"plant: must be sim or bridge, got {cfg.plant!r}")
    cfg.namespace = check_namespace(cfg.namespace, "namespace")
    if cfg.composition and cfg.lockstep:
        raise ConfigError("composition: true needs a free-running run (lockstep: false / --no-lockstep); a "
                          "lock-step plant steps on each command message, so lock-step runs use separate processes")
    if cfg.record:
        if not cfg.record.endswith(".mcap"):
            raise ConfigError(f"record: expected a FILE.mcap path, got {cfg.record!r}")
        if Path(cfg.record).is_dir():
            raise ConfigError(f"record: {cfg.record!r} is a directory, expected a FILE.mcap path")
    g = cfg.ground_motion
    for key in ("pga", "pga_g", "duration"):
        if key in g and g[key] is not None:
            _pos(g[key], f"ground_motion.{key}", allow_zero=True)
    if "time_scale" in g:
        _pos(g["time_scale"], "ground_motion.time_scale")
    if g.get("pga") and g.get("pga_g"):
        raise ConfigError("ground_motion: give pga or pga_g, not both")


def apply_overrides(cfg: TestbedConfig, args: argparse.Namespace) -> TestbedConfig:
    """``cfg`` with the command-line options (and ``$HYBRID_TESTBED_PLANT``) applied, validated."""
    if args.model:
        if args.sample_rate is None and cfg.sample_rate == _model_sample_rate(cfg.model):
            cfg.sample_rate = _model_sample_rate(args.model)  # the config ran at its model's rate: so does this one
        cfg.model = args.model
    if args.design:
        cfg.design_file = str(Path(args.design).resolve())
    if args.mode:
        cfg.design_mode, cfg.design_file = args.mode, ""
    if args.gamma1 is not None:
        cfg.gamma1 = _pos(args.gamma1, "--gamma1")
        if not args.design:
            cfg.design_file = ""
    if args.ground_motion:
        cfg.ground_motion["kind"] = args.ground_motion
    if args.pga is not None:
        cfg.ground_motion["pga"] = _pos(args.pga, "--pga", allow_zero=True)
        cfg.ground_motion.pop("pga_g", None)
    if args.pga_g is not None:
        cfg.ground_motion["pga_g"] = _pos(args.pga_g, "--pga-g", allow_zero=True)
        cfg.ground_motion.pop("pga", None)
    if args.time_scale is not None:
        cfg.ground_motion["time_scale"] = _pos(args.time_scale, "--time-scale")
    if args.duration is not None:
        cfg.ground_motion["duration"] = _pos(args.duration, "--duration", allow_zero=True)
    if args.sample_rate is not None:
        cfg.sample_rate = _pos(args.sample_rate, "--sample-rate")
    if args.no_lockstep:
        cfg.lockstep = False
    if args.real_time_factor is not None:
        cfg.real_time_factor = _pos(args.real_time_factor, "--real-time-factor")
    env_plant = os.environ.get(PLANT_ENV, "").strip()
    if args.plant:
        cfg.plant = args.plant
    elif env_plant:
        if env_plant not in PLANTS:
            raise ConfigError(f"{PLANT_ENV}: must be sim or bridge, got {env_plant!r}")
        cfg.plant = env_plant
    if getattr(args, "cpu_affinity", None) is not None:
        cfg.cpu_affinity = bool(args.cpu_affinity)
    if getattr(args, "realtime_priority", None) is not None:
        if not 0 <= args.realtime_priority <= 99:
            raise ConfigError(f"--realtime-priority: must be in [0, 99] (0 = off), got {args.realtime_priority}")
        cfg.realtime_priority = int(args.realtime_priority)
    if getattr(args, "monitor_rate", None) is not None:
        cfg.monitor_rate = _pos(args.monitor_rate, "--monitor-rate", allow_zero=True)
    if getattr(args, "composition", None) is not None:
        cfg.composition = bool(args.composition)
    if getattr(args, "passive", None) is not None:
        cfg.passive = _choice(args.passive, "--passive", PASSIVE_MODES)
    if getattr(args, "arm", None) is not None:
        cfg.arm = _choice(args.arm, "--arm", ARM_MODES)
    if getattr(args, "namespace", None) is not None:
        cfg.namespace = check_namespace(args.namespace, "--namespace")
    if args.record:
        cfg.record = str(Path(args.record).resolve())
    validate_config(cfg)
    return cfg
