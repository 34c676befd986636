"""Node-level tests of the plant-side safety and accounting (issues 8 and 9), each against its own reasoning:

* ``structure-sim`` in lock-step with a controller that falls silent for 10 samples: the force is held for
  ``command_timeout`` samples, then zero until commands resume (one watchdog episode); the plant's own record
  equals the ROS-side ``structure/response`` and an offline simulation with the forces worked out by hand;
* ``structure-sim`` with ``monitor_rate``: response/ground only every m-th sample, sensors at full rate;
* ``testbed-bridge`` with the test acting as the DAQ: replayed frames (valid CRC, old sequence numbers) and frames
  from a foreign socket never reach ``structure/sensors``; the counters are exact; when the controller falls
  silent the actuator frames carry zero force with ``ref_seq`` = "no command", never a repeated force.
"""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import AccelStamped
from hybrid_common.actuation import incidence_matrix
from hybrid_common.model import load_model
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from structure_sim.daq_protocol import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, ChannelMap, decode, encode
from structure_sim.ground_motion import make_ground_motion
from structure_sim.simulation import simulate

BIN = Path(sys.executable).parent
MODEL = load_model("lab-5story-si")
NAMES = [a.name for a in MODEL.actuators]
S = np.array([100.0, -50.0, 30.0, 0.0, 20.0])  # story forces (N), within the tendon limits


