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
from active_controller.parameters import CONTROLLER_PARAMETERS
from hybrid_common.constants import DEFAULT_BRIDGE_PORT, DEFAULT_DAQ_PORT, DEFAULT_MODEL, DEFAULT_SAMPLE_RATE_HZ, G_STD
from hybrid_common.evaluation_model import load_evaluation_model
from hybrid_common.model import ModelError, check_keys, load_model
from hybrid_common.params import find
from structure_sim.daq_codec import load_key
from structure_sim.daq_network import is_loopback
from structure_sim.parameters import BRIDGE_PARAMETERS, SIM_PARAMETERS

DEFAULT_CONFIG = "lu-skelton-5story"
PLANTS = ("sim", "bridge", "daq")
PLANT_ENV = "HYBRID_TESTBED_PLANT"
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")
#: ``identification``: the bare building (p = 0) with the zero controller, for ``hybrid-identify`` (``--excitation``)
DESIGN_MODES = ("active", "passive", "hybrid", "identification")
#: DAQ mode: how long the DAQ may be silent before the run ends (s), unless set (``daq_end_gap``).
DEFAULT_DAQ_END_GAP_S = 0.5


def _bridge_default(name: str) -> Any:  # noqa: ANN401 - the row's type
    """The default of a ``testbed_bridge`` parameter (:data:`structure_sim.parameters.BRIDGE_PARAMETERS`)."""
    row = find(BRIDGE_PARAMETERS, name)
    if row is None:
        raise KeyError(f"testbed_bridge has no parameter {name!r}")
    return row.default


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
    # DAQ mode (plant daq): a DAQ the launcher does not start, known by its address
    daq_host: str = "127.0.0.1"
    daq_port: int = DEFAULT_DAQ_PORT
    listen_host: str = "127.0.0.1"
    listen_port: int = DEFAULT_BRIDGE_PORT
    channel_map: str = ""  # '' = the model's default map
    allow_remote: bool = False
    daq_end_gap: float = DEFAULT_DAQ_END_GAP_S  # s of DAQ silence that end the run
    daq_key_file: str = ""  # the DAQ link's shared key file: --daq-key-file only, never a config key
    check_s: float = field(default_factory=lambda: float(_bridge_default("check_s")))
    tare_s: float = field(default_factory=lambda: float(_bridge_default("tare_s")))
    tare_limit_position: float = field(default_factory=lambda: float(_bridge_default("tare_limit_position")))
    tare_limit_velocity: float = field(default_factory=lambda: float(_bridge_default("tare_limit_velocity")))
    tare_limit_acceleration: float = field(default_factory=lambda: float(_bridge_default("tare_limit_acceleration")))
    evaluation_model: str = ""  # evaluation model (built-in name or file) the plant runs; '' = the design model
    live: str = ""  # [HOST:]PORT of hybrid-live's WebSocket feed (docs/live.md); '' = no live feed
    live_page: int = 0  # port of its page; 0 = the feed's PORT + 1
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
                "path": str(g.get("file", "")), "file_units": str(g.get("file_units", "m/s^2")),
                **({"excitation_band": tuple(g["band"])} if "band" in g else {}),
                **({"excitation_rms": float(g["rms"])} if "rms" in g else {})}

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
        if "band" in g:
            out["excitation_band_low"], out["excitation_band_high"] = (float(f) for f in g["band"])
        if "rms" in g:
            out["excitation_rms"] = float(g["rms"])
        if g.get("file"):
            out["ground_motion_file"] = str(g["file"])
            out["file_units"] = str(g.get("file_units", "m/s^2"))
        return out


#: The keys of a testbed config file (an unknown key is an error naming the nearest valid one: a typo must not
#: silently run the defaults), of its ``design:`` and its ``ground_motion:`` section.  docs/config.md documents
#: each (tests/unit/test_testbed_config_strict.py checks both ways).
CONFIG_KEYS = ("name", "model", "design", "ground_motion", "sample_rate", "lockstep", "lockstep_timeout",
               "real_time_factor", "discretisation", "startup_timeout", "run_timeout", "plant", "record", "namespace",
               "cpu_affinity", "monitor_rate", "realtime_priority", "composition", "arm", "passive", "daq_host",
               "daq_port", "listen_host", "listen_port", "channel_map", "allow_remote", "daq_end_gap", "pretest",
               "evaluation_model", "live", "live_page")
