"""Plant-side conformance harness: plant processes (two implementations), the test-side observer node, analytics.

* ``sim``: the ``structure-sim`` process;
* ``bridge``: ``testbed-bridge`` + ``fake-daq`` (two processes on loopback UDP, non-trivial channel map).

Processes, their environment and the observer node come from :mod:`ros_harness` (``tests/ros_harness.py``): every
process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, the test's claimed ``ROS_DOMAIN_ID``, ``ROS_LOG_DIR`` in the
test's tmp directory, the rest of ``os.environ`` unchanged; children are stopped in ``finally`` (SIGCONT, SIGINT,
then SIGTERM/SIGKILL).
"""

from __future__ import annotations

import json
import signal
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from hybrid_common.model import BuildingModel, model_from_dict
from ros_harness import BIN, NodeProcess, TopicObserver, free_udp_ports, ros_env
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

__all__ = ["BIN", "FORCE_LIMIT", "K_STORY", "MODEL_DATA", "Observer", "Plant", "Proc", "Run", "channel_map_data",
           "command", "conformance_model", "free_udp_ports", "ros_env", "stamp_s", "static_deflection"]


#: a stiff, heavily damped 3-story braced building: settles to its static deflection within ~0.5 s
K_STORY = 4.0e5  # N/m
FORCE_LIMIT = 2000.0  # N
MODEL_DATA: dict[str, Any] = {
    "name": "conformance-3story", "units": "SI", "description": "conformance tests: stiff, heavily damped",
    "floors": [{"mass": 100.0, "story_stiffness": K_STORY, "story_damping": 2.0e4}] * 3,
    "devices": [{"kind": "damping", "story": 1, "lower": 0.0, "upper": 1000.0}],
    "sensors": {"signals": ["floor_1.position", "floor_2.position", "floor_3.position",
                            "floor_1.velocity", "floor_2.velocity", "floor_3.velocity"], "noise": 0.0},
    "control": {"floors": [1, 2, 3], "weight": 1.0e-3},
    "performance": [{"kind": "drift", "story": 1, "weight": 100.0}],
    "actuators": [{"story": i, "type": "brace", "force_limit": FORCE_LIMIT} for i in (1, 2, 3)],
}


def conformance_model() -> BuildingModel:
    return model_from_dict(MODEL_DATA)


def channel_map_data(model: BuildingModel) -> dict[str, Any]:
    """A non-trivial map: shuffled channels, spare channels, volts-like scales and offsets."""
    from structure_sim.daq_channels import GROUND, response_names

    names = [*model.sensor_names, GROUND, *response_names(model.n_floors)]
    n = len(names) + 2
    order = list(reversed(range(1, n - 1)))  # channel 0 and n-1 spare
    sensors = [{"channel": order[i], "signal": s, "scale": 1e-3 * (i + 1), "offset": 0.01 * (-1) ** i}
               for i, s in enumerate(names)]
    acts = [{"channel": 2 * i + 1, "signal": a.name, "scale": 250.0, "offset": 5.0 * i}
            for i, a in enumerate(model.actuators)]
    return {"sensor_frame": {"channels": n, "map": sensors},
            "actuator_frame": {"channels": 2 * len(acts) + 1, "map": acts}}


@dataclass
class Run:
    """How the plant runs: sample rate (Hz), ground motion, timing mode."""

    rate: float = 200.0
    ground: str = "none"
    duration: float = 120.0
    sine_amplitude: float = 0.0
    sine_frequency: float = 1.0
    lockstep: bool = False
    exit_on_end: bool = False
    daq_faults: dict[str, float] = field(default_factory=dict)
    clock: str = "wall"
    # the plant's command watchdog (s): generous here because the responder is a Python test node that can stall
    # for 100s of ms on a loaded machine; the watchdog itself is tested in tests/unit/test_plant_watchdog.py and
    # tests/node/test_plant_nodes.py
    command_timeout: float = 1.0


class Proc(NodeProcess):
    """A plant process; ``p`` is its ``subprocess.Popen``."""

    @property
    def p(self) -> Any:
        return self.proc


