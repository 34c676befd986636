"""Node-level tests of ``hybrid-design-node`` against real ``structure-sim`` and ``active-controller`` processes.

Two designs come from the ``hybrid-design`` CLI (active, gamma1 10 and 20).  The sim and the controller start with
the gamma1 = 10 design (the sim with a non-default damper), the design node serves the gamma1 = 20 design; a test
node (own context, the test's claimed ROS domain) reads the other nodes' parameters through their parameter services.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hybrid_common.design_io import Design, load_design
from independent import design_fingerprint
from rcl_interfaces.srv import GetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import BIN, NodeProcess, ProcessGroup, TopicObserver, ros_env, run_node
from std_msgs.msg import String
from std_srvs.srv import Trigger

# may run beside another test (pytest.ini, marker parallel): parameters and services, no real-time check
pytestmark = pytest.mark.parallel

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


def flat_K(d: Design) -> dict[str, list]:
    out: dict[str, list] = {}
    for k in MATRICES:
        M = np.asarray(getattr(d.controller, k), dtype=float)
        out[k] = M.ravel().tolist()
        out[f"{k}_shape"] = list(M.shape)
    return out


class Ros(TopicObserver):
    """Child processes on the test's domain plus the test node (own context) talking to their services."""

    def __init__(self, tmp: Path, domain: int) -> None:
        super().__init__(domain, "design_node_tester")
        self.procs = ProcessGroup(ros_env(tmp, domain), tmp)

    def start(self, name: str, exe: str, params: dict[str, Any], remap: tuple[str, ...] | list[str] = ()
              ) -> NodeProcess:
        return self.procs.start(exe, params, name=name, remap=remap)

    def log(self, name: str) -> str:
        return self.procs[name].output()

    def wait_for_node(self, node: str, proc: str, timeout: float = 40.0, srv: tuple[Any, str] | None = None) -> None:
        """Wait for ``srv`` (default: the node's get_parameters service) or the process' end."""
        cli = self.client(*(srv or (GetParameters, f"{node}/get_parameters")))
        ok = self.spin_until(lambda: cli.service_is_ready() or not self.procs[proc].alive(), timeout)
        assert ok and self.procs[proc].alive(), f"{proc} did not come up:\n{self.log(proc)}"

    def close(self) -> None:
        try:
            self.procs.stop_all()
        finally:
            super().close()


def _p_names(d: Design) -> list[str]:
    return [f"p.{n}" for n in d.model.device_names]


