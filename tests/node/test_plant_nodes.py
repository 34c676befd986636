"""Node-level tests of the plant-side safety and accounting, each against its own reasoning:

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
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import AccelStamped
from hybrid_common.actuation import incidence_matrix
from hybrid_common.contract import COMMAND, GROUND_ACCELERATION, MONITOR_PHASE, RESPONSE, SENSORS
from hybrid_common.model import load_model
from rclpy.qos import QoSProfile
from ros_harness import ProcessGroup, TopicObserver, drain_frames, free_udp_ports, ros_env, run_node, udp_socket
from sensor_msgs.msg import JointState
from structure_sim.daq_channels import ChannelMap
from structure_sim.daq_codec import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, encode
from structure_sim.ground_motion import make_ground_motion
from structure_sim.simulation import simulate

MODEL = load_model("lab-5story-si")
NAMES = [a.name for a in MODEL.actuators]
S = np.array([100.0, -50.0, 30.0, 0.0, 20.0])  # story forces (N), within the tendon limits


def _stamp_s(msg) -> float:  # noqa: ANN001
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _plant_observer(domain: int, rate: float, answer: Callable[[int], bool] | None = None) -> TopicObserver:
    """Test node recording sensors/response/ground (``messages[SENSORS]`` ...); ``answer(k) -> bool`` decides
    whether the sensor sample with index ``k = round(stamp * rate)`` gets the command ``S`` on ``COMMAND``."""
    obs = TopicObserver(domain, "plant_test_observer", {RESPONSE: JointState, GROUND_ACCELERATION: AccelStamped},
                        qos=QoSProfile(depth=50))
    pub = obs.publisher(COMMAND, JointState)

    def on_sensors(msg: JointState) -> None:
        if answer is not None and answer(round(_stamp_s(msg) * rate)):
            cmd = JointState()
            cmd.header.stamp = msg.header.stamp
            cmd.name, cmd.effort = list(NAMES), S.tolist()
            pub.publish(cmd)

    obs.subscribe(SENSORS, JointState, on_sensors)
    return obs


def _sim_params(tmp: Path, rate: float, duration: float, **extra: object) -> dict[str, object]:
    return {"model": "lab-5story-si", "sample_rate": rate, "ground_motion": "sine", "sine_amplitude": 0.5,
            "sine_frequency": 2.0, "duration": duration, "lockstep": True, "exit_on_end": True,
            "summary_file": str(tmp / "summary.json"), "record_file": str(tmp / "record.npz"), **extra}


@pytest.mark.timeout(90)
def test_sim_silent_controller_watchdog_record_and_accounting(tmp_path: Path, ros_domain: int) -> None:
    rate, duration, n = 100.0, 0.5, 51
    silent = set(range(20, 30))
    with ProcessGroup(ros_env(tmp_path, ros_domain), tmp_path) as group:
        proc = group.start("structure-sim", _sim_params(tmp_path, rate, duration, lockstep_timeout=0.05,
                                                        command_timeout=0.03))
        with _plant_observer(ros_domain, rate, answer=lambda k: k not in silent) as obs:
            ok = obs.spin_until(lambda: not proc.alive() and obs.count(RESPONSE) >= n, 40.0)
            obs.spin_for(0.2)
            rc = proc.stop()
            response = obs.messages[RESPONSE]
    log = proc.output()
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
    np.testing.assert_allclose(rec["q"], [m.position for m in response], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rec["qdot"], [m.velocity for m in response], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rec["accel_abs"], [m.effort for m in response], rtol=1e-12, atol=1e-12)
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
def test_sim_monitor_rate_decimates_response_and_ground(tmp_path: Path, ros_domain: int) -> None:
    rate, duration, n = 100.0, 0.3, 31
    with ProcessGroup(ros_env(tmp_path, ros_domain), tmp_path) as group:
        proc = group.start("structure-sim", _sim_params(tmp_path, rate, duration, monitor_rate=25.0))
        with _plant_observer(ros_domain, rate, answer=lambda k: True) as obs:
            ok = obs.spin_until(lambda: not proc.alive() and obs.count(SENSORS) >= n, 40.0)
            obs.spin_for(0.2)
            rc = proc.stop()
            sensors, response, ground = (obs.messages[t] for t in (SENSORS, RESPONSE, GROUND_ACCELERATION))
    assert ok and rc == 0, proc.output()
    ks = [round(_stamp_s(m) * rate) for m in sensors]
    assert ks[ks.index(1) - 1:] == list(range(n)) and set(ks[:ks.index(1)]) == {0}  # sample 0 may repeat (start)
    # every 4th sample, each topic at its own phase (a sample carries at most one monitoring publication)
    phase = {t: MONITOR_PHASE[t] % 4 for t in (RESPONSE, GROUND_ACCELERATION)}
    assert [round(_stamp_s(m) * rate) for m in response] == list(range(phase[RESPONSE], n, 4))
    assert [round(_stamp_s(m) * rate) for m in ground] == list(range(phase[GROUND_ACCELERATION], n, 4))
    assert np.load(tmp_path / "record.npz")["t"].size == n  # the plant's record stays full rate


@pytest.mark.timeout(90)
def test_bridge_fresh_frames_only_and_zero_force_when_silent(tmp_path: Path, ros_domain: int) -> None:
    """An authenticated link (``daq_key_file``): only the DAQ's tagged, fresh frames of its link are published; a
    foreign sender, replayed old frames (also a burst of 50, not a restart) and untagged or forged datagrams from
    the DAQ's own address are counted and dropped; the bridge's frames carry the tag."""
    rate = 100.0
    cmap = ChannelMap.default(MODEL)
    daq, foreign = udp_socket(), udp_socket()
    daq_port = daq.getsockname()[1]
    (listen_port,) = free_udp_ports(1)
    n_live, answered = 60, 30
    received: list = []
    sent = {"foreign": 0, "replayed": 0, "burst": 0, "forged": 0}
    key = b"a shared key of the DAQ link, 40 bytes.."
    (tmp_path / "daq.key").write_bytes(key)

    def sensor_frame(seq: int, t: float, value: float, with_key: bytes | None = key) -> bytes:
        y = np.full(len(MODEL.sensor_names), value)
        z = np.zeros(MODEL.n_floors)
        return encode(SENSOR_FRAME, seq, t, cmap.sensors_to_raw(y, 0.0, z, z, z), link=0xABC, key=with_key)

    def drain() -> None:
        received.extend(drain_frames(daq, key))

    try:
        with ProcessGroup(ros_env(tmp_path, ros_domain), tmp_path) as group:
            proc = group.start("testbed-bridge", {
                "model": "lab-5story-si", "sample_rate": rate, "listen_port": listen_port, "daq_port": daq_port,
                "clock": "sim", "command_timeout": 0.1, "keepalive_period": 0.05,
                "summary_file": str(tmp_path / "b.json"), "daq_key_file": str(tmp_path / "daq.key")})
            with _plant_observer(ros_domain, rate, answer=lambda k: k < answered) as obs:
                assert obs.wait_matched(20.0, subscribed=[SENSORS], published=[COMMAND]), proc.output()
                # the bridge's first keep-alive: it has matched our subscriber too (frames before are not observed)
                assert obs.spin_until(lambda: drain() or bool(received), 20.0), proc.output()
                assert received[0].ref_seq == NO_REF and not np.any(cmap.actuators_from_raw(received[0].values))
                dest = ("127.0.0.1", listen_port)
                for i in range(n_live):
                    seq = 3000 + i
                    daq.sendto(sensor_frame(seq, i / rate, 1e-3 * (i + 1)), dest)
                    foreign.sendto(sensor_frame(seq + 1, (i + 1) / rate, 1e300), dest)  # in order, wrong sender
                    # the next frame, in order, from the DAQ's address: without a tag, or with another key's
                    daq.sendto(sensor_frame(seq + 1, (i + 1) / rate, 1e300, None), dest)
                    daq.sendto(sensor_frame(seq + 1, (i + 1) / rate, 1e300, b"another key" * 2), dest)
                    sent["forged"] += 1
                    for r in (5 + 3 * i, 6 + 3 * i, 7 + 3 * i):  # a replayed run, valid CRC, old numbers, DAQ port
                        daq.sendto(sensor_frame(r, r / rate, 1e300), dest)
                        sent["replayed"] += 1
                    if i == n_live // 2:  # a burst of 50 old frames of this link between two live ones
                        for r in range(1000, 1050):
                            daq.sendto(sensor_frame(r, r / rate, 1e300), dest)
                            sent["replayed"] += 1
                            sent["burst"] += 1
                    sent["foreign"] += 1
                    obs.spin_for(1.0 / rate)
                    drain()
                obs.spin_for(0.3)
                drain()
                rc = proc.stop()
                sensors = obs.messages[SENSORS]
    finally:
        daq.close()
        foreign.close()
    log = proc.output()
    assert rc == 0, log
    values = np.array([m.position for m in sensors])
    assert values.size and np.abs(values).max() < 1.0, "a replayed or foreign frame reached structure/sensors"
    ks = [round(_stamp_s(m) * rate) for m in sensors]
    assert ks == sorted(set(ks)) and set(ks) <= set(range(n_live)) and len(ks) >= 0.9 * n_live
    np.testing.assert_allclose(values[:, 0], 1e-3 * (np.array(ks) + 1), rtol=1e-12)
    b = json.loads((tmp_path / "b.json").read_text())
    f = b["sensor_frames"]
    assert f["foreign"] == sent["foreign"] and f["accepted"] == n_live and f["lost"] == 0, f
    # the burst is not taken as a DAQ restart (same link id, numbers going back): refused as replayed
    assert f["resyncs"] == 0 and f["restarts"] == 0 and f["replayed"] >= sent["burst"] == 50, f
    assert f["unconfirmed"] + f["reordered"] + f["duplicated"] + f["replayed"] == sent["replayed"], f
    assert f["corrupt_by_reason"] == {"unauthenticated": sent["forged"], "forged": sent["forged"]}, f
    assert b["link"]["daq"] == 0xABC and b["link"]["authenticated"], b["link"]
    # actuator frames: commands answer live frames with S; after the controller went silent only "no command"
    # frames with zero force, never a repeated force
    cmds = [fr for fr in received if fr.type == ACTUATOR_FRAME and fr.ref_seq != NO_REF]
    none = [fr for fr in received if fr.type == ACTUATOR_FRAME and fr.ref_seq == NO_REF]
    assert cmds and none, received
    assert all(3000 <= fr.ref_seq < 3000 + answered for fr in cmds)
    for fr in cmds:
        np.testing.assert_allclose(cmap.actuators_from_raw(fr.values), S)
    assert all(not np.any(cmap.actuators_from_raw(fr.values)) for fr in none)
    last_cmd = max(i for i, fr in enumerate(received) if fr.ref_seq != NO_REF)
    assert any(fr.ref_seq == NO_REF for fr in received[last_cmd + 1:])
    assert b["watchdog"]["episodes"] == 1 and b["commands"]["accepted"] <= answered, b


@pytest.mark.timeout(60)
def test_bad_watchdog_parameters_and_summary_at_sigint(tmp_path: Path, ros_domain: int) -> None:
    env = ros_env(tmp_path, ros_domain)
    r = run_node("structure-sim", env, {"sample_rate": 100.0, "command_timeout": 0.001}, timeout=30)
    assert r.returncode == 2 and "command_timeout" in r.stderr and "0.01" in r.stderr, r.stderr
    r = run_node("testbed-bridge", env, {"resync_frames": 0}, timeout=30)
    assert r.returncode == 2 and "resync_frames" in r.stderr and "[1, 1000]" in r.stderr, r.stderr
    (tmp_path / "short.key").write_text("too short")
    r = run_node("testbed-bridge", env, {"daq_key_file": str(tmp_path / "short.key")}, timeout=30)
    assert r.returncode == 2 and "daq_key_file" in r.stderr and "16 to 1024 bytes" in r.stderr, r.stderr
    # stopped mid-run: the summary file is still written, and says the record is incomplete
    with ProcessGroup(env, tmp_path) as group:
        proc = group.start("structure-sim", {"model": "lab-5story-si", "sample_rate": 100.0,
                                             "wait_for_subscribers": 0, "ground_motion": "none", "duration": 60.0,
                                             "summary_file": str(tmp_path / "s.json")})
        end = time.monotonic() + 20.0
        while time.monotonic() < end and "run started" not in proc.output():
            time.sleep(0.1)
        time.sleep(0.5)
        rc = proc.stop()
    assert rc == 0, proc.output()
    s = json.loads((tmp_path / "s.json").read_text())
    assert not s["complete"] and 10 < s["samples"] < 6001 and s["record_samples"] == 6001
    assert s["commands"]["accepted"] == 0 and s["watchdog"]["episodes"] == 0
    assert s["realtime"]["commands_missing"] == s["samples"] and s["realtime"]["max_command_age_samples"] is None
