"""Node-level tests of ``hybrid-design-node`` against real ``structure-sim`` and ``active-controller`` processes.

Two designs come from the ``hybrid-design`` CLI (active, gamma1 10 and 20).  The sim and the controller start with
the gamma1 = 10 design (the sim with a non-default damper), the design node serves the gamma1 = 20 design; a test
node (own context, private ROS domain) reads the other nodes' parameters through their parameter services.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
import yaml
from hybrid_common.design_io import Design, load_design
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

BIN = Path(sys.executable).parent
RATE = 50.0  # sim and controller: low rate keeps the shared CPU free
SIM_DAMPING = 0.05  # p.story_1.damping the sim starts with (design value: 0)
MATRICES = ("Ac", "Bc", "Cc", "Dc")


@pytest.fixture(scope="module")
def designs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Design]]:
    tmp = tmp_path_factory.mktemp("designs")

    def make(gamma1: int) -> tuple[Path, Design]:
        path = tmp / f"d{gamma1}.yaml"
        subprocess.run([str(BIN / "hybrid-design"), "--mode", "active", "--gamma1", str(gamma1), "--out", str(path),
                        "--quiet", "--no-plots"], check=True, timeout=120)
        return path, load_design(path)

    with ThreadPoolExecutor(2) as pool:
        a, b = pool.map(make, (10, 20))
    assert a[1].design_id != b[1].design_id
    return {"g10": a, "g20": b}


def _value(v: ParameterValue) -> Any:
    return {ParameterType.PARAMETER_DOUBLE: v.double_value, ParameterType.PARAMETER_INTEGER: v.integer_value,
            ParameterType.PARAMETER_STRING: v.string_value, ParameterType.PARAMETER_BOOL: v.bool_value,
            ParameterType.PARAMETER_DOUBLE_ARRAY: list(v.double_array_value),
            ParameterType.PARAMETER_INTEGER_ARRAY: list(v.integer_array_value),
            ParameterType.PARAMETER_STRING_ARRAY: list(v.string_array_value)}.get(v.type)


def _msg(name: str, value: Any) -> ParameterMsg:
    if isinstance(value, str):
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    elif isinstance(value, float):
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    elif name.endswith("_shape"):
        pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER_ARRAY, integer_array_value=[int(x) for x in value])
    else:
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(x) for x in value])
    return ParameterMsg(name=name, value=pv)


def flat_K(d: Design) -> dict[str, list]:
    out: dict[str, list] = {}
    for k in MATRICES:
        M = np.asarray(getattr(d.controller, k), dtype=float)
        out[k] = M.ravel().tolist()
        out[f"{k}_shape"] = list(M.shape)
    return out


class Ros:
    """Child processes on a private domain plus a test node (own context) talking to their services."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.domain = random.randint(161, 190)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.env = dict(os.environ)
        self.env.update(ROS_DOMAIN_ID=str(self.domain), ROS_LOG_DIR=str(tmp / "ros_log"),
                        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
        self.procs: dict[str, subprocess.Popen] = {}
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = Node("design_node_tester", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.clients: dict[tuple[Any, str], Any] = {}

    def start(self, name: str, exe: str, *params: str, remap: tuple[str, ...] | list[str] = ()) -> subprocess.Popen:
        args = [str(BIN / exe), "--ros-args"]
        for p in params:
            args += ["-p", p]
        for r in remap:
            args += ["-r", r]
        log = open(self.tmp / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        self.procs[name] = subprocess.Popen(args, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        return self.procs[name]

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.05)
        return cond()

    def client(self, srv_type: Any, name: str) -> Any:
        key = (srv_type, name)
        if key not in self.clients:
            self.clients[key] = self.node.create_client(srv_type, name)
        return self.clients[key]

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 20.0) -> Any:
        cli = self.client(srv_type, name)
        assert self.spin_until(cli.service_is_ready, timeout), f"service {name} not available"
        fut = cli.call_async(request)
        self.ex.spin_until_future_complete(fut, timeout_sec=timeout)
        assert fut.done(), f"no answer from {name}"
        return fut.result()

    def wait_for_node(self, node: str, proc: str, timeout: float = 40.0, srv: tuple[Any, str] | None = None) -> None:
        """Wait for ``srv`` (default: the node's get_parameters service) or the process' end."""
        cli = self.client(*(srv or (GetParameters, f"{node}/get_parameters")))
        ok = self.spin_until(lambda: cli.service_is_ready() or self.procs[proc].poll() is not None, timeout)
        assert ok and self.procs[proc].poll() is None, f"{proc} did not come up:\n{self.log(proc)}"

    def get(self, node: str, names: list[str]) -> dict[str, Any]:
        res = self.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names))
        return {n: _value(v) for n, v in zip(names, res.values)}

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _p_names(d: Design) -> list[str]:
    return [f"p.{n}" for n in d.model.device_names]