DESIGN_KEYS = ("file", "mode", "gamma1")
PRETEST_KEYS = ("check_s", "tare_s", "tare_limit_position", "tare_limit_velocity", "tare_limit_acceleration")
GROUND_MOTION_KEYS = ("kind", "component", "pga", "pga_g", "time_scale", "duration", "seed", "file", "file_units")
#: :class:`TestbedConfig` field -> the config key it comes from (``None``: set by the loader or a command-line option
#: only, not a key: ``daq_key_file``, a secret, is never in a config file).
FIELD_KEYS: dict[str, str | None] = {
    "name": "name", "model": "model", "design_file": "design.file", "design_mode": "design.mode",
    "gamma1": "design.gamma1", "ground_motion": "ground_motion", "sample_rate": "sample_rate", "lockstep": "lockstep",
    "lockstep_timeout": "lockstep_timeout", "real_time_factor": "real_time_factor",
    "discretisation": "discretisation", "startup_timeout": "startup_timeout", "run_timeout": "run_timeout",
    "plant": "plant", "record": "record", "namespace": "namespace", "cpu_affinity": "cpu_affinity",
    "monitor_rate": "monitor_rate", "realtime_priority": "realtime_priority", "composition": "composition",
    "daq_host": "daq_host", "daq_port": "daq_port", "listen_host": "listen_host", "listen_port": "listen_port",
    "channel_map": "channel_map", "allow_remote": "allow_remote", "daq_end_gap": "daq_end_gap",
    **{k: f"pretest.{k}" for k in PRETEST_KEYS},
    "evaluation_model": "evaluation_model", "arm": "arm", "passive": "passive", "live": "live",
    "live_page": "live_page", "source": None, "daq_key_file": None}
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
        try:
            text, src, base = path.read_text(), str(path), path.resolve().parent
        except UnicodeDecodeError as exc:
            raise ConfigError(f"config: {name_or_path!r} is not a text file ({exc.reason} at byte {exc.start})"
                              ) from None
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
    pretest = data.get("pretest", {}) or {}
    if not isinstance(pretest, dict):
        raise ConfigError(f"pretest: expected a mapping of {', '.join(PRETEST_KEYS)}, got {pretest!r}")
    check_keys(pretest, PRETEST_KEYS, "pretest", error=ConfigError)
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
        daq_host=_str(opt("daq_host", "127.0.0.1"), "daq_host", empty_ok=False),
        daq_port=_int_in(opt("daq_port", DEFAULT_DAQ_PORT), "daq_port", 1, 65535),
        listen_host=_str(opt("listen_host", "127.0.0.1"), "listen_host", empty_ok=False),
        listen_port=_int_in(opt("listen_port", DEFAULT_BRIDGE_PORT), "listen_port", 1, 65535),
        channel_map=_resolve(_str(opt("channel_map", ""), "channel_map"), base),
        allow_remote=_bool(opt("allow_remote", False), "allow_remote"),
        daq_end_gap=_pos(opt("daq_end_gap", DEFAULT_DAQ_END_GAP_S), "daq_end_gap"),
        evaluation_model=_evaluation_model_path(_str(opt("evaluation_model", ""), "evaluation_model"), base),
        arm=_choice(opt("arm", "auto"), "arm", ARM_MODES),
        passive=_choice(opt("passive", "installed"), "passive", PASSIVE_MODES),
        live=_str(opt("live", ""), "live"), live_page=_int_in(opt("live_page", 0), "live_page", 0, 65535))
    for key in PRETEST_KEYS:
        if key in pretest:
            setattr(cfg, key, _pos(pretest[key], f"pretest.{key}"))
    return cfg


def _evaluation_model_path(name_or_path: str, base: Path) -> str:
    """An evaluation model file relative to ``base`` (the config's directory; a built-in name stays a name)."""
    if name_or_path.endswith((".yaml", ".yml", ".json")):
        return _resolve(name_or_path, base)
    return name_or_path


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


def sample_rate_range() -> tuple[float, float]:
    """The sample rates (Hz) every node of a run takes: the intersection of the ``sample_rate`` ranges of the
    plant (``structure_sim``) and the controller (``active_controller``), from their parameter tables."""
    rows = [find(SIM_PARAMETERS, "sample_rate"), find(CONTROLLER_PARAMETERS, "sample_rate")]
    lows = [float(r.low) for r in rows if r is not None and r.low is not None]
    highs = [float(r.high) for r in rows if r is not None and r.high is not None]
    return max(lows), min(highs)


def validate_config(cfg: TestbedConfig) -> None:
    """Raise :class:`ConfigError` for an invalid field of ``cfg``."""
    lo, hi = sample_rate_range()
    if not lo <= cfg.sample_rate <= hi:  # at once, not when a node refuses it after the design (issue 18)
        raise ConfigError(f"sample_rate: must be in [{lo:g}, {hi:g}] Hz (the plant's and the controller's range), "
                          f"got {cfg.sample_rate:g}")
    if cfg.design_mode not in DESIGN_MODES:
        raise ConfigError(f"design.mode: must be one of {list(DESIGN_MODES)}, got {cfg.design_mode!r}")
    if cfg.discretisation not in ("zoh", "tustin"):
        raise ConfigError(f"discretisation: must be zoh or tustin, got {cfg.discretisation!r}")
    if cfg.plant not in PLANTS:
        raise ConfigError(f"plant: must be sim, bridge or daq, got {cfg.plant!r}")
    if cfg.plant == "daq":
        _validate_daq(cfg)
    cfg.namespace = check_namespace(cfg.namespace, "namespace")
    if cfg.composition and cfg.lockstep:
        raise ConfigError("composition: true needs a free-running run (lockstep: false / --no-lockstep); a "
                          "lock-step plant steps on each command message, so lock-step runs use separate processes")
    _validate_live(cfg)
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
    if "band" in g:
        band = g["band"]
        if not isinstance(band, (list, tuple)) or len(band) != 2:
            raise ConfigError(f"ground_motion.band: expected [low, high] in Hz, got {band!r}")
        lo, hi = _pos(band[0], "ground_motion.band[0]"), _pos(band[1], "ground_motion.band[1]")
        if not lo < hi < 0.5 * cfg.sample_rate:
            raise ConfigError(f"ground_motion.band: must be 0 < low < high < {0.5 * cfg.sample_rate:g} Hz (half the "
                              f"sample rate), got [{lo:g}, {hi:g}]")
    if "rms" in g:
        _pos(g["rms"], "ground_motion.rms")
    if cfg.evaluation_model:
        try:
            load_evaluation_model(cfg.evaluation_model)
        except ModelError as exc:
            raise ConfigError(f"evaluation_model: {exc}") from None