def _env(tmp: Path, domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_LOG_DIR=str(tmp / "ros_log"), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


def _start(tmp: Path, domain: int, exe: str, params: list[str]) -> subprocess.Popen:
    args = [str(BIN / exe), "--ros-args", *[a for p in params for a in ("-p", p)]]
    return subprocess.Popen(args, env=_env(tmp, domain), stdout=open(tmp / f"{exe}.log", "w"),  # noqa: SIM115
                            stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def _stamp_s(msg) -> float:  # noqa: ANN001
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class Observer:
    """Test node in its own context: records sensors/response/ground; ``answer(k) -> bool`` decides whether the
    sensor sample with index ``k = round(stamp * rate)`` gets the command ``S``."""

    def __init__(self, domain: int, rate: float, answer=None) -> None:  # noqa: ANN001
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node("plant_test_observer", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        qos = QoSProfile(depth=50)
        self.rate, self.answer = rate, answer
        self.sensors: list[JointState] = []
        self.response: list[JointState] = []
        self.ground: list[AccelStamped] = []
        self.pub = self.node.create_publisher(JointState, "actuators/command", qos)
        self.sub = self.node.create_subscription(JointState, "structure/sensors", self._on_sensors, qos)
        self.node.create_subscription(JointState, "structure/response", self.response.append, qos)
        self.node.create_subscription(AccelStamped, "structure/ground_acceleration", self.ground.append, qos)

    def _on_sensors(self, msg: JointState) -> None:
        self.sensors.append(msg)
        if self.answer is not None and self.answer(round(_stamp_s(msg) * self.rate)):
            cmd = JointState()
            cmd.header.stamp = msg.header.stamp
            cmd.name, cmd.effort = list(NAMES), S.tolist()
            self.pub.publish(cmd)

    def spin_until(self, cond, timeout: float) -> bool:  # noqa: ANN001
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
            if cond():
                return True
        return False

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _sim_params(tmp: Path, rate: float, duration: float, *extra: str) -> list[str]:
    return ["model:=lab-5story-si", f"sample_rate:={rate}", "ground_motion:=sine", "sine_amplitude:=0.5",
            "sine_frequency:=2.0", f"duration:={duration}", "lockstep:=true", "exit_on_end:=true",
            f"summary_file:={tmp / 'summary.json'}", f"record_file:={tmp / 'record.npz'}", *extra]


@pytest.mark.timeout(90)
def test_sim_silent_controller_watchdog_record_and_accounting(tmp_path: Path) -> None:
    rate, duration, n = 100.0, 0.5, 51
    silent = set(range(20, 30))
    domain = random.randint(140, 180)
    proc = _start(tmp_path, domain, "structure-sim", _sim_params(
        tmp_path, rate, duration, "lockstep_timeout:=0.05", "command_timeout:=0.03"))
    obs = Observer(domain, rate, answer=lambda k: k not in silent)
    try:
        ok = obs.spin_until(lambda: proc.poll() is not None and len(obs.response) >= n, 40.0)
        obs.spin_until(lambda: False, 0.2)
    finally:
        rc = _stop(proc)
        obs.close()
    log = (tmp_path / "structure-sim.log").read_text()
    assert ok and rc == 0, log
    # by hand: sample 19's command is held over 20, 21, 22 (age <= 3 samples), zero over 23..29, S again from 30
    force = np.tile(S, (n, 1))
    force[23:30] = 0.0
    cidx = np.arange(n)
    cidx[20:23] = 19
    cidx[23:30] = -1
    rec = np.load(tmp_path / "record.npz")
    np.testing.assert_allclose(rec["force"], force, atol=1e-12)
    np.testing.assert_array_equal(rec["command_index"], cidx)
    np.testing.assert_allclose(rec["t"], np.arange(n) / rate, atol=1e-12)
    # the record equals the ROS-side response, and both equal an offline run with those forces
    np.testing.assert_allclose(rec["q"], [m.position for m in obs.response], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rec["qdot"], [m.velocity for m in obs.response], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rec["accel_abs"], [m.effort for m in obs.response], rtol=1e-12, atol=1e-12)
    _, a_k = make_ground_motion("sine", dt=1 / rate, duration=duration, sine_amplitude=0.5, sine_frequency=2.0)
    X, ACC = simulate(MODEL, a_k, 1 / rate, floor_forces=force @ incidence_matrix(MODEL).T)
    np.testing.assert_allclose(rec["q"], X[:, :5], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rec["accel_abs"], ACC, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(rec["a_g"], a_k, atol=1e-12)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["samples"] == n and summary["complete"] and summary["lockstep_timeouts"] == len(silent)
    assert summary["watchdog"]["episodes"] == 1 and summary["watchdog"]["samples_zero_force"] == 7
    assert summary["commands"]["accepted"] == n - len(silent) and summary["commands"]["malformed"] == 0
    rt = summary["realtime"]
    assert (rt["samples"], rt["commands_on_time"], rt["commands_late"], rt["commands_missing"]) == (n, 41, 0, 10)
    assert rt["max_command_age_samples"] == 3 and rt["safe_hold_episodes"] == 1
    assert "command watchdog" in log and "watchdog episodes 1" in log


@pytest.mark.timeout(60)
def test_sim_monitor_rate_decimates_response_and_ground(tmp_path: Path) -> None:
    rate, duration, n = 100.0, 0.3, 31
    domain = random.randint(140, 180)
    proc = _start(tmp_path, domain, "structure-sim", _sim_params(tmp_path, rate, duration, "monitor_rate:=25.0"))
    obs = Observer(domain, rate, answer=lambda k: True)
    try:
        ok = obs.spin_until(lambda: proc.poll() is not None and len(obs.sensors) >= n, 40.0)
        obs.spin_until(lambda: False, 0.2)
    finally:
        rc = _stop(proc)
        obs.close()
    assert ok and rc == 0, (tmp_path / "structure-sim.log").read_text()
    assert [round(_stamp_s(m) * rate) for m in obs.sensors] == list(range(n))
    assert [round(_stamp_s(m) * rate) for m in obs.response] == list(range(0, n, 4))
    assert [round(_stamp_s(m) * rate) for m in obs.ground] == list(range(0, n, 4))
    assert np.load(tmp_path / "record.npz")["t"].size == n  # the plant's record stays full rate


def _udp(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)
    return s


@pytest.mark.timeout(90)
def test_bridge_fresh_frames_only_and_zero_force_when_silent(tmp_path: Path) -> None:
    rate = 100.0
    cmap = ChannelMap.default(MODEL)
    daq, foreign = _udp(), _udp()
    daq_port = daq.getsockname()[1]
    probe = _udp()
    listen_port = probe.getsockname()[1]
    probe.close()
    domain = random.randint(140, 180)
    proc = _start(tmp_path, domain, "testbed-bridge", [
        "model:=lab-5story-si", f"sample_rate:={rate}", f"listen_port:={listen_port}", f"daq_port:={daq_port}",
        "clock:=sim", "command_timeout:=0.03", "keepalive_period:=0.05", f"summary_file:={tmp_path / 'b.json'}"])
    n_live, answered = 60, 30
    obs = Observer(domain, rate, answer=lambda k: k < answered)
    received: list = []
    sent = {"foreign": 0, "replayed": 0}

    def sensor_frame(seq: int, t: float, value: float) -> bytes:
        y = np.full(len(MODEL.sensor_names), value)
        z = np.zeros(MODEL.n_floors)
        return encode(SENSOR_FRAME, seq, t, cmap.sensors_to_raw(y, 0.0, z, z, z))

    def drain() -> None:
        while True:
            try:
                received.append(decode(daq.recv(65535)))
            except BlockingIOError:
                return

    try:
        assert obs.spin_until(lambda: obs.sub.get_publisher_count() > 0 and obs.pub.get_subscription_count() > 0,
                              20.0), (tmp_path / "testbed-bridge.log").read_text()
        # the bridge's first keep-alive: it has matched our subscriber too (frames before are not observed)
        assert obs.spin_until(lambda: drain() or bool(received), 20.0), (tmp_path / "testbed-bridge.log").read_text()
        assert received[0].ref_seq == NO_REF and not np.any(cmap.actuators_from_raw(received[0].values))
        dest = ("127.0.0.1", listen_port)
        for i in range(n_live):
            seq = 1000 + i
            daq.sendto(sensor_frame(seq, i / rate, 1e-3 * (i + 1)), dest)
            foreign.sendto(sensor_frame(seq + 1, (i + 1) / rate, 1e300), dest)  # in order, wrong sender
            for r in (5 + 3 * i, 6 + 3 * i, 7 + 3 * i):  # a replayed run, valid CRC, old numbers: from the DAQ port
                daq.sendto(sensor_frame(r, r / rate, 1e300), dest)
                sent["replayed"] += 1
            sent["foreign"] += 1
            obs.spin_until(lambda: False, 1.0 / rate)
            drain()
        obs.spin_until(lambda: False, 0.3)
        drain()
    finally:
        rc = _stop(proc)
        obs.close()
        daq.close()
        foreign.close()
    log = (tmp_path / "testbed-bridge.log").read_text()
    assert rc == 0, log
    values = np.array([m.position for m in obs.sensors])
    assert values.size and np.abs(values).max() < 1.0, "a replayed or foreign frame reached structure/sensors"
    ks = [round(_stamp_s(m) * rate) for m in obs.sensors]
    assert ks == sorted(set(ks)) and set(ks) <= set(range(n_live)) and len(ks) >= 0.9 * n_live
    np.testing.assert_allclose(values[:, 0], 1e-3 * (np.array(ks) + 1), rtol=1e-12)
    b = json.loads((tmp_path / "b.json").read_text())
    f = b["sensor_frames"]
    assert f["foreign"] == sent["foreign"] and f["accepted"] == n_live and f["lost"] == 0, f
    assert f["resyncs"] == 0 and f["unconfirmed"] + f["reordered"] + f["duplicated"] == sent["replayed"], f
    # actuator frames: commands answer live frames with S; after the controller went silent only "no command"
    # frames with zero force, never a repeated force
    cmds = [fr for fr in received if fr.type == ACTUATOR_FRAME and fr.ref_seq != NO_REF]
    none = [fr for fr in received if fr.type == ACTUATOR_FRAME and fr.ref_seq == NO_REF]
    assert cmds and none, received
    assert all(1000 <= fr.ref_seq < 1000 + answered for fr in cmds)
    for fr in cmds:
        np.testing.assert_allclose(cmap.actuators_from_raw(fr.values), S)
    assert all(not np.any(cmap.actuators_from_raw(fr.values)) for fr in none)
    last_cmd = max(i for i, fr in enumerate(received) if fr.ref_seq != NO_REF)
    assert any(fr.ref_seq == NO_REF for fr in received[last_cmd + 1:])
    assert b["watchdog"]["episodes"] == 1 and b["commands"]["accepted"] <= answered


@pytest.mark.timeout(60)
def test_bad_watchdog_parameters_and_summary_at_sigint(tmp_path: Path) -> None:
    domain = random.randint(140, 180)
    r = subprocess.run([str(BIN / "structure-sim"), "--ros-args", "-p", "sample_rate:=100.0", "-p",
                        "command_timeout:=0.001"], env=_env(tmp_path, domain), capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and "command_timeout" in r.stderr and "0.01" in r.stderr, r.stderr
    r = subprocess.run([str(BIN / "testbed-bridge"), "--ros-args", "-p", "resync_frames:=0"],
                       env=_env(tmp_path, domain), capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "resync_frames" in r.stderr and "[1, 1000]" in r.stderr, r.stderr
    # stopped mid-run: the summary file is still written, and says the record is incomplete
    proc = _start(tmp_path, domain, "structure-sim", ["model:=lab-5story-si", "sample_rate:=100.0",
                                                      "wait_for_subscribers:=0", "ground_motion:=none",
                                                      "duration:=60.0", f"summary_file:={tmp_path / 's.json'}"])
    try:
        end = time.monotonic() + 20.0
        while time.monotonic() < end and "run started" not in (tmp_path / "structure-sim.log").read_text():
            time.sleep(0.1)
        time.sleep(0.5)
    finally:
        rc = _stop(proc)
    assert rc == 0, (tmp_path / "structure-sim.log").read_text()
    s = json.loads((tmp_path / "s.json").read_text())
    assert not s["complete"] and 10 < s["samples"] < 6001 and s["record_samples"] == 6001
    assert s["commands"]["accepted"] == 0 and s["watchdog"]["episodes"] == 0
    assert s["realtime"]["commands_missing"] == s["samples"] and s["realtime"]["max_command_age_samples"] is None