@pytest.mark.timeout(120)
def test_push_repush_rejection_and_sigint(designs: dict[str, tuple[Path, Design]], tmp_path: Path,
                                          ros_domain: int) -> None:
    (f10, d10), (f20, d20) = designs["g10"], designs["g20"]
    ros = Ros(tmp_path, ros_domain)
    try:
        ros.start("sim", "structure-sim", {"design_file": f10, "p.story_1.damping": SIM_DAMPING,
                                           "ground_motion": "none", "duration": 0.5, "sample_rate": RATE,
                                           "wait_for_subscribers": 0})
        ros.start("ctrl", "active-controller", {"design_file": f10, "sample_rate": RATE})
        ros.wait_for_node("/structure_sim", "sim")
        ros.wait_for_node("/active_controller", "ctrl")
        names = _p_names(d20)
        before = ros.get_parameters("/structure_sim", names)
        assert before["p.story_1.damping"] == pytest.approx(SIM_DAMPING)
        assert ros.get_parameters("/active_controller", ["design_id"])["design_id"] == d10.design_id

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        id_msgs = ros.subscribe("/hybrid_design/design_id", String, qos=latched)
        design = ros.start("design", "hybrid-design-node", {"design_file": f20, "push_timeout": 30.0,
                                                            "params_file": tmp_path / "out" / "design.params.yaml"})
        expected_p = d20.model.p_to_dict(d20.p)

        def pushed() -> bool:
            sim = ros.get_parameters("/structure_sim", names)
            ctrl = ros.get_parameters("/active_controller", ["design_id"])
            return (ctrl["design_id"] == d20.design_id
                    and all(sim[f"p.{k}"] == pytest.approx(v, abs=1e-12) for k, v in expected_p.items()))

        end = time.monotonic() + 60
        while not pushed() and time.monotonic() < end and design.alive():
            ros.spin_for(0.5)
        assert pushed(), f"design not pushed:\n{ros.log('design')}\nsim:\n{ros.log('sim')}\nctrl:\n{ros.log('ctrl')}"

        # the controller runs exactly the file's K
        K = flat_K(d20)
        got = ros.get_parameters("/active_controller", list(K))
        for k, v in K.items():
            assert np.array_equal(np.asarray(got[k]), np.asarray(v)), k
        assert "push of design" in ros.log("design") and "accepted" in ros.log("design")

        # the design node describes the design on its own parameters, and they are read only
        own = ros.get_parameters("/hybrid_design", [*names, *K, "design_id", "mode", "model", "gamma1",
                                                    "energy_true", "energy_bound", "hinf_true", "inputs", "outputs"])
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
        res = ros.set_parameters("/hybrid_design", {"gamma1": 5.0})[0]
        assert not res.successful and "read only" in res.reason
        assert ros.spin_until(lambda: d20.design_id in [m.data for m in id_msgs], 10.0), id_msgs
        params_file = yaml.safe_load((tmp_path / "out" / "design.params.yaml").read_text())
        assert params_file["active_controller"]["ros__parameters"]["design_id"] == d20.design_id

        # re-push on demand after the sim's p was changed behind the node's back
        res = ros.set_parameters("/structure_sim", {"p.story_1.damping": SIM_DAMPING})[0]
        assert res.successful, res.reason
        damping = ros.get_parameters("/structure_sim", ["p.story_1.damping"])["p.story_1.damping"]
        assert damping == pytest.approx(SIM_DAMPING)
        trig = ros.call_service(Trigger, "/hybrid_design/push", Trigger.Request())
        assert trig.success, trig.message
        end = time.monotonic() + 30
        while not pushed() and time.monotonic() < end:
            ros.spin_for(0.3)
        assert pushed(), ros.log("design")

        # a destabilising K is rejected by the controller with the reason; the pushed K stays
        bad = dict(K, Dc=[1e3] * len(K["Dc"]))
        mats = {k: np.reshape(bad[k], bad[f"{k}_shape"]) for k in MATRICES}  # of the model and p in force
        fp = design_fingerprint(d20.model.name, dict(zip(d20.model.device_names, map(float, d20.p))), mats)
        res = ros.set_parameters_atomically("/active_controller", {**bad, "design_id": "destabilising",
                                                                   "design_fingerprint": fp})
        assert not res.successful
        assert "unstable" in res.reason, res.reason
        after = ros.get_parameters("/active_controller", ["Dc", "design_id"])
        assert after["design_id"] == d20.design_id
        assert np.array_equal(np.asarray(after["Dc"]), np.asarray(K["Dc"]))

        # the controller validates K against the pushed design's p, so it holds that p too
        ctrl_p = ros.get_parameters("/active_controller", ["p.story_1.damping"])["p.story_1.damping"]
        assert ctrl_p == pytest.approx(float(d20.p[d20.model.device_names.index("story_1.damping")]))

        # a push the target rejects is logged with the reason (p pushed to a design node: all read only)
        ros.start("design_b", "hybrid-design-node", {"design_file": f20, "push_to_sim": "/hybrid_design",
                                                     "push_to_controller": "''", "push_timeout": 30.0},
                  remap=["__node:=hybrid_design_b"])
        assert ros.spin_until(lambda: "rejected" in ros.log("design_b") or not ros.procs["design_b"].alive(),
                              40.0), ros.log("design_b")
        text = ros.log("design_b")
        assert "push of design" in text and "/hybrid_design: rejected: " in text, text
        assert ros.procs["design_b"].alive()
        assert ros.get_parameters("/active_controller", ["design_id"])["design_id"] == d20.design_id

        # SIGINT: exit code 0
        design.send(signal.SIGINT)
        assert design.wait(timeout=20) == 0, ros.log("design")
    finally:
        ros.close()


