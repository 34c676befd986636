"""The design node's push status (``hybrid_common.contract.PUSH_STATUS``) against a running ``hybrid-design-node``.

The push targets are parameter services of test nodes (own rclpy context, the test's claimed ROS domain): a
``structure_sim`` that rejects every change with a known reason (later: accepts), an ``active_controller`` that
accepts and keeps what it got, and decoys of the same names in the root namespace, which must receive nothing when
the design node runs in ``/lab1`` with the default (relative) targets. A second design node pushes to a node that
does not exist. The expected JSON is written out here from the contract's documentation, not taken from the node.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from hybrid_common.design_io import load_design
from rcl_interfaces.msg import SetParametersResult
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_harness import ros_env
from std_msgs.msg import String
from std_srvs.srv import Trigger

from hybrid_common import contract

# may run beside another test (pytest.ini, marker parallel): pushes to test nodes' services, no real-time check
pytestmark = pytest.mark.parallel

BIN = Path(sys.executable).parent
REJECT_REASON = "p.story_1.damping: this test sim refuses every change"


@pytest.fixture(scope="module")
def design_file(paper_active_design_file: Path) -> Path:
    """The paper's active design (tests/conftest.py: computed once per session)."""
    return paper_active_design_file


class Target:
    """A test node whose parameter services take (or refuse) a push and remember what they took."""

    def __init__(self, name: str, namespace: str, ctx: Context, reject: str = "") -> None:
        self.node = Node(name, namespace=namespace, context=ctx, allow_undeclared_parameters=True)
        self.reject = reject
        self.calls: list[dict[str, Any]] = []
        self.node.add_on_set_parameters_callback(self._on_set)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        self.calls.append({p.name: p.value for p in params})
        if self.reject:
            return SetParametersResult(successful=False, reason=self.reject)
        return SetParametersResult(successful=True)


class Harness:
    def __init__(self, tmp: Path, domain: int) -> None:
        self.tmp = tmp
        self.domain = domain
        self.env = ros_env(tmp, domain)
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.node = Node("push_status_tester", context=self.ctx)
        self.ex.add_node(self.node)
        self.procs: dict[str, subprocess.Popen] = {}
        self.status: dict[str, list[dict[str, Any]]] = {}

    def add(self, target: Target) -> Target:
        self.ex.add_node(target.node)
        return target

    def watch(self, topic: str) -> list[dict[str, Any]]:
        got: list[dict[str, Any]] = []
        self.node.create_subscription(String, topic, lambda m: got.append(json.loads(m.data)), contract.latched_qos())
        self.status[topic] = got
        return got

    def start(self, name: str, *params: str, namespace: str = "") -> subprocess.Popen:
        args = [str(BIN / "hybrid-design-node"), "--ros-args", *(a for p in params for a in ("-p", p))]
        if namespace:
            args += ["-r", f"__ns:={namespace}"]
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
        self.ex.shutdown()
        rclpy.try_shutdown(context=self.ctx)


@pytest.mark.timeout(150)
def test_push_status_rejected_accepted_in_namespace_and_unavailable(design_file: Path, tmp_path: Path,
                                                                    ros_domain: int) -> None:
    d = load_design(design_file)
    h = Harness(tmp_path, ros_domain)
    try:
        sim = h.add(Target("structure_sim", "/lab1", h.ctx, reject=REJECT_REASON))
        ctrl = h.add(Target("active_controller", "/lab1", h.ctx))
        decoys = [h.add(Target(n, "/", h.ctx)) for n in ("structure_sim", "active_controller")]
        lab = h.watch("/lab1/hybrid_design/push_status")
        root = h.watch("/hybrid_design/push_status")
        ids: list[str] = []
        h.node.create_subscription(String, "/lab1/hybrid_design/design_id", lambda m: ids.append(m.data),
                                   contract.latched_qos())

        # 1. in /lab1 with the default targets: the sim rejects (with its reason), the controller accepts
        h.start("lab", f"design_file:={design_file}", "push_timeout:=30.0", "run_id:=lab-run-1", namespace="/lab1")
        assert h.spin_until(lambda: bool(lab) or h.procs["lab"].poll() is not None, 60.0), h.log("lab")
        assert lab[-1] == {"design_id": d.design_id, "complete": True, "targets": {
            "p": {"node": "/lab1/structure_sim", "state": "rejected", "reason": REJECT_REASON},
            "K": {"node": "/lab1/active_controller", "state": "accepted", "reason": ""}},
            "run_id": "lab-run-1"}, lab[-1]  # the node's run (contract.RUN_ID_KEY)
        assert h.spin_until(lambda: d.design_id in ids, 10.0), ids
        assert all(not t.calls for t in decoys)  # nothing went to the root namespace
        got = ctrl.calls[-1]  # the controller received the file's K (row-major) and the design id
        assert got["design_id"] == d.design_id
        for m in ("Ac", "Bc", "Cc", "Dc"):
            M = np.asarray(getattr(d.controller, m), dtype=float)
            np.testing.assert_array_equal(np.asarray(got[m]), M.ravel(), err_msg=m)
            assert list(got[f"{m}_shape"]) == list(M.shape)
        assert set(sim.calls[-1]) == {f"p.{n}" for n in d.model.device_names}
        # the log lines stay as they were
        assert f"push of design {d.design_id} (p) to /lab1/structure_sim: rejected: {REJECT_REASON}" in h.log("lab")
        assert f"push of design {d.design_id} (K) to /lab1/active_controller: accepted" in h.log("lab")

        # 2. the sim accepts now; a push on demand publishes a new status: both accepted
        sim.reject = ""
        n_before = len(lab)
        cli = h.node.create_client(Trigger, "/lab1/hybrid_design/push")
        assert h.spin_until(cli.service_is_ready, 20.0)
        fut = cli.call_async(Trigger.Request())
        h.ex.spin_until_future_complete(fut, timeout_sec=20.0)
        assert fut.result() is not None and fut.result().success, fut.result()
        assert h.spin_until(lambda: len(lab) > n_before, 40.0), h.log("lab")
        assert lab[-1]["complete"] is True
        assert {k: v["state"] for k, v in lab[-1]["targets"].items()} == {"p": "accepted", "K": "accepted"}
        got_p = sim.calls[-1]
        assert got_p == {f"p.{k}": v for k, v in d.model.p_to_dict(d.p).items()}

        # 3. root namespace: a sim that does not exist (absolute name), the controller push disabled
        h.start("root", f"design_file:={design_file}", "push_to_sim:=/no_such_sim", "push_to_controller:=''",
                "push_timeout:=1.0")
        assert h.spin_until(lambda: bool(root) or h.procs["root"].poll() is not None, 60.0), h.log("root")
        status = root[-1]
        assert status["design_id"] == d.design_id and status["complete"] is False and status["run_id"] == ""
        assert status["targets"]["K"] == {"node": "", "state": "skipped", "reason": "push_to_controller is ''"}
        p = status["targets"]["p"]
        assert p["node"] == "/no_such_sim" and p["state"] == "unavailable" and "not available within 1 s" in p["reason"]
        assert "not available" in h.log("root")  # the warning is still logged
        assert h.procs["root"].poll() is None and h.procs["lab"].poll() is None
        assert all(not t.calls for t in decoys)
    finally:
        h.close()
