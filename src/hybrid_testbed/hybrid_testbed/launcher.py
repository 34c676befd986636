"""``hybrid-testbed``: run an earthquake on the ROS 2 node suite and compare uncontrolled / passive / hybrid.

From a testbed config (built-in ``lu-skelton-5story`` (default) or ``lab-5story-si``, or a YAML path) it

1. computes the design with the design engine (cached under ``$XDG_CACHE_HOME/hybrid-testbed``) or loads a
   design file;
2. starts the nodes as child processes through their console scripts -- ``hybrid-design-node`` (when installed),
   the plant, ``active-controller`` and, with ``--record FILE.mcap``, ``hybrid-record`` -- with the caller's
   environment plus ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (``--discovery-range SUBNET`` for a real testbed);
3. waits with the graph API until every node, publisher and subscription of docs/topic_contract.md is there and
   the recorder's subscriptions are matched, then opens the start gate (the plant waits for the recorder's
   ``/structure/sensors`` subscription);
4. records ``/structure/response``, ``/structure/ground_acceleration``, ``/actuators/command`` and
   ``/controller/floor_forces`` until the plant ends the record (``exit_on_end``);
5. stops the children (SIGINT, wait, SIGKILL after a timeout) and prints the summary table: peak/RMS drift, peak
   absolute acceleration, peak/RMS actuator force for the bare building and the passive-only design (both offline,
   :mod:`hybrid_testbed.testbed_summary`) and the recorded hybrid run.

The plant (``--plant``, config key ``plant``; the environment variable ``HYBRID_TESTBED_PLANT`` overrides the
config, ``--plant`` overrides both):

* ``sim`` (default): ``structure-sim`` (node ``structure_sim``); the design node pushes ``p`` to it.
* ``bridge``: ``fake-daq`` (a simulated building behind the UDP DAQ protocol of docs/daq_protocol.md, same model,
  design ``p``, ground motion, sample rate and duration as the sim would use; ``--lockstep`` when the run is
  lock-step) and ``testbed-bridge`` (node ``testbed_bridge``) pointing at it over loopback UDP ports chosen free.
  There is no ``/structure_sim`` node: the fake DAQ takes ``p`` from the design file at start and the design node
  runs with ``push_to_sim:=''`` (it pushes K only).  The record ends when the fake DAQ exits (``--exit-on-end``).
  As documented in docs/daq_protocol.md, ``/structure/response`` effort (absolute acceleration) at ``t_k`` is then
  the one before that sample's command acts, so the hybrid row's peak acceleration can differ slightly from a
  sim run; drifts, velocities and forces are the same.

``--record FILE.mcap`` (config key ``record``): ``hybrid-record`` writes the run's contract topics (the five of
docs/topic_contract.md plus ``/actuators/tendon_tension``) to a crash-safe MCAP file; the run starts only once its
subscriptions are matched (the plant also waits for its ``/structure/sensors`` subscription), and it is stopped
last, with SIGINT, so that it finishes the file.  The path is printed at the end (and is ``run.recording`` in the
JSON summary).

Exit codes: 0 run complete (also after Ctrl-C / SIGTERM, once everything is cleaned up); 1 a child failed or the
run is incomplete; 2 invalid config or arguments; 3 ``gamma1`` infeasible; 4 design failure.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from hybrid_common.constants import DEFAULT_SAMPLE_RATE_HZ, G_STD
from hybrid_common.design_io import Design, load_design
from hybrid_common.errors import ExitCode
from hybrid_common.model import ModelError, load_model

from . import testbed_summary as tsum

DEFAULT_CONFIG = "lu-skelton-5story"
NODE_SIM = "structure_sim"
NODE_BRIDGE = "testbed_bridge"
NODE_CTRL = "active_controller"
NODE_RECORD = "hybrid_record"
PLANTS = ("sim", "bridge")
PLANT_ENV = "HYBRID_TESTBED_PLANT"
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")


class ConfigError(ValueError):
    """Invalid testbed config or arguments; the message names the field."""


class ChildFailed(RuntimeError):
    """A node process exited unexpectedly."""


# ----------------------------------------------------------------------------------------------
# Config
# ----------------------------------------------------------------------------------------------


def builtin_configs() -> list[str]:
    root = resources.files("hybrid_testbed") / "data" / "testbed"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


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
    source: str = ""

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


def _pos(v: Any, where: str, allow_zero: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a number, got {v!r}") from None
    if not math.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        raise ConfigError(f"{where}: must be a finite number {'>=' if allow_zero else '>'} 0, got {v!r}")
    return f


def load_config(name_or_path: str) -> TestbedConfig:
    """A built-in config by name or a YAML file (see ``hybrid_design/data/testbed/*.yaml``)."""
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
        raise ConfigError(f"config {src}: expected a mapping")
    design = data.get("design", {}) or {}
    if isinstance(design, str):
        design = {"file": design}
    if not isinstance(design, dict):
        raise ConfigError("design: expected {file: path} or {mode, gamma1}")
    dfile = str(design.get("file", "") or "")
    if dfile and not Path(dfile).is_absolute():
        dfile = str(base / dfile)
    gm = data.get("ground_motion", {}) or {}
    if not isinstance(gm, dict):
        raise ConfigError("ground_motion: expected a mapping {kind, component, pga|pga_g, time_scale, duration}")
    cfg = TestbedConfig(
        name=str(data.get("name", path.stem)), model=str(data.get("model", "lu-skelton-5story")),
        design_file=dfile, design_mode=str(design.get("mode", "hybrid")),
        gamma1=_pos(design.get("gamma1", 10.0), "design.gamma1"), ground_motion=dict(gm),
        sample_rate=_pos(data.get("sample_rate", DEFAULT_SAMPLE_RATE_HZ), "sample_rate"),
        lockstep=bool(data.get("lockstep", True)),
        lockstep_timeout=_pos(data.get("lockstep_timeout", 2.0), "lockstep_timeout"),
        real_time_factor=_pos(data.get("real_time_factor", 1.0), "real_time_factor"),
        discretisation=str(data.get("discretisation", "zoh")),
        startup_timeout=_pos(data.get("startup_timeout", 60.0), "startup_timeout"),
        run_timeout=_pos(data.get("run_timeout", 0.0), "run_timeout", allow_zero=True),
        plant=str(data.get("plant", "sim") or "sim"), record=str(data.get("record", "") or ""), source=src)
    if cfg.record and not Path(cfg.record).is_absolute():
        cfg.record = str(base / cfg.record)
    validate_config(cfg)
    return cfg


def validate_config(cfg: TestbedConfig) -> None:
    if cfg.design_mode not in ("active", "passive", "hybrid"):
        raise ConfigError(f"design.mode: must be active, passive or hybrid, got {cfg.design_mode!r}")
    if cfg.discretisation not in ("zoh", "tustin"):
        raise ConfigError(f"discretisation: must be zoh or tustin, got {cfg.discretisation!r}")
    if cfg.plant not in PLANTS:
        raise ConfigError(f"plant: must be sim or bridge, got {cfg.plant!r}")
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
    if args.model:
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
    if args.record:
        cfg.record = str(Path(args.record).resolve())
    validate_config(cfg)
    return cfg


# ----------------------------------------------------------------------------------------------
# Design
# ----------------------------------------------------------------------------------------------


def _cache_dir() -> Path:
    root = os.environ.get("HYBRID_TESTBED_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "hybrid-testbed")
    return Path(root)


def ensure_design(cfg: TestbedConfig, workdir: Path, use_cache: bool = True, log=print) -> Path:  # noqa: ANN001
    """Path of the design file: the configured file, or one computed with the design engine (cached)."""
    if cfg.design_file:
        if not Path(cfg.design_file).is_file():
            raise ConfigError(f"design file {cfg.design_file!r} does not exist")
        return Path(cfg.design_file)
    from hybrid_design.cli import build_parser, run

    model = load_model(cfg.model)
    key = hashlib.sha256(json.dumps({"model": model.to_dict(), "mode": cfg.design_mode, "gamma1": cfg.gamma1},
                                    sort_keys=True).encode()).hexdigest()[:16]
    cached = _cache_dir() / f"{model.name}-{cfg.design_mode}-g{cfg.gamma1:g}-{key}.yaml"
    if use_cache and cached.is_file():
        try:
            load_design(cached)
            log(f"design: cached {cached}")
            return cached
        except (ModelError, OSError, KeyError, ValueError):
            pass
    out = workdir / "design.yaml"
    log(f"design: computing {cfg.design_mode} design of {model.name} for gamma1 = {cfg.gamma1:g} ...")
    argv = ["--model", cfg.model, "--mode", cfg.design_mode, "--gamma1", repr(cfg.gamma1), "--out", str(out),
            "--no-plots", "--quiet"]
    rc = run(build_parser().parse_args(argv))
    if rc != 0:
        raise ChildFailed(f"design: hybrid-design returned {rc} (passive mode: control is required?)")
    if use_cache:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            tmp = cached.with_suffix(f".tmp{os.getpid()}")
            shutil.copyfile(out, tmp)
            os.replace(tmp, cached)
        except OSError:
            pass
    return out


# ----------------------------------------------------------------------------------------------
# Child processes
# ----------------------------------------------------------------------------------------------


def _exe(name: str) -> str | None:
    here = Path(sys.executable).with_name(name)
    if here.is_file():
        return str(here)
    return shutil.which(name)


def _param_arg(key: str, value: Any) -> str:
    if isinstance(value, bool):
        v = "true" if value else "false"
    elif isinstance(value, float):
        v = repr(float(value))
    elif isinstance(value, int):
        v = str(value)
    else:
        v = str(value) or "''"  # an empty string in the override's YAML (a bare `key:=` does not parse)
    return f"{key}:={v}"


class Child:
    """A node process started through its console script, output to a log file, in its own session."""

    def __init__(self, name: str, exe: str, params: dict[str, Any], env: dict[str, str], log_dir: Path,
                 argv: list[str] | None = None) -> None:
        """``params``: ROS parameters (``--ros-args -p k:=v``); ``argv``: plain arguments instead (non-ROS tools)."""
        self.name = name
        if argv is not None:
            args = [exe, *argv]
        else:
            args = [exe, "--ros-args"]
            for k, v in params.items():
                args += ["-p", _param_arg(k, v)]
        self.args = args
        self.log_path = log_dir / f"{name}.log"
        self._log = self.log_path.open("w")
        prefix = []
        setpriv = shutil.which("setpriv")
        if setpriv:  # the child gets SIGTERM if the launcher dies without cleaning up (e.g. SIGKILL)
            prefix = [setpriv, "--pdeathsig", "SIGTERM", "--"]
        self.proc = subprocess.Popen(prefix + args, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.stopped_by_us = False

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait ``timeout`` s, then SIGKILL.  Returns the exit code."""
        if self.proc.poll() is None:
            self.stopped_by_us = True
            try:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5.0)
            except ProcessLookupError:
                pass
        self._log.close()
        return self.proc.returncode

    def tail(self, n: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct loopback UDP ports that were free a moment ago (bound to port 0, then released)."""
    import socket

    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def fake_daq_argv(cfg: TestbedConfig, design: Design, model_path: Path, daq_port: int, bridge_port: int) -> list[str]:
    """``fake-daq`` arguments for the run the sim would do: same model, design p, ground motion, rate, duration."""
    g = cfg.sim_ground_params()
    argv = ["--model", str(model_path), "--sample-rate", repr(float(cfg.sample_rate)),
            "--ground-motion", g["ground_motion"], "--component", g["component"],
            "--time-scale", repr(g["time_scale"]), "--duration", repr(g["duration"]), "--seed", str(g["seed"]),
            "--host", "127.0.0.1", "--port", str(daq_port), "--bridge-host", "127.0.0.1",
            "--bridge-port", str(bridge_port), "--exit-on-end", "--wait-for-bridge", "--wait-timeout", "0"]
    if "pga_g" in g:
        argv += ["--pga-g", repr(g["pga_g"])]
    elif "pga" in g:
        argv += ["--pga", repr(g["pga"])]
    if "ground_motion_file" in g:
        argv += ["--ground-motion-file", g["ground_motion_file"], "--file-units", g["file_units"]]
    for name, value in design.model.p_to_dict(design.p).items():
        argv += ["--p", f"{name}={float(value)!r}"]
    if cfg.lockstep:
        argv += ["--lockstep", "--lockstep-timeout", repr(float(cfg.lockstep_timeout))]
    else:
        argv += ["--real-time-factor", repr(float(cfg.real_time_factor))]
    return argv


def child_env(discovery_range: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    env["PYTHONUNBUFFERED"] = "1"
    return env


# ----------------------------------------------------------------------------------------------
# The run
# ----------------------------------------------------------------------------------------------


def _make_recorder(n_floors: int):  # noqa: ANN202 - rclpy imported lazily
    from geometry_msgs.msg import AccelStamped
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    class Recorder(Node):
        """Records the evaluation topics keyed by stamp (ns); its /structure/sensors subscription is the start gate."""

        def __init__(self) -> None:
            super().__init__("hybrid_testbed_recorder")
            # reader history deeper than the writers' (10): the middleware buffers if Python falls behind
            qos = QoSProfile(depth=2000)
            self.qos = qos
            self.response: dict[int, tuple[list[float], list[float], list[float]]] = {}
            self.ground: dict[int, float] = {}
            self.commands: dict[int, list[float]] = {}
            self.floor_forces: dict[int, list[float]] = {}
            self.sensor_stamps: list[int] = []
            self.floor_names: list[str] = []
            self.actuator_names: list[str] = []
            self.input_names: list[str] = []
            self.last_stamp_ns = 0
            self.subs = [
                self.create_subscription(JointState, "/structure/response", self._on_response, qos),
                self.create_subscription(AccelStamped, "/structure/ground_acceleration", self._on_ground, qos),
                self.create_subscription(JointState, "/actuators/command", self._on_command, qos),
                self.create_subscription(JointState, "/controller/floor_forces", self._on_u, qos),
            ]
            self.gate = None

        @staticmethod
        def _ns(msg: Any) -> int:
            return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

        def _on_response(self, msg: Any) -> None:
            k = self._ns(msg)
            self.response[k] = (list(msg.position), list(msg.velocity), list(msg.effort))
            self.floor_names = list(msg.name)
            self.last_stamp_ns = max(self.last_stamp_ns, k)

        def _on_ground(self, msg: Any) -> None:
            self.ground[self._ns(msg)] = float(msg.accel.linear.x)

        def _on_command(self, msg: Any) -> None:
            self.commands[self._ns(msg)] = list(msg.effort)
            self.actuator_names = list(msg.name)

        def _on_u(self, msg: Any) -> None:
            self.floor_forces[self._ns(msg)] = list(msg.effort)
            self.input_names = list(msg.name)

        def _on_sensors(self, msg: Any) -> None:
            self.sensor_stamps.append(self._ns(msg))

        def open_gate(self) -> None:
            if self.gate is None:
                self.gate = self.create_subscription(JointState, "/structure/sensors", self._on_sensors, self.qos)

        def matched(self) -> bool:
            return all(s.get_publisher_count() > 0 for s in self.subs)

    return Recorder()


def graph_ready(node: Any, need_design_node: bool = False, plant_node: str = NODE_SIM,
                record_topics: tuple[str, ...] = ()) -> tuple[bool, str]:
    """Every endpoint of the run is in the graph (publishers/subscriptions by node name); returns (ok, missing).
    ``plant_node``: ``structure_sim`` or ``testbed_bridge``; ``record_topics``: topics ``hybrid_record`` must
    subscribe, each with a publisher in the graph."""
    def pubs(topic: str) -> set[str]:
        return {i.node_name for i in node.get_publishers_info_by_topic(topic)}

    def subs(topic: str) -> set[str]:
        return {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}

    P = plant_node
    need = [
        (P in pubs("/structure/sensors"), f"{P} publisher /structure/sensors"),
        (P in pubs("/structure/response"), f"{P} publisher /structure/response"),
        (P in pubs("/structure/ground_acceleration"), f"{P} publisher /structure/ground_acceleration"),
        (P in subs("/actuators/command"), f"{P} subscription /actuators/command"),
        (NODE_CTRL in subs("/structure/sensors"), "active_controller subscription /structure/sensors"),
        (NODE_CTRL in pubs("/actuators/command"), "active_controller publisher /actuators/command"),
        (NODE_CTRL in pubs("/controller/floor_forces"), "active_controller publisher /controller/floor_forces"),
        (node.matched(), "recorder subscriptions matched"),
    ]
    for topic in record_topics:
        need.append((NODE_RECORD in subs(topic) and bool(pubs(topic)), f"hybrid_record subscription {topic} matched"))
    missing = [what for ok, what in need if not ok]
    return not missing, ", ".join(missing)


def _spin_for(executor: Any, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        _spin_once(executor, min(0.05, max(0.0, end - time.monotonic())))


def _bridge_log_facts(daq_text: str, bridge_text: str) -> dict[str, Any]:
    """The facts of :func:`_sim_log_facts` from the fake DAQ's and the bridge's exit summaries."""
    out: dict[str, Any] = {}
    for line in daq_text.splitlines():
        if line.startswith("fake_daq summary: "):
            with _suppress():
                d = json.loads(line.split(": ", 1)[1])
                out["sim_samples"], out["lockstep_timeouts"] = int(d["samples"]), int(d["lockstep_timeouts"])
    for line in bridge_text.splitlines():
        if line.startswith("testbed_bridge summary: "):
            with _suppress():
                c = json.loads(line.split(": ", 1)[1])["commands"]
                out["commands_accepted"], out["commands_malformed"], out["commands_clipped"] = (
                    int(c["accepted"]), int(c["malformed"]), int(c["clipped"]))
    return out


def _sim_log_facts(text: str) -> dict[str, Any]:
    import re

    out: dict[str, Any] = {}
    m = re.search(r"record finished: (\d+) samples.*?lockstep timeouts (\d+)", text)
    if m:
        out["sim_samples"] = int(m.group(1))
        out["lockstep_timeouts"] = int(m.group(2))
    m = re.search(r"commands accepted (\d+), malformed (\d+), clipped (\d+)", text)
    if m:
        out["commands_accepted"], out["commands_malformed"], out["commands_clipped"] = map(int, m.groups())
    return out


@dataclass
class RunResult:
    recorded: tsum.RecordedRun | None
    wall_s: float
    exit_codes: dict[str, int | None]
    failures: list[str]
    interrupted: bool
    facts: dict[str, Any]
    recording: str = ""  # the MCAP file written by hybrid-record ('' = none)


def _raise_terminate(signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


_STOP_SIGNAL: list[int] = []  # set by _request_stop while the nodes run


def _request_stop(signum: int, _frame: Any) -> None:
    """Signal handler while the nodes run: only a flag.  A KeyboardInterrupt raised asynchronously could land inside
    an rclpy (pybind11) call and come out as an unrelated error; the loops raise it themselves (:func:`_spin_once`)."""
    _STOP_SIGNAL.append(signum)


def _spin_once(executor: Any, timeout: float) -> None:
    executor.spin_once(timeout_sec=timeout)
    if _STOP_SIGNAL:
        raise KeyboardInterrupt(f"signal {_STOP_SIGNAL[0]}")


def run_testbed(cfg: TestbedConfig, design_path: Path, design: Design, n_samples: int, env: dict[str, str],
                workdir: Path, log=print, use_design_node: str = "auto", progress: bool = True) -> RunResult:  # noqa: ANN001
    """Start the children, record the run, stop everything.  Catches Ctrl-C (``interrupted``)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    log_dir = workdir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    children: list[Child] = []
    failures: list[str] = []
    interrupted = False
    recorder = executor = None
    t_start = time.monotonic()
    t_run = None
    plant: list[Child] = []  # sim, or [fake_daq, bridge]
    source = ctrl = dnode = rec_child = None  # source: the child that ends the record (sim / fake DAQ)
    bridge_mode = cfg.plant == "bridge"
    plant_node = NODE_BRIDGE if bridge_mode else NODE_SIM
    record_topics: tuple[str, ...] = ()
    recorder_lost = False
    _STOP_SIGNAL.clear()
    old_handlers = {sig: signal.signal(sig, _request_stop) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        if _STOP_SIGNAL:
            raise KeyboardInterrupt
        exe_ctrl = _exe("active-controller")
        plant_exes = ("fake-daq", "testbed-bridge") if bridge_mode else ("structure-sim",)
        exe_plant = {name: _exe(name) for name in plant_exes}
        missing_exe = [name for name, exe in exe_plant.items() if not exe] + ([] if exe_ctrl else ["active-controller"])
        if missing_exe:
            raise ChildFailed(f"console scripts {' / '.join(missing_exe)} not found (pip install -e src/...)")
        exe_design = _exe("hybrid-design-node") if use_design_node != "off" else None
        if use_design_node == "on" and not exe_design:
            raise ChildFailed("--design-node on: console script hybrid-design-node not found")
        exe_record = None
        if cfg.record:
            exe_record = _exe("hybrid-record")
            if not exe_record:
                raise ChildFailed("--record: console script hybrid-record not found (pip install -e src/hybrid_design)")
            from .recorder_node import DEFAULT_TOPICS

            record_topics = tuple(DEFAULT_TOPICS)
        # subscribers on /structure/sensors before the plant starts: the controller, the launcher's start gate
        # and hybrid-record (which subscribes /structure/sensors too)
        n_wait = 2 + (1 if cfg.record else 0)
        ctrl_params: dict[str, Any] = {"design_file": str(design_path), "sample_rate": float(cfg.sample_rate),
                                       "discretisation": cfg.discretisation}
        sim_clock = cfg.lockstep or cfg.real_time_factor != 1.0
        if sim_clock:
            ctrl_params["use_sim_time"] = True  # staleness is judged on the simulation clock
        if cfg.record:
            # stopped last (after the plant and the controller), so it is started first
            # a deep reader history (the launcher's own recorder has 2000 too): no drops when Python falls behind
            rec_child = Child("hybrid_record", exe_record, {"output": cfg.record, "queue_depth": 2000}, env, log_dir)
            children.append(rec_child)
        if bridge_mode:
            model_path = workdir / "logs" / "fake_daq_model.yaml"
            model_path.write_text(yaml.safe_dump(design.model.to_dict(), sort_keys=False))
            bridge_port, daq_port = free_udp_ports(2)
            bridge_params: dict[str, Any] = {
                "design_file": str(design_path), "sample_rate": float(cfg.sample_rate),
                "listen_host": "127.0.0.1", "listen_port": bridge_port, "daq_host": "127.0.0.1",
                "daq_port": daq_port, "wait_for_subscribers": n_wait, "clock": "sim" if sim_clock else "wall",
                "lockstep": bool(cfg.lockstep)}
            if cfg.lockstep:  # a lock-step DAQ is silent while it waits: stale only after a lock-step timeout
                bridge_params["stale_periods"] = max(5.0, float(cfg.lockstep_timeout) * float(cfg.sample_rate))
            bridge = Child(NODE_BRIDGE, exe_plant["testbed-bridge"], bridge_params, env, log_dir)
            daq = Child("fake_daq", exe_plant["fake-daq"], {}, env, log_dir,
                        argv=fake_daq_argv(cfg, design, model_path, daq_port, bridge_port))
            plant = [daq, bridge]
            source = daq
        else:
            sim_params: dict[str, Any] = {"design_file": str(design_path), "sample_rate": float(cfg.sample_rate),
                                          **cfg.sim_ground_params(), "exit_on_end": True,
                                          "wait_for_subscribers": n_wait, "wait_timeout": 3600.0}
            if cfg.lockstep:
                sim_params.update(lockstep=True, lockstep_timeout=float(cfg.lockstep_timeout), clock="sim")
            elif cfg.real_time_factor != 1.0:
                sim_params.update(clock="sim", real_time_factor=float(cfg.real_time_factor))
            source = Child(NODE_SIM, exe_plant["structure-sim"], sim_params, env, log_dir)
            plant = [source]
        children += plant
        ctrl = Child("active_controller", exe_ctrl, ctrl_params, env, log_dir)
        children.append(ctrl)
        if exe_design:
            # with the bridge there is no /structure_sim: the fake DAQ has the design's p from the start
            dparams: dict[str, Any] = {"design_file": str(design_path)}
            if bridge_mode:
                dparams["push_to_sim"] = ""
            dnode = Child("hybrid_design_node", exe_design, dparams, env, log_dir)
            children.append(dnode)
        started = ", ".join(f"{c.args[0].rsplit('/', 1)[-1]} (pid {c.pid})" for c in children if c is not dnode)
        log(f"started {started}"
            + (f", hybrid-design-node (pid {dnode.pid})" if dnode else " (no hybrid-design-node installed: p and K "
               "from the design file)") + f"; plant {cfg.plant}; logs in {log_dir}")

        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        recorder = _make_recorder(design.model.n_floors)
        executor = SingleThreadedExecutor()
        executor.add_node(recorder)

        def check_children(phase: str) -> None:
            nonlocal recorder_lost
            for c in children:
                rc = c.poll()
                if rc is None or (c is source and phase == "run") or (c is dnode and rc == 0):
                    continue
                if c is rec_child and phase == "run":
                    if not recorder_lost:  # the run goes on; the recording ends there (the file stays readable)
                        recorder_lost = True
                        failures.append(f"hybrid_record exited with code {rc} during the run: the recording "
                                        f"{cfg.record} ends there:\n{c.tail()}")
                        log(f"warning: hybrid-record exited with code {rc}; the run continues without it")
                    continue
                raise ChildFailed(f"{c.name} exited with code {rc} during {phase}:\n{c.tail()}")

        deadline = time.monotonic() + cfg.startup_timeout
        missing = ""
        while True:
            _spin_once(executor, 0.05)
            check_children("start-up")
            ok, missing = graph_ready(recorder, plant_node=plant_node, record_topics=record_topics)
            if ok:
                break
            if time.monotonic() > deadline:
                raise ChildFailed(f"start-up: not ready after {cfg.startup_timeout:g} s, missing: {missing}")
        if dnode is not None:
            _wait_design_node(recorder, executor, design, dnode, deadline, log, push_p=not bridge_mode)
        _spin_for(executor, 0.5)  # both sides of every endpoint match (discovery is not simultaneous)
        recorder.open_gate()
        log(f"graph ready after {time.monotonic() - t_start:.1f} s; running {n_samples} samples "
            f"({(n_samples - 1) / cfg.sample_rate:g} s of {'lock-step sim' if cfg.lockstep else 'wall'} time)"
            + (f"; recording to {cfg.record}" if cfg.record else ""))
        t_run = time.monotonic()
        dt = 1.0 / cfg.sample_rate
        sim_dur = (n_samples - 1) * dt
        limit = cfg.run_timeout or (60.0 + (sim_dur / cfg.real_time_factor if not cfg.lockstep else 0.0)
                                    + n_samples * 0.05)
        last_progress = time.monotonic()
        while source.poll() is None:
            _spin_once(executor, 0.05)
            check_children("run")
            now = time.monotonic()
            if now - t_run > limit:
                raise ChildFailed(f"run: not finished after {limit:g} wall s")
            if progress and now - last_progress > 5.0:
                last_progress = now
                t_sim = recorder.last_stamp_ns * 1e-9 - (min(recorder.response) * 1e-9 if recorder.response else 0)
                log(f"  t = {t_sim:.2f} / {sim_dur:g} s ({len(recorder.response)} samples, "
                    f"{t_sim / (now - t_run):.2f} x real time)")
        _spin_for(executor, 0.5)  # the last reliable messages
        check_children("run")
        if source.poll() != 0:
            failures.append(f"{source.name} exited with code {source.poll()}:\n{source.tail()}")
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
        log("interrupted: stopping the nodes")
    except ChildFailed as exc:
        failures.append(str(exc))
    finally:
        old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the clean-up short
        old_term = signal.signal(signal.SIGTERM, signal.SIG_IGN)
        wall = time.monotonic() - (t_run or t_start)
        codes: dict[str, int | None] = {}
        for c in reversed(children):  # hybrid-record (first started) last: it gets every message in flight
            was_dead = c.poll() is not None
            if c is rec_child and not was_dead and not interrupted and recorder is not None:
                _wait_recording(cfg.record, len(recorder.response), rec_child, log)
            codes[c.name] = c.stop()
            if c.stopped_by_us and codes[c.name] not in (0, -signal.SIGINT):
                failures.append(f"{c.name} exited with code {codes[c.name]} after SIGINT:\n{c.tail()}")
            elif c is rec_child and was_dead and not recorder_lost and codes[c.name] != 0:
                failures.append(f"hybrid_record exited with code {codes[c.name]}:\n{c.tail()}")
        if executor is not None:
            executor.shutdown()
        if recorder is not None:
            recorder.destroy_node()
        with _suppress():
            rclpy.try_shutdown()
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
    facts: dict[str, Any] = {}
    if bridge_mode and len(plant) == 2:
        facts = _bridge_log_facts(plant[0].log_path.read_text(errors="replace"),
                                  plant[1].log_path.read_text(errors="replace"))
    elif plant:
        facts = _sim_log_facts(plant[0].log_path.read_text(errors="replace"))
    recorded = None
    if recorder is not None:
        stamps = sorted(set(recorder.sensor_stamps) | set(recorder.response))
        m = design.model
        recorded = tsum.assemble_run(
            [s * 1e-9 for s in stamps], recorder.response, recorder.ground, recorder.commands, recorder.floor_forces,
            m.n_floors, len(m.actuators), len(m.control_floors), recorder.floor_names or
            [f"floor_{i}" for i in range(1, m.n_floors + 1)], recorder.actuator_names or [a.name for a in m.actuators],
            recorder.input_names or m.input_names)
    recording = cfg.record if rec_child is not None and Path(cfg.record).is_file() else ""
    return RunResult(recorded, wall, codes, failures, interrupted, facts, recording)


def _wait_recording(path: str, expected: int, rec_child: Child, log, timeout: float = 15.0) -> None:  # noqa: ANN001
    """Before hybrid-record is stopped: poll its (flushed, still unfinished) MCAP file until it holds as many
    ``/structure/response`` messages as the launcher received (it may lag behind the run), at most ``timeout`` s."""
    from .recording import RecordingError, read_messages

    end = time.monotonic() + timeout
    n = 0
    while rec_child.poll() is None:
        try:
            n = len(read_messages(path, ["/structure/response"], decode=False).messages)
        except (RecordingError, OSError, ValueError):
            n = 0
        if n >= expected or time.monotonic() > end:
            break
        time.sleep(0.25)  # the recorder flushes every 0.25 s
    if n < expected:
        log(f"warning: hybrid-record has {n} of {expected} /structure/response messages in {path} when stopped")


class _suppress:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: Any) -> bool:
        return True


def _wait_design_node(recorder: Any, executor: Any, design: Design, dnode: Child, deadline: float, log,  # noqa: ANN001
                      push_p: bool = True) -> None:
    """With a design node: wait until its log reports both start-up pushes (p to the sim, K to the controller)
    accepted, so that its pushes land before the first sample (a K switch mid-run would change the trajectory).
    ``push_p`` False (bridge plant, ``push_to_sim:=''``): only the K push."""
    import re

    ok_p = re.compile(r"push of design \S+ \(p\) to \S*structure_sim: accepted")
    ok_k = re.compile(r"push of design \S+ \(K\) to \S*active_controller: accepted")
    bad = re.compile(r"push of design \S+ \((p|K)\) to .*(rejected|not available|no answer|failed).*")
    while time.monotonic() < deadline:
        _spin_once(executor, 0.05)
        if dnode.poll() not in (None, 0):
            raise ChildFailed(f"hybrid_design_node exited with code {dnode.poll()}:\n{dnode.tail()}")
        text = dnode.log_path.read_text(errors="replace")
        m = bad.search(text)
        if m:
            raise ChildFailed(f"hybrid_design_node: {m.group(0)}")
        if (ok_p.search(text) or not push_p) and ok_k.search(text):
            log("design node pushed " + ("p to the sim and " if push_p else "") + "K to the controller (accepted)")
            return
    raise ChildFailed(f"start-up: the design node did not report its pushes:\n{dnode.tail()}")


# ----------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hybrid-testbed", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("config", nargs="?", default=None, help=f"built-in config name or YAML path (default "
                    f"{DEFAULT_CONFIG}; built-in: lu-skelton-5story, lab-5story-si)")
    ap.add_argument("--config", dest="config_opt", default=None, help="same as the positional config")
    ap.add_argument("--design", help="design file (overrides the config's design)")
    ap.add_argument("--model", help="model name or path (overrides the config's)")
    ap.add_argument("--mode", choices=("active", "passive", "hybrid"), help="compute a design in this mode")
    ap.add_argument("--gamma1", type=float, help="H-infinity limit for a computed design")
    ap.add_argument("--ground-motion", help="record name or kanai_tajimi / sine / none")
    ap.add_argument("--pga", type=float, help="peak ground acceleration in model units (m/s^2 for SI)")
    ap.add_argument("--pga-g", type=float, help="peak ground acceleration in g (SI models)")
    ap.add_argument("--time-scale", type=float, help="multiplies the record's time axis")
    ap.add_argument("--duration", type=float, help="simulated seconds (0 = whole record)")
    ap.add_argument("--sample-rate", type=float, help="sensor/controller rate (Hz)")
    ap.add_argument("--no-lockstep", action="store_true", help="free-running plant (wall clock or real_time_factor)")
    ap.add_argument("--real-time-factor", type=float, help="free-running sim-clock speed (with --no-lockstep)")
    ap.add_argument("--discovery-range", default="LOCALHOST", type=str.upper, choices=DISCOVERY_RANGES,
                    help="ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes (SUBNET for a real testbed)")
    ap.add_argument("--plant", choices=PLANTS, default=None,
                    help=f"plant: structure-sim, or fake-daq behind testbed-bridge (default: ${PLANT_ENV}, else the "
                    f"config's plant, else sim)")
    ap.add_argument("--record", metavar="FILE.mcap", help="record the run's contract topics to MCAP (hybrid-record)")
    ap.add_argument("--design-node", choices=("auto", "on", "off"), default="auto",
                    help="start hybrid-design-node (auto: when installed)")
    ap.add_argument("--out", type=Path, help="directory for the recorded run (CSV, NPZ), summary.json and logs")
    ap.add_argument("--json", action="store_true", help="print one machine-readable summary to stdout")
    ap.add_argument("--no-cache", action="store_true", help="recompute the design even if cached")
    ap.add_argument("--list-configs", action="store_true", help="list the built-in configs and exit")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.list_configs:
        print("\n".join(builtin_configs()))
        return 0
    # SIGTERM / SIGHUP leave like Ctrl-C: clean up, exit 0
    signal.signal(signal.SIGTERM, _raise_terminate)
    signal.signal(signal.SIGHUP, _raise_terminate)
    quiet = args.quiet

    def log(msg: str) -> None:
        if not quiet:
            print(f"hybrid-testbed: {msg}", file=sys.stderr, flush=True)

    tmp = None
    try:
        cfg = apply_overrides(load_config(args.config_opt or args.config or DEFAULT_CONFIG), args)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = args.discovery_range
        from structure_sim.ground_motion import make_ground_motion

        try:
            gm, ag = make_ground_motion(str(cfg.ground_motion.get("kind", "el_centro")), **cfg.ground_kwargs())
        except ValueError as exc:  # GroundMotionError: names the field
            raise ConfigError(str(exc)) from None
        if args.out:
            workdir = args.out.resolve()
            workdir.mkdir(parents=True, exist_ok=True)
        else:
            tmp = tempfile.mkdtemp(prefix="hybrid-testbed-")
            workdir = Path(tmp)
        design_path = ensure_design(cfg, workdir, use_cache=not args.no_cache, log=log)
        design = load_design(design_path)
        if args.out and design_path.parent != workdir:
            shutil.copyfile(design_path, workdir / "design.yaml")
        log(f"config {cfg.source}: model {design.model.name}, design {design.design_id} ({design.data.get('mode')}, "
            f"gamma1 {design.gamma1:g}), ground motion {gm.name} PGA {gm.pga:.4g}, {ag.size} samples at "
            f"{cfg.sample_rate:g} Hz, {'lock-step' if cfg.lockstep else 'free-running'}, plant {cfg.plant}")
        res = run_testbed(cfg, design_path, design, int(ag.size), child_env(args.discovery_range), workdir, log,
                          args.design_node, progress=not quiet)
    except KeyboardInterrupt:
        log("interrupted")
        return 0
    except (ConfigError, ModelError) as exc:
        print(f"hybrid-testbed: invalid input: {exc}", file=sys.stderr)
        return ExitCode.INVALID_INPUT
    except ChildFailed as exc:
        print(f"hybrid-testbed: {exc}", file=sys.stderr)
        return ExitCode.SOLVER_OR_INCOMPLETE
    except Exception as exc:  # noqa: BLE001 - design engine errors etc.
        from hybrid_design.engine import InfeasibleGammaError

        print(f"hybrid-testbed: {exc}", file=sys.stderr)
        return 3 if isinstance(exc, InfeasibleGammaError) else 4

    try:
        return _report(args, cfg, design, design_path, gm, ag, res, workdir, log)
    except KeyboardInterrupt:
        return 0
    finally:
        if tmp is not None and not res.failures:
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp is not None:
            log(f"logs kept in {tmp}/logs")


def _report(args: argparse.Namespace, cfg: TestbedConfig, design: Design, design_path: Path, gm: Any,
            ag: np.ndarray, res: RunResult, workdir: Path, log) -> int:  # noqa: ANN001
    rec = res.recorded
    if res.interrupted:
        log("run interrupted; no summary" + (f"; recording (up to the interruption) written to {res.recording}"
                                             if res.recording else ""))
        return 0
    dt = 1.0 / cfg.sample_rate
    complete = rec is not None and rec.n == ag.size and rec.complete()
    if rec is not None and rec.n != ag.size:
        res.failures.append(f"recorded {rec.n} of {ag.size} samples")
    elif rec is not None and not rec.complete():
        res.failures.append(f"messages missing: {rec.missing}")
    if cfg.lockstep and res.facts.get("lockstep_timeouts", 0):
        log(f"warning: {res.facts['lockstep_timeouts']} lock-step timeouts (the sim held the force without an answer)")
    if cfg.record and not res.recording:
        res.failures.append(f"--record: no recording written to {cfg.record}")
    rows = tsum.summary_rows(design.model, design.p, ag, dt, rec)
    ag_err = None
    if rec is not None and rec.n == ag.size:
        ok = np.isfinite(rec.ground_accel)
        ag_err = float(np.max(np.abs(rec.ground_accel[ok] - ag[ok]))) if ok.any() else None
    sat = None
    if rec is not None and rec.n:
        from hybrid_common.actuation import ActuatorMap

        lim = ActuatorMap(design.model).max_story_force
        s = rec.story_forces[np.all(np.isfinite(rec.story_forces), axis=1)]
        sat = int(np.sum(np.any(np.abs(s) >= lim * (1 - 1e-9), axis=1)))
    summary = {
        "config": cfg.name, "config_source": cfg.source, "model": design.model.name, "units": design.model.units,
        "design": {"file": str(design_path), "design_id": design.design_id, "mode": design.data.get("mode"),
                   "gamma1": design.gamma1, "p": design.model.p_to_dict(design.p),
                   "controller_states": int(design.controller.Ac.shape[0])},
        "ground_motion": {"name": gm.name, "pga": float(np.max(np.abs(ag))), **cfg.sim_ground_params()},
        "plant": cfg.plant, "sample_rate": cfg.sample_rate, "lockstep": cfg.lockstep, "samples": int(ag.size),
        "duration": float((ag.size - 1) * dt),
        "rows": rows, "reduction_vs_uncontrolled": tsum.reductions(rows),
        "run": {"complete": bool(complete), "recorded_samples": 0 if rec is None else rec.n,
                "missing": {} if rec is None else rec.missing, "wall_s": res.wall_s,
                "real_time_factor": float((ag.size - 1) * dt / res.wall_s) if res.wall_s > 0 else None,
                "ground_accel_max_error": ag_err, "saturated_samples": sat, "exit_codes": res.exit_codes,
                **res.facts, "recording": res.recording or None, "failures": res.failures},
    }
    if args.out:
        if rec is not None:
            npz, csvp = rec.save(workdir)
            summary["run"]["files"] = {"npz": str(npz), "csv": str(csvp)}
        (workdir / "summary.json").write_text(json.dumps(tsum.to_jsonable(summary), indent=2))
    if args.json:
        print(tsum.dumps(summary))
    else:
        print(f"{design.model.name}: {gm.name}, PGA {summary['ground_motion']['pga']:.4g} "
              f"{'m/s^2' if design.model.units == 'SI' else '(normalised)'}, {summary['duration']:g} s at "
              f"{cfg.sample_rate:g} Hz; design {design.design_id} ({design.data.get('mode')}, gamma1 "
              f"{design.gamma1:g})")
        print(tsum.format_table(rows, design.model.units))
        rtf = summary["run"]["real_time_factor"]
        print(f"hybrid row: recorded ROS run ({'fake DAQ behind testbed-bridge' if cfg.plant == 'bridge' else 'sim'}), "
              f"{summary['run']['recorded_samples']} samples, {res.wall_s:.1f} wall s ({rtf:.2f} x real time)"
              if rtf else "")
        if res.recording:
            print(f"recording: {res.recording} (MCAP; hybrid-record)")
    if res.recording:
        log(f"recording written to {res.recording}")
    for f in res.failures:
        print(f"hybrid-testbed: {f}", file=sys.stderr)
    return 1 if res.failures or not complete else 0


if __name__ == "__main__":
    sys.exit(main())