class Plant:
    """One plant-side implementation under test (``kind``: ``sim`` or ``bridge``)."""

    def __init__(self, kind: str, tmp: Path, domain: int) -> None:
        self.kind, self.tmp, self.domain = kind, tmp, domain
        self.model = conformance_model()
        self.model_path = tmp / "model.yaml"
        self.model_path.write_text(yaml.safe_dump(MODEL_DATA))
        self.map_path = tmp / "channel_map.yaml"
        self.map_path.write_text(yaml.safe_dump(channel_map_data(self.model)))
        self.procs: dict[str, Proc] = {}
        self.rc: dict[str, int] = {}
        self.run: Run | None = None

    # -- processes -------------------------------------------------------------------------------
    def _spawn(self, name: str, exe: str, params: dict[str, Any] | None = None, args: list[str] | None = None
               ) -> Proc:
        proc = Proc(exe, ros_env(self.tmp, self.domain), self.tmp, params, args or (), name=name)
        self.procs[name] = proc
        return proc

    def start(self, run: Run, start_source: bool = True) -> None:
        self.run = run
        if self.kind == "sim":
            self._spawn("structure_sim", "structure-sim", {
                "model": self.model_path, "sample_rate": run.rate, "ground_motion": run.ground,
                "duration": run.duration, "sine_amplitude": run.sine_amplitude, "sine_frequency": run.sine_frequency,
                "clock": run.clock, "lockstep": run.lockstep, "lockstep_timeout": 2.0, "exit_on_end": run.exit_on_end,
                "wait_for_subscribers": 1, "command_timeout": run.command_timeout})
            return
        self.listen_port, self.daq_port = free_udp_ports(2)
        self._spawn("testbed_bridge", "testbed-bridge", {
            "model": self.model_path, "sample_rate": run.rate, "channel_map": self.map_path,
            "listen_port": self.listen_port, "daq_port": self.daq_port, "clock": run.clock, "lockstep": run.lockstep,
            "wait_for_subscribers": 1, "command_timeout": run.command_timeout})
        if start_source:
            self.start_daq()

    def start_daq(self) -> None:
        run = self.run
        assert run is not None
        args = ["--model", str(self.model_path), "--sample-rate", str(run.rate),
                "--channel-map", str(self.map_path), "--port", str(self.daq_port), "--bridge-port",
                str(self.listen_port), "--ground-motion", run.ground, "--duration", str(run.duration),
                "--sine-amplitude", str(run.sine_amplitude), "--sine-frequency", str(run.sine_frequency),
                "--lockstep-timeout", "2.0", "--stats-file", str(self.tmp / "daq_stats.json"),
                "--command-timeout", str(run.command_timeout)]
        if run.lockstep:
            args.append("--lockstep")
        if run.exit_on_end:
            args.append("--exit-on-end")
        for k, v in run.daq_faults.items():
            args += [f"--{k}", str(v)]
        self._spawn("fake_daq", "fake-daq", args=args)

    @property
    def source(self) -> Proc:
        return self.procs["structure_sim" if self.kind == "sim" else "fake_daq"]

    def stop_source(self) -> None:
        """Silence the data source (the sim node itself, or the fake DAQ behind the bridge)."""
        self.source.send(signal.SIGSTOP)

    def resume_source(self) -> None:
        self.source.send(signal.SIGCONT)

    def alive(self) -> bool:
        return all(p.alive() for p in self.procs.values())

    def output(self) -> str:
        return "\n".join(f"--- {n} ---\n{p.output()}" for n, p in self.procs.items())

    def close(self) -> dict[str, int]:
        """Stop every process (last started first; a source run with ``exit_on_end`` gets 5 s to end on its own);
        exit code by name."""
        if self.run is not None and self.run.exit_on_end and self.procs:
            self.source.wait(5.0)
        for name in reversed(list(self.procs)):
            if name not in self.rc:
                self.rc[name] = self.procs[name].stop()
        return self.rc

    def bridge_summary(self) -> dict[str, Any]:
        """The bridge's counters, printed at exit (call :meth:`close` first)."""
        for line in self.procs["testbed_bridge"].output().splitlines():
            if line.startswith("testbed_bridge summary: "):
                return json.loads(line.split(": ", 1)[1])
        raise AssertionError(f"no bridge summary in\n{self.output()}")

    def daq_stats(self) -> dict[str, Any]:
        return json.loads((self.tmp / "daq_stats.json").read_text())


def stamp_s(msg: Any) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class Observer(TopicObserver):
    """Test-side ROS node (own context, the test's domain): records plant topics, optionally answers each sensor
    sample on ``/actuators/command`` with ``responder(msg) -> JointState | None``."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, "conformance_observer")
        self.responder: Callable[[JointState], JointState | None] | None = None
        self.sent = 0
        self.pub = self.publisher("/actuators/command", JointState)
        self.subscribe("/structure/sensors", JointState, self._on_sensors)
        self.sensors: list[tuple[float, JointState]] = self.received["/structure/sensors"]
        self.response: list[JointState] = self.subscribe("/structure/response", JointState)
        self.ground: list[AccelStamped] = self.subscribe("/structure/ground_acceleration", AccelStamped)
        self.status: list[DiagnosticArray] = self.subscribe("/controller/status", DiagnosticArray)
        self.clock: list[Clock] = self.subscribe("/clock", Clock)

    def _on_sensors(self, msg: JointState) -> None:
        if self.responder is not None:
            out = self.responder(msg)
            if out is not None:
                out.header.stamp = msg.header.stamp
                self.pub.publish(out)
                self.sent += 1

    def wait_matched(self, timeout: float = 15.0) -> bool:  # type: ignore[override]
        """Graph-based wait: our sensor subscription and our command publisher are matched with the plant."""
        return super().wait_matched(timeout, ["/structure/sensors"], ["/actuators/command"])

    def status_values(self) -> dict[str, str]:
        if not self.status:
            return {}
        return {kv.key: kv.value for kv in self.status[-1].status[0].values}


def without_start_repeats(sensors: list[tuple[float, JointState]]) -> list[JointState]:
    """The sensor messages with the lock-step start handshake's copies of the first sample (same stamp and
    values, sent until its answer got through) collapsed to one; any other repeat is kept (and fails the test)."""
    msgs = [m for _, m in sensors]
    n = 1
    while n < len(msgs) and msgs[n].header.stamp == msgs[0].header.stamp and list(msgs[n].position) == list(
            msgs[0].position):
        n += 1
    return msgs[n - 1:]


def command(names: list[str], efforts: list[float]) -> JointState:
    msg = JointState()
    msg.header.frame_id = "ground"
    msg.name = list(names)
    msg.effort = [float(e) for e in efforts]
    return msg


def static_deflection(s: np.ndarray) -> np.ndarray:
    """Analytic static floor displacements under story forces ``s`` (N): story shear ``V_i = s_i`` (the floor
    forces ``T s`` telescope), so story drift ``s_i / k_i`` and ``q_i = sum_{j <= i} s_j / k_j``."""
    return np.cumsum(np.asarray(s, dtype=float) / K_STORY)


