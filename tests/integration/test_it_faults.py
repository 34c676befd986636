"""Faults at topic level: malformed and stale sensor messages leave the controller alive and commanding zero force;
after the sim node is killed and restarted mid-run the controller resumes commanding."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.model import load_model
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

DT = 0.005


def _ns(msg) -> int:  # noqa: ANN001
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _state(status: list) -> str | None:
    if not status:
        return None
    return {kv.key: kv.value for kv in status[-1].status[0].values}.get("state")


@pytest.mark.timeout(90)
def test_malformed_and_stale_sensors_give_zero_force(processes, observer, lab_active_design):
    model = load_model("lab-5story-si")
    names = model.sensor_names
    # (synthetic samples: a displacement unrelated to its floor's velocity; the sensor checks are tested on a
    # simulated building in tests/unit/test_sensor_faults_closed_loop.py)
    ctrl = processes("active-controller", {"design_file": str(lab_active_design), "sample_rate": 1 / DT,
                                           "stale_timeout": 0.3, "sensor_checks": False})
    qos = QoSProfile(depth=100)
    cmds: dict[int, list[float]] = {}
    u: dict[int, list[float]] = {}
    observer.subscribe("/actuators/command", JointState, lambda m: cmds.__setitem__(_ns(m), list(m.effort)), qos)
    all_cmds = observer.received["/actuators/command"]
    observer.subscribe("/controller/floor_forces", JointState, lambda m: u.__setitem__(_ns(m), list(m.effort)), qos)
    status = observer.subscribe("/controller/status", DiagnosticArray, qos=qos)
    pub = observer.publisher("/structure/sensors", JointState)
    assert observer.spin_until(lambda: pub.get_subscription_count() > 0 and len(status) > 0, 30.0), ctrl.output()
    observer.spin_for(0.3)

    k = [0]

    def send(values, stamp_ns=None, sig_names=None) -> int:  # noqa: ANN001
        k[0] += 1
        ns = int(round(k[0] * DT * 1e9)) if stamp_ns is None else stamp_ns
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        msg.header.frame_id = "ground"
        msg.name = list(sig_names if sig_names is not None else names)
        msg.position = [float(v) for v in values]
        pub.publish(msg)
        observer.spin_for(DT)
        return ns

    def y(i: int) -> np.ndarray:
        return 2e-3 * np.sin(0.3 * i + np.arange(len(names)))

    valid, bad = [], {}
    for i in range(20):
        valid.append(send(y(i)))
    nan = y(20)
    nan[2] = float("nan")
    bad["nan"] = send(nan)
    for i in range(21, 26):
        valid.append(send(y(i)))
    bad["wrong_length"] = send(y(26)[:-1])
    bad["inf"] = send(np.full(len(names), np.inf))
    bad["unknown_name"] = send(y(27), sig_names=names[:-1] + ["floor_9.position"])
    for i in range(28, 33):
        valid.append(send(y(i)))
    bad["stamp_backwards"] = send(y(33), stamp_ns=valid[2] + 1_000)  # earlier than the last sample
    for i in range(34, 39):
        valid.append(send(y(i)))
    # (the command and the floor forces answering a sample are two messages: wait for both)
    assert observer.spin_until(lambda: all(s in cmds and s in u for s in valid + list(bad.values())), 10.0), \
        ctrl.output()
    for what, s in bad.items():
        assert not np.any(cmds[s]) and not np.any(u[s]), (what, cmds[s], u[s])
    assert all(np.any(u[s]) for s in valid[1:])  # the controller answers valid samples with nonzero force
    assert ctrl.alive()

    # silence (stale sensors): safe_hold, zero force commanded
    t_quiet = time.monotonic()
    assert observer.spin_until(lambda: _state(status) == "safe_hold", 5.0), ctrl.output()
    observer.spin_for(0.6)
    late = [m for t, m in all_cmds if t > t_quiet + 0.4]  # stale_timeout 0.3 s + slack
    assert late and all(not np.any(m.effort) for m in late)
    assert ctrl.alive()
    # fresh samples: running again with nonzero force
    resumed = [send(y(i)) for i in range(40, 60)]
    assert observer.spin_until(lambda: all(s in u for s in resumed), 10.0)
    assert any(np.any(u[s]) for s in resumed[1:])
    n_status, end, i = len(status), time.monotonic() + 5.0, 60  # keep the samples coming until a new status
    while time.monotonic() < end and not (len(status) > n_status and _state(status) == "running"):
        send(y(i))
        i += 1
    assert _state(status) == "running"
    counts = {kv.key: kv.value for kv in status[-1].status[0].values}
    assert int(counts["count.non_finite"]) >= 2 and int(counts["count.wrong_length"]) >= 1
    assert int(counts["count.stamp_backwards"]) >= 1 and int(counts["count.unknown_name"]) >= 1
    assert ctrl.alive()


@pytest.mark.timeout(120)
def test_sim_killed_and_restarted_controller_resumes(processes, observer, lab_active_design):
    rate = 100.0
    sim_params = {"design_file": str(lab_active_design), "sample_rate": rate, "ground_motion": "el_centro",
                  "pga_g": 0.1, "wait_for_subscribers": 1}
    ctrl = processes("active-controller", {"design_file": str(lab_active_design), "sample_rate": rate,
                                           "stale_timeout": 0.2})
    sim = processes("structure-sim", sim_params, name="sim_first")
    qos = QoSProfile(depth=100)
    observer.subscribe("/actuators/command", JointState, qos=qos)
    cmds = observer.received["/actuators/command"]
    sensors = observer.subscribe("/structure/sensors", JointState, qos=qos)
    status = observer.subscribe("/controller/status", DiagnosticArray, qos=qos)

    def answered_nonzero(since: float) -> int:
        stamps = {_ns(m) for m in sensors}
        return sum(1 for t, m in cmds if t > since and _ns(m) in stamps and np.any(m.effort))

    assert observer.spin_until(lambda: answered_nonzero(0.0) >= 100, 40.0), sim.output() + ctrl.output()
    # status is published at 1 Hz: wait for one (the first may predate the subscription's matching)
    assert observer.spin_until(lambda: _state(status) == "running", 5.0), ctrl.output()

    sim.kill()  # SIGKILL mid-run: no goodbye
    t_kill = time.monotonic()
    assert observer.spin_until(lambda: _state(status) == "safe_hold", 5.0), ctrl.output()
    observer.spin_for(0.5)
    after = [m for t, m in cmds if t > t_kill + 0.4]
    assert after and all(not np.any(m.effort) for m in after), "controller must command zero force while stale"
    assert ctrl.alive()

    sim2 = processes("structure-sim", sim_params, name="sim_restarted")
    t_restart = time.monotonic()
    assert observer.spin_until(lambda: answered_nonzero(t_restart) >= 100, 40.0), sim2.output() + ctrl.output()
    assert observer.spin_until(lambda: _state(status) == "running", 5.0)
    assert ctrl.alive() and sim2.alive()
    # the resumption reset the controller state: counted on the status topic
    resets = {kv.key: kv.value for kv in status[-1].status[0].values}["count.state_reset"]
    assert int(resets) >= 1, ctrl.output()
    assert sim2.stop(signal.SIGINT) == 0
