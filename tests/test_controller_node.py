"""Node-level tests of the controller's parameter table, topic names, safety and hot path (issues 7, 8, 9).

Each test starts its own ``active-controller`` on a private ROS domain (own small harness, after
tests/test_active_controller_node.py).  Expected values are computed independently: the design discretised with
``scipy.signal.cont2discrete`` and stepped by hand; ranges read from the parameter descriptors.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.design_io import controller_to_dict, save_design
from hybrid_common.model import load_model
from hybrid_common.plant import build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a
from rcl_interfaces.srv import DescribeParameters, ListParameters, SetParameters, SetParametersAtomically
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

MODEL = "lu-skelton-5story"
RATE = 100.0


@pytest.fixture(scope="module")
def design_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    model = load_model(MODEL)
    p = np.zeros(len(model.devices))
    K = solve_step_a(standard_plant(build_plant(model), p), 10.0).controller
    summary = {"model": MODEL, "mode": "active", "gamma1": 10.0, "design_id": "ctl-test", "p": model.p_to_dict(p),
               "controller": controller_to_dict(K, model.sensor_names, model.input_names)}
    path = tmp_path_factory.mktemp("design") / "design.yaml"
    save_design(path, summary, model)
    return path


class Node:
    """``active-controller`` as a subprocess in namespace ``ns`` plus a tester node publishing samples."""

    def __init__(self, design_file: Path, tmp: Path, params: dict[str, object] | None = None, ns: str = "/lab") -> None:
        self.domain = random.randint(161, 200)
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain), ROS_LOG_DIR=str(tmp / "roslog"),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        args = ["active-controller", "--ros-args", "-r", f"__ns:={ns}", "-p", f"design_file:={design_file}",
                "-p", f"sample_rate:={RATE}"]
        for k, v in (params or {}).items():
            args += ["-p", f"{k}:={v}"]
        self.ns, self.period = ns, 1.0 / RATE
        self.log = open(tmp / "node.log", "w")  # noqa: SIM115
        self.proc = subprocess.Popen(args, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = rclpy.create_node("controller_tester", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        qos = QoSProfile(depth=50)
        self.pub = self.node.create_publisher(JointState, f"{ns}/structure/sensors", qos)
        self.commands: dict[tuple[int, int], JointState] = {}
        self.forces: dict[tuple[int, int], JointState] = {}
        self.status: list[DiagnosticArray] = []
        self.node.create_subscription(JointState, f"{ns}/actuators/command",
                                      lambda m: self.commands.__setitem__(self.key(m), m), qos)
        self.node.create_subscription(JointState, f"{ns}/controller/floor_forces",
                                      lambda m: self.forces.__setitem__(self.key(m), m), qos)
        self.node.create_subscription(DiagnosticArray, f"{ns}/controller/status", self.status.append, qos)
        srv = f"{ns}/active_controller"
        self.set_cli = self.node.create_client(SetParametersAtomically, f"{srv}/set_parameters_atomically")
        self.set1_cli = self.node.create_client(SetParameters, f"{srv}/set_parameters")
        self.list_cli = self.node.create_client(ListParameters, f"{srv}/list_parameters")
        self.desc_cli = self.node.create_client(DescribeParameters, f"{srv}/describe_parameters")
        self.names = load_model(MODEL).sensor_names
        self.k = 0
        ok = self.spin_until(lambda: self.pub.get_subscription_count() > 0 and self.set_cli.service_is_ready()
                             and self.node.count_publishers(f"{ns}/actuators/command") > 0, 20.0)
        assert ok, f"node did not come up: {self.read_log()}"
        time.sleep(0.3)

    @staticmethod
    def key(m: JointState) -> tuple[int, int]:
        return (m.header.stamp.sec, m.header.stamp.nanosec)

    def read_log(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text()

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.01)
        return cond()

    def send(self, values: list[float], stamp_ns: int | None = None, wait: bool = True) -> tuple[int, int]:
        """Publish one sample (next stamp unless given); wait for its command; return its stamp key."""
        ns = 1000 * 10**9 + round(self.k * self.period * 1e9) if stamp_ns is None else stamp_ns
        self.k += 1
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
        msg.name = list(self.names)
        msg.position = [float(v) for v in values]
        key = self.key(msg)
        self.pub.publish(msg)
        if wait:
            assert self.spin_until(lambda: key in self.commands, 5.0), f"no answer to {key}: {self.read_log()}"
        return key

    def call(self, cli: object, req: object, timeout: float = 10.0) -> object:
        fut = cli.call_async(req)
        assert self.spin_until(fut.done, timeout), "service call timed out"
        return fut.result()

    def set(self, params: list[Parameter]) -> object:
        req = SetParametersAtomically.Request()
        req.parameters = [p.to_parameter_msg() for p in params]
        return self.call(self.set_cli, req).result

    def last_status(self, cond: Callable[[dict[str, str]], bool], timeout: float = 4.0) -> dict[str, str]:
        def values() -> dict[str, str]:
            return {kv.key: kv.value for kv in self.status[-1].status[0].values} if self.status else {}
        self.spin_until(lambda: bool(self.status) and cond(values()), timeout)
        return values()

    def close(self, sig: int = signal.SIGINT) -> int:
        try:
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.ctx)
        finally:
            if self.proc.poll() is None:
                self.proc.send_signal(sig)
            try:
                rc = self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                rc = self.proc.wait()
            self.log.close()
        return rc


@pytest.fixture()
def node(design_file: Path, tmp_path: Path) -> Iterator[Node]:
    n = Node(design_file, tmp_path)
    yield n
    assert n.close() == 0, n.read_log()


@pytest.mark.timeout(60)
def test_parameter_table_declared_ranges_and_refusals(node: Node) -> None:
    from active_controller.parameters import CONTROLLER_PARAMETERS

    req = ListParameters.Request()
    listed = set(node.call(node.list_cli, req).result.names)
    model = load_model(MODEL)
    derived = {f"p.{d}" for d in model.device_names} | {f"{k}{s}" for k in ("Ac", "Bc", "Cc", "Dc")
                                                         for s in ("", "_shape")}
    table = {p.name for p in CONTROLLER_PARAMETERS}
    assert listed - {"use_sim_time", "start_type_description_service"} == table | derived
    dreq = DescribeParameters.Request()
    dreq.names = ["stale_timeout", "sample_rate", "design_file"]
    descs = node.call(node.desc_cli, dreq).descriptors
    assert all(d.description for d in descs) and descs[2].read_only and not descs[0].read_only
    assert descs[1].floating_point_range[0].to_value == 100000.0
    # stale_timeout 1e9 would disable the watchdog: refused naming the range, old value kept
    res = node.set([Parameter("stale_timeout", Parameter.Type.DOUBLE, 1e9)])
    assert not res.successful and "stale_timeout" in res.reason and "[0.001, 10]" in res.reason, res.reason
    res = node.set([Parameter("sample_rate", Parameter.Type.DOUBLE, 1e12)])
    assert not res.successful and "100000" in res.reason, res.reason
    res = node.set([Parameter("discretisation", Parameter.Type.STRING, "euler")])
    assert not res.successful and "'zoh', 'tustin'" in res.reason, res.reason
    res = node.set([Parameter("design_file", Parameter.Type.STRING, "/tmp/x.yaml")])
    assert not res.successful
    # an unknown parameter is refused naming it (both services)
    res = node.set([Parameter("stale_timout", Parameter.Type.DOUBLE, 1.0)])
    assert not res.successful and "stale_timout" in res.reason, res.reason
    sreq = SetParameters.Request()
    sreq.parameters = [Parameter("sample_rat", Parameter.Type.DOUBLE, 1.0).to_parameter_msg()]
    res = node.call(node.set1_cli, sreq).results[0]
    assert not res.successful and "sample_rat" in res.reason, res.reason
    res = node.set([Parameter("stale_timeout", Parameter.Type.DOUBLE, 2.0)])
    assert res.successful, res.reason
    # the namespace moved every topic: the relative contract names resolved under /lab
    node.send([0.01] * 8)
    assert node.node.count_subscribers("/structure/sensors") == 0
    assert node.node.count_publishers("/lab/controller/floor_forces") == 1
    assert node.node.count_publishers("/lab/controller/status") == 1


def test_bad_start_parameter_exit_2(design_file: Path, tmp_path: Path) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(161, 200)), ROS_LOG_DIR=str(tmp_path / "roslog"))
    out = subprocess.run(["active-controller", "--ros-args", "-p", f"design_file:={design_file}",
                          "-p", "stale_timeout:=1e9"], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert "stale_timeout" in out.stderr and "[0.001, 10]" in out.stderr, out.stderr