def _validate_daq(cfg: TestbedConfig) -> None:
    """DAQ mode: loopback addresses unless ``allow_remote``; a DAQ runs on its own clock (free-running, composed)."""
    for key in ("daq_host", "listen_host"):
        host = getattr(cfg, key)
        if not cfg.allow_remote and not is_loopback(host):
            raise ConfigError(f"{key}: {host!r} is not a loopback address; a DAQ on the network needs "
                              "allow_remote: true (--allow-remote)")
    if cfg.composition is False:
        raise ConfigError("composition: plant daq runs the bridge and the controller in one process "
                          "(composition: true or unset)")
    cfg.lockstep = False  # a DAQ streams on its own clock: nothing waits for the command
    if cfg.channel_map and not Path(cfg.channel_map).is_file():
        raise ConfigError(f"channel_map: file {cfg.channel_map!r} does not exist")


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
    if getattr(args, "excitation", None):
        # an identification run: the bare building, zero controller (hybrid-identify reads the plant record)
        cfg.ground_motion["kind"] = args.excitation
        cfg.design_mode, cfg.design_file = "identification", ""
    if getattr(args, "band", None) is not None:
        cfg.ground_motion["band"] = [float(f) for f in args.band]
    if getattr(args, "rms", None) is not None:
        cfg.ground_motion["rms"] = _pos(args.rms, "--rms")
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
            raise ConfigError(f"{PLANT_ENV}: must be one of {', '.join(PLANTS)}, got {env_plant!r}")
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
    if getattr(args, "live", None) is not None:
        cfg.live = str(args.live)
    if getattr(args, "live_page", None) is not None:
        cfg.live_page = _int_in(args.live_page, "--live-page", 1, 65535)
    _apply_daq_overrides(cfg, args)
    if getattr(args, "evaluation_model", None):
        cfg.evaluation_model = _evaluation_model_path(args.evaluation_model, Path.cwd())
    validate_config(cfg)
    return cfg


def _validate_live(cfg: TestbedConfig) -> None:
    """``live`` is ``''`` or ``[HOST:]PORT`` (PORT 1..65535); ``live_page`` is 0 (PORT + 1) or another port."""
    from .live_feed import LiveError, live_addresses

    if not cfg.live:
        if cfg.live_page:
            raise ConfigError(f"live_page: needs live ([HOST:]PORT of the feed), got live_page {cfg.live_page}")
        return
    try:
        live_addresses(cfg.live, cfg.live_page)
    except LiveError as exc:
        raise ConfigError(str(exc)) from None


def _apply_daq_overrides(cfg: TestbedConfig, args: argparse.Namespace) -> None:
    """``--daq-host``, ``--daq-port``, ``--listen-host``, ``--listen-port``, ``--channel-map``, ``--allow-remote``,
    ``--daq-end-gap``, ``--check-s``, ``--tare-s``, ``--daq-key-file`` (checked here: a key of 16-1024 bytes)."""
    for key in ("daq_host", "listen_host"):
        if getattr(args, key, None) is not None:
            setattr(cfg, key, _str(getattr(args, key), f"--{key.replace('_', '-')}", empty_ok=False))
    for key in ("daq_port", "listen_port"):
        if getattr(args, key, None) is not None:
            setattr(cfg, key, _int_in(getattr(args, key), f"--{key.replace('_', '-')}", 1, 65535))
    if getattr(args, "channel_map", None) is not None:
        cfg.channel_map = str(Path(args.channel_map).resolve()) if args.channel_map else ""
    if getattr(args, "allow_remote", None) is not None:
        cfg.allow_remote = bool(args.allow_remote)
    for key in ("daq_end_gap", "check_s", "tare_s"):
        if getattr(args, key, None) is not None:
            setattr(cfg, key, _pos(getattr(args, key), f"--{key.replace('_', '-')}"))
    if getattr(args, "daq_key_file", None):
        try:
            load_key(args.daq_key_file, "--daq-key-file")
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        cfg.daq_key_file = str(Path(args.daq_key_file).resolve())
