"""Plant-side conformance harness: plant processes (two implementations), the test-side observer node, analytics.

* ``sim``: the ``structure-sim`` process;
* ``bridge``: ``testbed-bridge`` + ``fake-daq`` (two processes on loopback UDP, non-trivial channel map).

Every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, the test's ``ROS_DOMAIN_ID``, ``ROS_LOG_DIR`` in the
test's tmp directory; the rest of ``os.environ`` is passed unchanged.  Domain ids: 231 and 232 only (RTPS port
arithmetic allows no id above 232), one per test function, alternating; tests in one session run one at a time.
Children are stopped in ``finally`` (SIGCONT, SIGINT, then SIGKILL after 10 s).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from hybrid_common.model import BuildingModel, model_from_dict
from hybrid_testbed.launcher import free_udp_ports as launcher_free_udp_ports
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

BIN = Path(sys.executable).parent
DOMAINS = (231, 232)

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
    from structure_sim.daq_protocol import GROUND, response_names

    names = [*model.sensor_names, GROUND, *response_names(model.n_floors)]
    n = len(names) + 2
    order = list(reversed(range(1, n - 1)))  # channel 0 and n-1 spare
    sensors = [{"channel": order[i], "signal": s, "scale": 1e-3 * (i + 1), "offset": 0.01 * (-1) ** i}
               for i, s in enumerate(names)]
    acts = [{"channel": 2 * i + 1, "signal": a.name, "scale": 250.0, "offset": 5.0 * i}
            for i, a in enumerate(model.actuators)]
    return {"sensor_frame": {"channels": n, "map": sensors},
            "actuator_frame": {"channels": 2 * len(acts) + 1, "map": acts}}


free_udp_ports = launcher_free_udp_ports  # one implementation: hybrid_testbed.launcher


def ros_env(tmp: Path, domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_LOG_DIR=str(tmp / "ros_log"), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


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


class Proc:
    def __init__(self, name: str, args: list[str], env: dict[str, str], log: Path) -> None:
        self.name, self.log = name, log
        self._fh = open(log, "w")  # noqa: SIM115 - closed in stop()
        self.p = subprocess.Popen(args, env=env, stdout=self._fh, stderr=subprocess.STDOUT, text=True)

    def output(self) -> str:
        return self.log.read_text() if self.log.exists() else ""

    def send(self, sig: int) -> None:
        if self.p.poll() is None:
            self.p.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT) -> int:
        with contextlib.suppress(ProcessLookupError):
            self.send(signal.SIGCONT)
            self.send(sig)
        try:
            rc = self.p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
            rc = -999
        self._fh.close()
        return rc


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
    def _spawn(self, name: str, args: list[str]) -> Proc:
        proc = Proc(name, args, ros_env(self.tmp, self.domain), self.tmp / f"{name}.log")
        self.procs[name] = proc
        return proc

    def start(self, run: Run, start_source: bool = True) -> None:
        self.run = run
        if self.kind == "sim":
            p = [f"model:={self.model_path}", f"sample_rate:={run.rate}", f"ground_motion:={run.ground}",
                 f"duration:={run.duration}", f"sine_amplitude:={run.sine_amplitude}",
                 f"sine_frequency:={run.sine_frequency}", f"clock:={run.clock}",
                 f"lockstep:={str(run.lockstep).lower()}", "lockstep_timeout:=2.0",
                 f"exit_on_end:={str(run.exit_on_end).lower()}", "wait_for_subscribers:=1"]
            self._spawn("structure_sim", [str(BIN / "structure-sim"), "--ros-args",
                                          *[a for x in p for a in ("-p", x)]])
            return
        self.listen_port, self.daq_port = free_udp_ports(2)
        p = [f"model:={self.model_path}", f"sample_rate:={run.rate}", f"channel_map:={self.map_path}",
             f"listen_port:={self.listen_port}", f"daq_port:={self.daq_port}", f"clock:={run.clock}",
             f"lockstep:={str(run.lockstep).lower()}", "wait_for_subscribers:=1"]
        self._spawn("testbed_bridge", [str(BIN / "testbed-bridge"), "--ros-args", *[a for x in p for a in ("-p", x)]])
        if start_source:
            self.start_daq()

    def start_daq(self) -> None:
        run = self.run
        assert run is not None
        args = [str(BIN / "fake-daq"), "--model", str(self.model_path), "--sample-rate", str(run.rate),
                "--channel-map", str(self.map_path), "--port", str(self.daq_port), "--bridge-port",
                str(self.listen_port), "--ground-motion", run.ground, "--duration", str(run.duration),
                "--sine-amplitude", str(run.sine_amplitude), "--sine-frequency", str(run.sine_frequency),
                "--lockstep-timeout", "2.0", "--stats-file", str(self.tmp / "daq_stats.json")]
        if run.lockstep:
            args.append("--lockstep")
        if run.exit_on_end:
            args.append("--exit-on-end")
        for k, v in run.daq_faults.items():
            args += [f"--{k}", str(v)]
        self._spawn("fake_daq", args)

    @property
    def source(self) -> Proc:
        return self.procs["structure_sim" if self.kind == "sim" else "fake_daq"]

    def stop_source(self) -> None:
        """Silence the data source (the sim node itself, or the fake DAQ behind the bridge)."""
        self.source.send(signal.SIGSTOP)

    def resume_source(self) -> None:
        self.source.send(signal.SIGCONT)

    def alive(self) -> bool:
        return all(p.p.poll() is None for p in self.procs.values())

    def output(self) -> str:
        return "\n".join(f"--- {n} ---\n{p.output()}" for n, p in self.procs.items())

    def close(self) -> dict[str, int]:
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


class Observer:
    """Test-side ROS node (own context, the test's domain): records plant topics, optionally answers each sensor
    sample on ``/actuators/command`` with ``responder(msg) -> JointState | None``."""

    def __init__(self, domain: int) -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node("conformance_observer", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        qos = QoSProfile(depth=10)
        self.sensors: list[tuple[float, JointState]] = []
        self.response: list[JointState] = []
        self.ground: list[AccelStamped] = []
        self.status: list[DiagnosticArray] = []
        self.clock: list[Clock] = []
        self.responder: Callable[[JointState], JointState | None] | None = None
        self.sent = 0
        self.pub = self.node.create_publisher(JointState, "/actuators/command", qos)
        self.sub = self.node.create_subscription(JointState, "/structure/sensors", self._on_sensors, qos)
        self.node.create_subscription(JointState, "/structure/response", self.response.append, qos)
        self.node.create_subscription(AccelStamped, "/structure/ground_acceleration", self.ground.append, qos)
        self.node.create_subscription(DiagnosticArray, "/controller/status", self.status.append, qos)
        self.node.create_subscription(Clock, "/clock", self.clock.append, qos)

    def _on_sensors(self, msg: JointState) -> None:
        self.sensors.append((time.monotonic(), msg))
        if self.responder is not None:
            out = self.responder(msg)
            if out is not None:
                out.header.stamp = msg.header.stamp
                self.pub.publish(out)
                self.sent += 1

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
            if cond():
                return True
        return False

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def wait_matched(self, timeout: float = 15.0) -> bool:
        """Graph-based wait: our sensor subscription and our command publisher are matched with the plant."""
        return self.spin_until(lambda: self.sub.get_publisher_count() > 0 and self.pub.get_subscription_count() > 0,
                               timeout)

    def status_values(self) -> dict[str, str]:
        if not self.status:
            return {}
        return {kv.key: kv.value for kv in self.status[-1].status[0].values}

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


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


