"""Node-level tests of ``structure-sim``: contract topics and types, sensor names, rate, runtime p validation,
lock-step closed loop with exit on end, exit code 0 on SIGINT.  Each test runs in its claimed ROS domain
(``ros_domain``)."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped
from hybrid_common.actuation import incidence_matrix
from hybrid_common.model import load_model
from ros_harness import NodeProcess, TopicObserver, ros_env, run_node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from structure_sim.ground_motion import make_ground_motion
from structure_sim.simulation import simulate

CONTRACT = {
    "/structure/sensors": "sensor_msgs/msg/JointState",
    "/structure/ground_acceleration": "geometry_msgs/msg/AccelStamped",
    "/structure/response": "sensor_msgs/msg/JointState",
    "/actuators/command": "sensor_msgs/msg/JointState",
}
TOPICS = {"/structure/response": JointState, "/structure/ground_acceleration": AccelStamped, "/clock": Clock,
          "/structure/realtime_status": DiagnosticArray}


class Harness(TopicObserver):
    """The test node recording the plant topics; with ``answer``, each sensor sample is answered on
    ``/actuators/command`` with the story forces ``answer`` (N) of the actuators ``names``."""

    def __init__(self, domain: int, answer: list[float] | None = None, names: list[str] | None = None) -> None:
        super().__init__(domain, "sim_test_observer", TOPICS)
        self.pub = self.publisher("/actuators/command", JointState)
        self.subscribe("/structure/sensors", JointState, None if answer is None else self._answer)
        self.sensors = self.received["/structure/sensors"]
        self.response = self.messages["/structure/response"]
        self.ground = self.messages["/structure/ground_acceleration"]
        self.clock = self.messages["/clock"]
        self.answer, self.names = answer, names

    def _answer(self, msg: JointState) -> None:
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name = list(self.names)
        cmd.effort = list(self.answer)
        self.pub.publish(cmd)


def start(tmp_path: Path, domain: int, params: dict[str, object]) -> NodeProcess:
    return NodeProcess("structure-sim", ros_env(tmp_path, domain), tmp_path / "logs", params)


def stop(proc: NodeProcess, sig: int = signal.SIGINT) -> tuple[int, str]:
    return proc.stop(sig), proc.output()


@pytest.mark.timeout(60)
def test_contract_topics_rate_params_and_sigint(tmp_path, ros_domain):
    domain = ros_domain
    model = load_model("lab-5story-si")
    proc = start(tmp_path, domain, {"model": "lab-5story-si", "sample_rate": 100.0, "ground_motion": "el_centro",
                                    "pga_g": 0.1, "wait_for_subscribers": 1})
    h = Harness(domain)
    try:
        assert h.spin_until(lambda: len(h.sensors) >= 150, 20.0), f"no sensor stream; node output:\n{stop(proc)[1]}"
        topics = dict(h.node.get_topic_names_and_types())
        for name, typ in CONTRACT.items():
            assert typ in topics.get(name, []), f"{name} missing or wrong type: {topics.get(name)}"
        assert h.node.count_publishers("/clock") == 0  # wall clock mode: no /clock
        msg = h.sensors[-1][1]
        assert list(msg.name) == model.sensor_names
        assert len(msg.position) == len(model.sensors) and not msg.velocity and not msg.effort
        assert msg.header.frame_id == "ground"
        r = h.response[-1]
        assert list(r.name) == [f"floor_{i}" for i in range(1, 6)] and len(r.effort) == 5
        # rate: about 100 Hz by arrival times (wall clock) and by stamps
        arr = np.array([t for t, _ in h.sensors[50:]])
        rate = (len(arr) - 1) / (arr[-1] - arr[0])
        st = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in h.sensors[50:]])
        assert 80 < rate < 120, rate
        assert abs(np.median(np.diff(st)) - 0.01) < 2e-3
        assert max(abs(g.accel.linear.x) for g in h.ground) <= 0.1 * 9.80665 + 1e-9
        # runtime p: in-box accepted, out-of-box rejected with a reason naming the device and the bound
        assert h.set_parameters("structure_sim", {"p.story_1.damping": 100.0})[0].successful
        res = h.set_parameters("structure_sim", {"p.story_1.damping": 5000.0})[0]
        assert not res.successful and "story_1.damping" in res.reason and "2097" in res.reason
        # malformed command: logged, counted and ignored; the node keeps running
        bad = JointState()
        bad.name = ["story_1.tendon"]
        bad.effort = [float("nan")]
        h.pub.publish(bad)
        n = len(h.sensors)
        assert h.spin_until(lambda: len(h.sensors) > n + 20, 5.0)
    finally:
        rc, out = stop(proc, signal.SIGINT)
        h.close()
    assert rc == 0, out
    assert "ignored" in out


@pytest.mark.parallel  # may run beside another test (pytest.ini): lock-step (2 s timeout), exact
@pytest.mark.timeout(60)
def test_lockstep_closed_loop_matches_core_and_exits(tmp_path, ros_domain):
    domain = ros_domain
    model = load_model("lab-5story-si")
    names = [a.name for a in model.actuators]
    s = [100.0, -50.0, 30.0, 0.0, 20.0]  # story forces (N), within the tendon limits
    proc = start(tmp_path, domain, {"model": "lab-5story-si", "sample_rate": 100.0, "ground_motion": "sine",
                                    "sine_amplitude": 0.5, "sine_frequency": 2.0, "duration": 1.0, "lockstep": True,
                                    "lockstep_timeout": 2.0, "exit_on_end": True, "p.story_2.stiffness": 1.0e5})
    h = Harness(domain, answer=s, names=names)
    try:
        ok = h.spin_until(lambda: not proc.alive() and len(h.response) >= 101, 25.0)
        h.spin_for(0.3)
    finally:
        rc, out = stop(proc)
        h.close()
    assert ok, out
    assert rc == 0, out
    assert "record finished: 101 samples" in out and "lockstep timeouts 0" in out, out
    assert len(h.response) == 101
    # the start handshake may repeat sample 0 (same stamp and values) until our answer got through; then 1 .. 100
    sensors = [m for _, m in h.sensors]
    copies = next(i for i, m in enumerate(sensors) if m.header.stamp != sensors[0].header.stamp)
    assert all(list(m.position) == list(sensors[0].position) for m in sensors[:copies])
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in sensors[copies - 1:]]
    np.testing.assert_allclose(stamps, np.arange(101) * 0.01, atol=1e-9)
    assert len(h.clock) == 101  # /clock once per sample: not repeated
    # node output vs an offline run of the core with the same (held) story forces -> floor forces T s
    _, a_k = make_ground_motion("sine", dt=0.01, duration=1.0, sine_amplitude=0.5, sine_frequency=2.0)
    p = model.p_from_dict({"story_2.stiffness": 1.0e5})
    F = np.tile(incidence_matrix(model) @ np.array(s), (101, 1))
    X, ACC = simulate(model, a_k, 0.01, p, floor_forces=F)
    Q = np.array([m.position for m in h.response])
    A = np.array([m.effort for m in h.response])
    np.testing.assert_allclose(Q, X[:, :5], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(A, ACC, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose([g.accel.linear.x for g in h.ground], a_k, atol=1e-12)
    # the real-time status: every 10th sample at 100 Hz (10 Hz of sample time: k = 8, 18, ..., 98), then once at the
    # end of the record (k = 100); lock-step answers every sample before the next: all on time, age 0
    rts = h.messages["/structure/realtime_status"]
    got = [(round((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec) * 100), m.status[0].level,
            {kv.key: kv.value for kv in m.status[0].values}) for m in rts]
    ks = [*range(8, 100, 10), 100]
    assert [k for k, _, _ in got] == ks, [k for k, _, _ in got]
    prev = 0
    for k, level, v in got:
        assert v == {"samples": str(k + 1), "commands_on_time": str(k + 1), "commands_late": "0",
                     "commands_missing": "0", "on_time_fraction": "1.0", "max_command_age_samples": "0",
                     "safe_hold_episodes": "0", "command_age_samples": "0", "interval_samples": str(k + 1 - prev),
                     "interval_on_time": str(k + 1 - prev), "tick_overruns": "0",
                     "samples_late": "0"}, (k, v)
        assert level == DiagnosticStatus.OK and rts[0].status[0].name == "/structure_sim"
        prev = k + 1


@pytest.mark.timeout(30)
def test_sigterm_exits_zero(tmp_path, ros_domain):
    domain = ros_domain
    proc = start(tmp_path, domain, {"model": "lu-skelton-5story", "sample_rate": 50.0, "wait_for_subscribers": 0,
                                    "ground_motion": "kanai_tajimi", "pga": 0.1, "time_scale": 10.0})
    h = Harness(domain)
    try:
        assert h.spin_until(lambda: len(h.sensors) >= 20, 15.0), stop(proc)[1]
        assert list(h.sensors[-1][1].name) == load_model("lu-skelton-5story").sensor_names
    finally:
        rc, out = stop(proc, signal.SIGTERM)
        h.close()
    assert rc == 0, out


@pytest.mark.parallel  # may run beside another test (pytest.ini): an exit code, no run
@pytest.mark.timeout(60)
def test_bad_parameter_exits_with_message(tmp_path, ros_domain):
    r = run_node("structure-sim", ros_env(tmp_path, ros_domain), {"ground_motion": "el_centro", "pga": -1.0},
                 timeout=40)
    assert r.returncode == 2 and "pga" in r.stdout + r.stderr
