"""Sensor faults against the live ``active-controller`` process, on the closed loop with a building that is not the
design model (issue 18, item 3; docs/sensor_supervision.md).

The test process simulates the lab building with every story's stiffness and damping perturbed by up to 15 %
(exact ZOH discretisation) under El Centro at 0.15 g, in lock-step with the controller at 200 Hz.  It publishes each
sample and applies the floor forces that answer it.  The controller runs with ``plausibility_pga`` 0.15 g and its
default sensor checks.  Healthy for 2 s, then the fault: its first zero force must come within the documented time,
every command must stay zero from then on, and the status must count the fault kind.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.constants import G_STD
from hybrid_common.design_io import controller_to_dict, save_design
from hybrid_common.model import load_model
from hybrid_common.plant import build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a
from hybrid_testbed.eval_perturbation import perturbed_model
from rclpy.qos import QoSProfile
from ros_harness import NodeProcess, TopicObserver, ros_env
from sensor_msgs.msg import JointState
from structure_sim.ground_motion import make_ground_motion

RATE = 200.0
T = 1.0 / RATE
PGA = 0.15 * G_STD
T_FAULT = 2.0
STUCK, FROZEN, WINDOW = 0.25, 0.1, 0.1  # the controller's defaults (docs/parameters.md)


def _held(channels: list[int]):  # noqa: ANN202
    held: dict[int, float] = {}

    def fault(y: np.ndarray) -> np.ndarray:
        y = y.copy()
        for i in channels:
            held.setdefault(i, float(y[i]))
            y[i] = held[i]
        return y
    return fault


@pytest.mark.timeout(180)
@pytest.mark.parametrize(("fault", "kind", "bound_s"), [
    (_held([3]), "stuck_channel", STUCK + T),
    (_held(list(range(8))), "frozen_sensors", FROZEN + T),
    (lambda y: y * np.r_[np.ones(4), 0.5, np.ones(3)], "inconsistent_sensors", 2 * WINDOW),
], ids=["stuck", "frozen", "gain"])
def test_a_sensor_fault_on_the_live_closed_loop_gives_zero_force_in_time(tmp_path: Path, ros_domain: int, fault,  # noqa: ANN001
                                                                         kind: str, bound_s: float) -> None:
    model = load_model("lab-5story-si")
    p = np.zeros(len(model.devices))
    K = solve_step_a(standard_plant(build_plant(model), p), 50.0).controller
    path = tmp_path / "design.yaml"
    save_design(path, {"model": model.name, "mode": "active", "gamma1": 50.0, "design_id": "faults",
                       "p": model.p_to_dict(p),
                       "controller": controller_to_dict(K, model.sensor_names, model.input_names)}, model)
    sp = standard_plant(build_plant(perturbed_model(model, 1, 0.15, 0)), p)
    n = sp.A.shape[0]
    B = np.hstack([sp.hinf.Bw[:, :1], sp.Bu])
    E = sla.expm(np.block([[sp.A, B], [np.zeros((B.shape[1], n + B.shape[1]))]]) * T)
    Ad, Bd = E[:n, :n], E[:n, n:]
    _gm, ag = make_ground_motion("el_centro", dt=T, duration=T_FAULT + 1.5, pga=PGA)
    proc = NodeProcess("active-controller", ros_env(tmp_path, ros_domain), tmp_path, name="ctl",
                       params={"design_file": str(path), "sample_rate": RATE, "plausibility_pga": PGA,
                               "stale_timeout": 5.0})
    obs = TopicObserver(ros_domain, "fault_tester")
    try:
        qos = QoSProfile(depth=50)
        forces: dict[int, np.ndarray] = {}
        obs.subscribe("/controller/floor_forces", JointState,
                      lambda m: forces.__setitem__(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                                   np.asarray(m.effort, float)), qos)
        status = obs.subscribe("/controller/status", DiagnosticArray)
        pub = obs.publisher("/structure/sensors", JointState, qos)
        assert obs.spin_until(lambda: pub.get_subscription_count() > 0
                              and obs.node.count_publishers("/controller/floor_forces") > 0, 30.0), proc.tail()
        obs.spin_for(0.3)
        x = np.zeros(n)
        us = []
        k_fault = round(T_FAULT / T)
        for k, a in enumerate(ag):
            y = sp.Cy @ x + sp.hinf.Dyw[:, 0] * (-a)
            if k >= k_fault:
                y = fault(y)
            msg = JointState()
            stamp = 1000 * 10**9 + round(k * T * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
            msg.header.frame_id = "ground"
            msg.name = model.sensor_names
            msg.position = [float(v) for v in y]
            pub.publish(msg)
            assert obs.spin_until(lambda s=stamp: s in forces, 10.0), f"no answer to sample {k}: {proc.tail()}"
            u = forces[stamp]
            us.append(u)
            x = Ad @ x + Bd @ np.r_[-a, u]
        U = np.array(us)
        assert np.all(np.abs(U[1:k_fault]).max(axis=1) > 0), "the healthy loop commands force on every sample"
        zero = np.flatnonzero(~np.any(U[k_fault:], axis=1))
        assert zero.size, "the fault never gave zero force"
        first = k_fault + int(zero[0])
        assert k_fault <= first <= k_fault + round(bound_s / T), ((first - k_fault) * T, bound_s)
        assert not np.any(U[k_fault + round(bound_s / T):]), "zero force from the documented time on"
        assert obs.spin_until(lambda: bool(status) and int({kv.key: kv.value for kv in status[-1].status[0].values}
                                                            .get(f"count.{kind}", "0")) > 0, 5.0)
    finally:
        obs.close()
        rc = proc.stop()
    assert rc == 0, proc.tail()
