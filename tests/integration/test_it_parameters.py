"""Parameters at topic/service level: the design node's p and K arrive in the running sim and controller; an
invalid K is rejected with a reason and the old controller stays in force."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.signal as ssig
from hybrid_common.design_io import load_design
from independent import design_fingerprint
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

# may run beside another test (pytest.ini, marker parallel): parameter pushes, samples sent by the test, exact commands
pytestmark = pytest.mark.parallel

BIN = Path(sys.executable).parent

MATS = ("Ac", "Bc", "Cc", "Dc")


@pytest.mark.timeout(120)
@pytest.mark.sim_only  # reads the structure_sim node's p.* parameters (the bridge's fake DAQ takes p at start)
@pytest.mark.skipif(not (BIN / "hybrid-design-node").is_file(), reason="hybrid-design-node not installed")
def test_design_node_pushes_p_to_sim_and_K_to_controller(processes, observer, lab_hybrid_design, lab_active_design_b):
    hyb = load_design(lab_hybrid_design)
    assert np.any(hyb.p > 0)  # the hybrid design adds a damper: its arrival is visible
    sim = processes("structure-sim", {"model": "lab-5story-si", "sample_rate": 50.0, "ground_motion": "none",
                                      "duration": 600.0, "wait_for_subscribers": 0})
    ctrl = processes("active-controller", {"design_file": str(lab_active_design_b), "sample_rate": 50.0})
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ids = observer.subscribe("/hybrid_design/design_id", String, qos=latched)
    push_status = observer.subscribe("/hybrid_design/push_status", String, qos=latched)
    p_names = [f"p.{n}" for n in hyb.model.device_names]

    def sim_p() -> np.ndarray:
        return np.array(list(observer.get_parameters("/structure_sim", p_names).values()), float)

    assert np.allclose(sim_p(), 0.0), sim.output()   # before: bare sim
    assert observer.get_parameters("/active_controller", ["design_id"])["design_id"] != hyb.design_id

    design_node = processes("hybrid-design-node", {"design_file": str(lab_hybrid_design)})
    assert observer.spin_until(lambda: hyb.design_id in [m.data for m in ids], 40.0), design_node.output()

    def arrived() -> bool:
        return np.allclose(sim_p(), hyb.p, rtol=1e-12, atol=0)

    assert observer.spin_until(arrived, 30.0), design_node.output() + sim.output()
    want = {k: np.asarray(getattr(hyb.controller, k), float) for k in MATS}

    def k_arrived() -> bool:
        vals = observer.get_parameters("/active_controller", ["design_id", *MATS, *(f"{k}_shape" for k in MATS)])
        if vals["design_id"] != hyb.design_id:
            return False
        return all(list(vals[f"{k}_shape"]) == list(want[k].shape)
                   and np.allclose(vals[k], want[k].ravel(), rtol=1e-12) for k in MATS)

    assert observer.spin_until(k_arrived, 30.0), design_node.output() + ctrl.output()
    # the design node publishes the outcome once both answers reached it, possibly just after K is visible

    def both_accepted() -> bool:
        pushes = [json.loads(m.data) for m in push_status]
        return any(s["design_id"] == hyb.design_id and s["complete"]
                   and {k: t["state"] for k, t in s["targets"].items()} == {"p": "accepted", "K": "accepted"}
                   for s in pushes)

    assert observer.spin_until(both_accepted, 10.0), [m.data for m in push_status] + [design_node.output()]
    assert sim.alive() and ctrl.alive() and design_node.alive()


@pytest.mark.timeout(90)
def test_invalid_K_rejected_with_reason_old_K_stays(processes, observer, lab_active_design):
    design = load_design(lab_active_design)
    K = design.controller
    rate = 200.0
    ctrl = processes("active-controller", {"design_file": str(lab_active_design), "sample_rate": rate,
                                           "stale_timeout": 5.0})
    ready = observer.parameter_client("/active_controller").services_are_ready
    assert observer.spin_until(ready, 30.0), ctrl.output()
    nc = K.Ac.shape[0]
    unstable = K.Ac + 1e3 * np.eye(nc)
    bad_requests = [
        # wrong length: Ac has one value too few for its declared shape
        [Parameter("Ac", Parameter.Type.DOUBLE_ARRAY, [float(v) for v in K.Ac.ravel()[:-1]])],
        # shapes that do not fit the model (a 3-input controller for 8 sensors)
        [Parameter("Bc", Parameter.Type.DOUBLE_ARRAY, [0.0] * (nc * 3)),
         Parameter("Bc_shape", Parameter.Type.INTEGER_ARRAY, [nc, 3])],
        # destabilising: a strongly unstable controller, as a new design with its own id and fingerprint (so that
        # it is the validation that refuses it, not the design check)
        [Parameter("Ac", Parameter.Type.DOUBLE_ARRAY, [float(v) for v in unstable.ravel()]),
         Parameter("design_id", Parameter.Type.STRING, "unstable"),
         Parameter("design_fingerprint", Parameter.Type.STRING,
                   design_fingerprint(design.model.name, design.model.p_to_dict(design.p),
                                      {"Ac": unstable, "Bc": K.Bc, "Cc": K.Cc, "Dc": K.Dc}))],
        # NaN
        [Parameter("Dc", Parameter.Type.DOUBLE_ARRAY, [float("nan")] * K.Dc.size)],
    ]
    for req in bad_requests:
        res = observer.set_parameters_atomically("/active_controller", req)
        assert not res.successful, [p.name for p in req]
        assert res.reason.startswith("rejected") and len(res.reason) > 15, res.reason
        if any(p.name == "design_fingerprint" for p in req):
            assert "stab" in res.reason, res.reason  # refused by the validation, for its instability
    # the parameters still hold the design's K
    got = observer.get_parameters("/active_controller", MATS)
    for k in MATS:
        np.testing.assert_array_equal(np.array(got[k]), np.asarray(getattr(K, k)).ravel())
    assert ctrl.alive()

    # ... and the design's K commands: answers to two samples equal the ZOH-discretised design controller
    u_got: dict[int, list[float]] = {}
    from diagnostic_msgs.msg import DiagnosticArray

    observer.subscribe("/controller/floor_forces", JointState,
                       lambda m: u_got.__setitem__(m.header.stamp.nanosec, list(m.effort)))
    status = observer.subscribe("/controller/status", DiagnosticArray)
    pub = observer.publisher("/structure/sensors", JointState)
    assert observer.wait_matched(20.0, subscribed=(), published=["/structure/sensors"])
    observer.spin_for(0.5)
    rng = np.random.default_rng(3)
    ys = [1e-3 * rng.standard_normal(8), 1e-3 * rng.standard_normal(8)]
    for i, y in enumerate(ys):
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 5_000_000 * (i + 1)
        msg.header.frame_id = "ground"
        msg.name = design.model.sensor_names
        msg.position = [float(v) for v in y]
        pub.publish(msg)
        observer.spin_for(0.05)
    assert observer.spin_until(lambda: len(u_got) >= 2, 10.0), ctrl.output()
    Ad, Bd, Cd, Dd, _ = ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), 1.0 / rate, method="zoh")
    u1 = Dd @ ys[0]
    u2 = Cd @ (Bd @ ys[0]) + Dd @ ys[1]
    np.testing.assert_allclose(u_got[5_000_000], u1, rtol=1e-9, atol=1e-9 * np.abs(u1).max())
    np.testing.assert_allclose(u_got[10_000_000], u2, rtol=1e-9, atol=1e-9 * np.abs(u2).max())
    assert observer.spin_until(lambda: status and any(
        kv.key == "count.rejected_K" and int(kv.value) >= len(bad_requests) for kv in status[-1].status[0].values), 5.0)
    assert ctrl.alive()