@pytest.mark.timeout(120)
def test_compute_at_startup_without_other_nodes_then_sigterm(tmp_path: Path, ros_domain: int) -> None:
    ros = Ros(tmp_path, ros_domain)
    try:
        out = tmp_path / "computed"
        proc = ros.start("design", "hybrid-design-node", {"model": "lu-skelton-5story", "gamma1": 10, "mode": "active",
                                                          "out": out, "push_to_sim": "/no_such_sim",
                                                          "push_to_controller": "/no_such_controller",
                                                          "push_timeout": 1.0})
        ros.wait_for_node("/hybrid_design", "design", timeout=60, srv=(Trigger, "/hybrid_design/push"))
        files = sorted(out.glob("*.yaml"))
        design_files = [f for f in files if not f.name.endswith(".params.yaml")]
        assert len(design_files) == 1 and len(files) == 2, files
        d = load_design(design_files[0])
        own = ros.get_parameters("/hybrid_design", ["design_id", "design_file", "mode", "gamma1", "Dc", "margins"])
        assert own["design_id"] == d.design_id and own["mode"] == "active" and own["gamma1"] == 10.0
        # the margins in the written design and on the node, at the model's rate, as hybrid-design computes them
        from hybrid_design.margins import design_margins

        assert json.loads(own["margins"]) == d.data["margins"]
        ref = design_margins(d.model, d.p, d.controller, d.gamma1, d.model.testbed_sample_rate)
        for key in ("delay_s", "delay_s_perf", "actuator_bandwidth_hz", "actuator_bandwidth_hz_perf",
                    "stiffness_factor", "damping_factor"):
            assert d.data["margins"][key] == pytest.approx(ref[key], rel=1e-6), key
        assert d.data["margins"]["sample_rate"] == d.model.testbed_sample_rate and "margins at" in ros.log("design")
        assert Path(own["design_file"]) == design_files[0].resolve()
        assert np.array_equal(np.asarray(own["Dc"]), d.controller.Dc.ravel())
        # the missing nodes are warnings; the node stays up and answers ~/push
        # (both warnings: the node logs them one after the other, the log may be read in between)
        assert ros.spin_until(lambda: ros.log("design").count("not available") >= 2, 20.0), ros.log("design")
        assert "/no_such_sim" in ros.log("design") and "/no_such_controller" in ros.log("design")
        assert "computing the active design" in ros.log("design")
        trig = ros.call_service(Trigger, "/hybrid_design/push", Trigger.Request())
        assert trig.success and "not available" in trig.message, trig.message
        assert proc.alive()
        proc.send(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0, ros.log("design")
    finally:
        ros.close()


@pytest.mark.timeout(120)
def test_invalid_parameters_exit_2(designs: dict[str, tuple[Path, Design]], tmp_path: Path, ros_domain: int) -> None:
    f10 = designs["g10"][0]
    cases = {
        "mode": {"model": "lu-skelton-5story", "mode": "bogus"},
        "gamma1": {"model": "lu-skelton-5story", "mode": "active", "gamma1": -3.0},
        "push_timeout": {"design_file": f10, "push_timeout": 0.0},
        "design_file or model": {},
        "no_such.yaml": {"design_file": tmp_path / "no_such.yaml"},
        "model": {"model": "no-such-model", "mode": "active"},
        "push_to_sim": {"design_file": f10, "push_to_sim": "/bad name!"},
    }
    env = ros_env(tmp_path, ros_domain)

    def run(params: dict[str, object]) -> subprocess.CompletedProcess:
        return run_node("hybrid-design-node", env, params, timeout=60)

    with ThreadPoolExecutor(2) as pool:
        results = dict(zip(cases, pool.map(run, cases.values())))
    for field, r in results.items():
        assert r.returncode == 2, (field, r.returncode, r.stderr)
        assert field in r.stderr and "Traceback" not in r.stderr, (field, r.stderr)
    assert "allowed" in results["model"].stderr or "built-in" in results["model"].stderr
    assert "one of 'active', 'passive', 'hybrid', got 'bogus'" in results["mode"].stderr