@pytest.mark.timeout(120)
def test_push_repush_rejection_and_sigint(designs: dict[str, tuple[Path, Design]], tmp_path: Path) -> None:
    (f10, d10), (f20, d20) = designs["g10"], designs["g20"]
    ros = Ros(tmp_path)
    try:
        ros.start("sim", "structure-sim", f"design_file:={f10}", f"p.story_1.damping:={SIM_DAMPING}",
                  "ground_motion:=none", "duration:=0.5", f"sample_rate:={RATE}", "wait_for_subscribers:=0")
        ros.start("ctrl", "active-controller", f"design_file:={f10}", f"sample_rate:={RATE}")
        ros.wait_for_node("/structure_sim", "sim")
        ros.wait_for_node("/active_controller", "ctrl")
        names = _p_names(d20)
        before = ros.get("/structure_sim", names)
        assert before["p.story_1.damping"] == pytest.approx(SIM_DAMPING)
        assert ros.get("/active_controller", ["design_id"])["design_id"] == d10.design_id

        ids: list[str] = []
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        ros.node.create_subscription(String, "/hybrid_design/design_id", lambda m: ids.append(m.data), latched)
        design = ros.start("design", "hybrid-design-node", f"design_file:={f20}", "push_timeout:=30.0",
                           f"params_file:={tmp_path / 'out' / 'design.params.yaml'}")
        expected_p = d20.model.p_to_dict(d20.p)

        def pushed() -> bool:
            sim = ros.get("/structure_sim", names)
            ctrl = ros.get("/active_controller", ["design_id"])
            return (ctrl["design_id"] == d20.design_id
                    and all(sim[f"p.{k}"] == pytest.approx(v, abs=1e-12) for k, v in expected_p.items()))

        end = time.monotonic() + 60
        while not pushed() and time.monotonic() < end and design.poll() is None:
            ros.spin_until(lambda: False, 0.5)
        assert pushed(), f"design not pushed:\n{ros.log('design')}\nsim:\n{ros.log('sim')}\nctrl:\n{ros.log('ctrl')}"

        # the controller runs exactly the file's K
        K = flat_K(d20)
        got = ros.get("/active_controller", list(K))
        for k, v in K.items():
            assert np.array_equal(np.asarray(got[k]), np.asarray(v)), k
        assert "push of design" in ros.log("design") and "accepted" in ros.log("design")

        # the design node describes the design on its own parameters, and they are read only
        own = ros.get("/hybrid_design", [*names, *K, "design_id", "mode", "model", "gamma1", "energy_true",
                                          "energy_bound", "hinf_true", "inputs", "outputs"])
        assert own["design_id"] == d20.design_id and own["mode"] == "active" and own["gamma1"] == 20.0
        assert own["model"] == d20.model.name
        assert own["inputs"] == d20.inputs and own["outputs"] == d20.outputs
        assert own["energy_true"] == pytest.approx(d20.data["energy_true"])
        assert own["hinf_true"] == pytest.approx(d20.data["hinf_true"])
        assert own["energy_bound"] == pytest.approx(d20.data["energy_bound"])
        for k, v in K.items():
            assert np.array_equal(np.asarray(own[k]), np.asarray(v)), k
        for k, v in expected_p.items():
            assert own[f"p.{k}"] == v
        res = ros.call(SetParameters, "/hybrid_design/set_parameters",
                       SetParameters.Request(parameters=[_msg("gamma1", 5.0)]))
        assert not res.results[0].successful and "read only" in res.results[0].reason
        assert ros.spin_until(lambda: d20.design_id in ids, 10.0), ids
        params_file = yaml.safe_load((tmp_path / "out" / "design.params.yaml").read_text())
        assert params_file["active_controller"]["ros__parameters"]["design_id"] == d20.design_id

        # re-push on demand after the sim's p was changed behind the node's back
        res = ros.call(SetParameters, "/structure_sim/set_parameters",
                       SetParameters.Request(parameters=[_msg("p.story_1.damping", SIM_DAMPING)]))
        assert res.results[0].successful, res.results[0].reason
        assert ros.get("/structure_sim", ["p.story_1.damping"])["p.story_1.damping"] == pytest.approx(SIM_DAMPING)
        trig = ros.call(Trigger, "/hybrid_design/push", Trigger.Request())
        assert trig.success, trig.message
        end = time.monotonic() + 30
        while not pushed() and time.monotonic() < end:
            ros.spin_until(lambda: False, 0.3)
        assert pushed(), ros.log("design")

        # a destabilising K is rejected by the controller with the reason; the pushed K stays
        bad = dict(K, Dc=[1e3] * len(K["Dc"]))
        req = SetParametersAtomically.Request(parameters=[_msg(k, v) for k, v in bad.items()]
                                              + [_msg("design_id", "destabilising")])
        res = ros.call(SetParametersAtomically, "/active_controller/set_parameters_atomically", req)
        assert not res.result.successful
        assert "unstable" in res.result.reason, res.result.reason
        after = ros.get("/active_controller", ["Dc", "design_id"])
        assert after["design_id"] == d20.design_id
        assert np.array_equal(np.asarray(after["Dc"]), np.asarray(K["Dc"]))

        # the controller validates K against the pushed design's p, so it holds that p too
        ctrl_p = ros.get("/active_controller", ["p.story_1.damping"])["p.story_1.damping"]
        assert ctrl_p == pytest.approx(float(d20.p[d20.model.device_names.index("story_1.damping")]))

        # a push the target rejects is logged with the reason (p pushed to a design node: all read only)
        ros.start("design_b", "hybrid-design-node", f"design_file:={f20}",
                  "push_to_sim:=/hybrid_design", "push_to_controller:=''", "push_timeout:=30.0",
                  remap=["__node:=hybrid_design_b"])
        assert ros.spin_until(lambda: "rejected" in ros.log("design_b") or ros.procs["design_b"].poll() is not None,
                              40.0), ros.log("design_b")
        text = ros.log("design_b")
        assert "push of design" in text and "/hybrid_design: rejected: " in text, text
        assert ros.procs["design_b"].poll() is None
        assert ros.get("/active_controller", ["design_id"])["design_id"] == d20.design_id

        # SIGINT: exit code 0
        design.send_signal(signal.SIGINT)
        assert design.wait(timeout=20) == 0, ros.log("design")
    finally:
        ros.close()


@pytest.mark.timeout(120)
def test_compute_at_startup_without_other_nodes_then_sigterm(tmp_path: Path) -> None:
    ros = Ros(tmp_path)
    try:
        out = tmp_path / "computed"
        proc = ros.start("design", "hybrid-design-node", "model:=lu-skelton-5story", "gamma1:=10", "mode:=active",
                         f"out:={out}", "push_to_sim:=/no_such_sim", "push_to_controller:=/no_such_controller",
                         "push_timeout:=1.0")
        ros.wait_for_node("/hybrid_design", "design", timeout=60, srv=(Trigger, "/hybrid_design/push"))
        files = sorted(out.glob("*.yaml"))
        design_files = [f for f in files if not f.name.endswith(".params.yaml")]
        assert len(design_files) == 1 and len(files) == 2, files
        d = load_design(design_files[0])
        own = ros.get("/hybrid_design", ["design_id", "design_file", "mode", "gamma1", "Dc"])
        assert own["design_id"] == d.design_id and own["mode"] == "active" and own["gamma1"] == 10.0
        assert Path(own["design_file"]) == design_files[0].resolve()
        assert np.array_equal(np.asarray(own["Dc"]), d.controller.Dc.ravel())
        # the missing nodes are warnings; the node stays up and answers ~/push
        assert ros.spin_until(lambda: "not available" in ros.log("design"), 20.0), ros.log("design")
        assert "/no_such_sim" in ros.log("design") and "/no_such_controller" in ros.log("design")
        assert "computing the active design" in ros.log("design")
        trig = ros.call(Trigger, "/hybrid_design/push", Trigger.Request())
        assert trig.success and "not available" in trig.message, trig.message
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0, ros.log("design")
    finally:
        ros.close()


@pytest.mark.timeout(120)
def test_invalid_parameters_exit_2(designs: dict[str, tuple[Path, Design]], tmp_path: Path) -> None:
    f10 = designs["g10"][0]
    cases = {
        "mode": ["model:=lu-skelton-5story", "mode:=bogus"],
        "gamma1": ["model:=lu-skelton-5story", "mode:=active", "gamma1:=-3.0"],
        "push_timeout": [f"design_file:={f10}", "push_timeout:=0.0"],
        "design_file or model": [],
        "no_such.yaml": [f"design_file:={tmp_path / 'no_such.yaml'}"],
        "model": ["model:=no-such-model", "mode:=active"],
        "push_to_sim": [f"design_file:={f10}", "push_to_sim:=/bad name!"],
    }
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(161, 190)), ROS_LOG_DIR=str(tmp_path / "ros_log"),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")

    def run(params: list[str]) -> subprocess.CompletedProcess:
        args = [str(BIN / "hybrid-design-node"), "--ros-args"] + [a for p in params for a in ("-p", p)]
        return subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)

    with ThreadPoolExecutor(2) as pool:
        results = dict(zip(cases, pool.map(run, cases.values())))
    for field, r in results.items():
        assert r.returncode == 2, (field, r.returncode, r.stderr)
        assert field in r.stderr and "Traceback" not in r.stderr, (field, r.stderr)
    assert "allowed" in results["model"].stderr or "built-in" in results["model"].stderr
    assert "['active', 'passive', 'hybrid']" in results["mode"].stderr
