"""Node-level tests of the lock-step start handshake (``structure_sim.plant_messages.StartHandshake``): the start
does not depend on discovery order, and another run's controller can neither start nor step a lock-step plant.

``structure-sim`` in lock-step with run id ``run-a`` and a start gate node that only subscribes
``structure/sensors``; on the same topics a controller of another run (``run-b``) answers every sample it sees,
with another force.  The race is made deterministic: this run's controller is created only after the plant has
published sample 0 several times (sample 0 "lost" to discovery), and it ignores the first two copies it gets
(its answer "lost").  By hand: sample 0 repeats (same stamp, same values) and nothing steps until this run's
answer; then every sample is answered on time, each once (extra answers to copies are counted and dropped); the
record equals an offline simulation with this run's force on every sample.

``testbed-bridge`` in lock-step, the test acting as a lock-step DAQ: the same handshake on the first frame's
sample; the other run's commands are never forwarded, this run's answer to each frame goes out once.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.actuation import incidence_matrix
from hybrid_common.contract import COMMAND, SENSORS
from hybrid_common.model import load_model
from rclpy.qos import QoSProfile
from ros_harness import ProcessGroup, TopicObserver, drain_frames, free_udp_ports, ros_env, udp_socket
from sensor_msgs.msg import JointState
from structure_sim.daq_channels import ChannelMap
from structure_sim.daq_codec import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, encode
from structure_sim.ground_motion import make_ground_motion
from structure_sim.simulation import simulate

MODEL = load_model("lab-5story-si")
NAMES = [a.name for a in MODEL.actuators]
S_OWN = np.array([100.0, -50.0, 30.0, 0.0, 20.0])  # this run's story forces (N), within the tendon limits
S_FOREIGN = np.array([-300.0, 200.0, -100.0, 150.0, -250.0])  # the other run's: would show in the record
RATE, DURATION = 100.0, 0.3
N = 31


def _k(msg: JointState) -> int:
    return round((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec) * RATE)


class Controller(TopicObserver):
    """A test controller of run ``run_id``: answers each sample with ``force`` (``header.frame_id`` = the run id),
    except the first ``ignore`` messages it receives; ``answers_to_0``: how many copies of sample 0 it answered."""

    def __init__(self, domain: int, name: str, run_id: str, force: np.ndarray, ignore: int = 0,
                 gate: bool = False, skip: frozenset[int] = frozenset()) -> None:
        super().__init__(domain, name, qos=QoSProfile(depth=100))
        self.pub = self.publisher(COMMAND, JointState)
        self.run_id, self.force, self.ignore, self.skip = run_id, force, ignore, skip
        self.sent = 0
        self.answers_to_0 = 0
        self.subscribe(SENSORS, JointState, None if gate else self._answer)
        self.sensors = self.messages[SENSORS]

    def _answer(self, msg: JointState) -> None:
        if len(self.sensors) <= self.ignore or _k(msg) in self.skip:
            return
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.header.frame_id = self.run_id
        cmd.name, cmd.effort = list(NAMES), self.force.tolist()
        self.pub.publish(cmd)
        self.sent += 1
        self.answers_to_0 += _k(msg) == 0


def _spin(nodes: list[TopicObserver], seconds: float, until: Callable[[], bool] | None = None) -> bool:
    """Serve every node's callbacks for ``seconds`` or until ``until()``; whether it holds (True without one)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if until is not None and until():
            return True
        for n in nodes:
            n.executor.spin_once(timeout_sec=0.002)
    return until() if until is not None else True


@pytest.mark.timeout(120)
def test_lockstep_start_survives_discovery_order_and_ignores_another_run(tmp_path: Path, ros_domain: int) -> None:
    params = {"model": "lab-5story-si", "sample_rate": RATE, "ground_motion": "sine", "sine_amplitude": 0.5,
              "sine_frequency": 2.0, "duration": DURATION, "lockstep": True, "lockstep_timeout": 5.0,
              "wait_timeout": 60.0, "start_repeat_period": 0.05, "exit_on_end": True, "run_id": "run-a",
              "wait_for_subscribers": 1, "start_gate": "lockstep_gate",
              "summary_file": str(tmp_path / "summary.json"), "record_file": str(tmp_path / "record.npz")}
    with ProcessGroup(ros_env(tmp_path, ros_domain), tmp_path) as group:
        # the other run's controller first: its command publisher and sensors subscription are there before the
        # plant starts, and they do not start it (the start gate is missing)
        foreign = Controller(ros_domain, "other_run_controller", "run-b", S_FOREIGN)
        nodes: list[TopicObserver] = [foreign]
        try:
            proc = group.start("structure-sim", params)
            assert _spin(nodes, 40.0, lambda: foreign.matched()), proc.output()
            _spin(nodes, 1.5)
            assert not foreign.sensors and proc.alive(), proc.output()
            gate = Controller(ros_domain, "lockstep_gate", "run-a", S_OWN, gate=True)
            nodes.append(gate)
            # the gate's subscription starts the run: sample 0 goes out and again every 50 ms
            assert _spin(nodes, 40.0, lambda: len(gate.sensors) >= 1), proc.output()
            # the other run answers each copy; nothing steps: only copies of sample 0, identical
            assert _spin(nodes, 20.0, lambda: len(gate.sensors) >= 6 and foreign.sent >= 4), proc.output()
            _spin(nodes, 0.3)
            early = list(gate.sensors)
            assert [_k(m) for m in early] == [0] * len(early), [_k(m) for m in early]
            assert all(list(m.position) == list(early[0].position) for m in early)
            assert all(m.header.stamp == early[0].header.stamp for m in early)
            # this run's controller only now: it never saw the first copies, and drops its first two
            own = Controller(ros_domain, "own_run_controller", "run-a", S_OWN, ignore=2)
            nodes.append(own)
            ok = _spin(nodes, 60.0, lambda: not proc.alive())
            _spin(nodes, 0.3)
            rc = proc.stop()
        finally:
            for n in nodes:
                n.close()
    log = proc.output()
    assert ok and rc == 0, log
    ks = [_k(m) for m in gate.sensors]
    first = ks.index(1)
    assert ks[:first] == [0] * first and ks[first:] == list(range(1, N)), ks  # sample 0 repeated, then 1 .. 30
    summary = json.loads((tmp_path / "summary.json").read_text())
    hs = summary["start_handshake"]
    assert hs["answered"] and hs["repeats"] >= first - 1 and hs["repeats"] >= len(early) - 1, hs
    # own's answers to sample 0 after the first that was applied: counted, dropped (0 if the first went through)
    assert 0 <= hs["extra_answers"] <= own.answers_to_0 - 1, (hs, own.answers_to_0)
    assert summary["samples"] == N and summary["complete"] and summary["lockstep_timeouts"] == 0, summary
    c = summary["commands"]
    assert c["accepted"] == N and c["malformed"] == 0 and c["stale"] == 0, c
    assert own.sent - c["accepted"] - hs["extra_answers"] >= 0  # a late copy's answer may miss the plant's exit
    assert 1 <= c["foreign_run"] <= foreign.sent, (c, foreign.sent)
    rt = summary["realtime"]
    assert (rt["samples"], rt["commands_on_time"], rt["commands_late"], rt["commands_missing"]) == (N, N, 0, 0), rt
    assert rt["on_time_fraction"] == 1.0 and rt["max_command_age_samples"] == 0, rt
    # the record: this run's force on every sample, answering that sample; equal to an offline simulation
    rec = np.load(tmp_path / "record.npz")
    np.testing.assert_array_equal(rec["command_index"], np.arange(N))
    np.testing.assert_allclose(rec["force"], np.tile(S_OWN, (N, 1)), atol=1e-12)
    _, a_k = make_ground_motion("sine", dt=1 / RATE, duration=DURATION, sine_amplitude=0.5, sine_frequency=2.0)
    X, ACC = simulate(MODEL, a_k, 1 / RATE, floor_forces=np.tile(incidence_matrix(MODEL) @ S_OWN, (N, 1)))
    np.testing.assert_allclose(rec["q"], X[:, :5], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rec["accel_abs"], ACC, rtol=1e-9, atol=1e-9)
    assert "command of another run ignored" in log, log


@pytest.mark.timeout(90)
def test_lockstep_start_unanswered_steps_after_wait_timeout_counted_once(tmp_path: Path, ros_domain: int) -> None:
    """This run's controller never answers sample 0: the plant repeats it for ``wait_timeout`` (3 s), then
    steps without it, one lock-step timeout; by hand: zero force over sample 0, this run's force from sample 1.
    ``wait_timeout`` is also how long the plant waits for its start gate: 3 s, so the run starts on the gate (the
    controller has matched the plant) or, where discovery takes longer than that (a loaded CI machine: 0 of 1
    subscribers after 3 s), its repeats of sample 0 give discovery 3 s more (with 0.6 s an idle machine's discovery
    was not done and sample 1 was lost too: a second lock-step timeout)."""
    params = {"model": "lab-5story-si", "sample_rate": RATE, "ground_motion": "sine", "sine_amplitude": 0.5,
              "sine_frequency": 2.0, "duration": DURATION, "lockstep": True, "lockstep_timeout": 5.0,
              "wait_timeout": 3.0, "start_repeat_period": 0.05, "exit_on_end": True, "run_id": "run-a",
              "wait_for_subscribers": 1, "start_gate": "own_run_controller",
              "summary_file": str(tmp_path / "summary.json"), "record_file": str(tmp_path / "record.npz")}
    with ProcessGroup(ros_env(tmp_path, ros_domain), tmp_path) as group:
        own = Controller(ros_domain, "own_run_controller", "run-a", S_OWN, skip=frozenset({0}))
        try:
            proc = group.start("structure-sim", params)
            ok = _spin([own], 60.0, lambda: not proc.alive())
            rc = proc.stop()
        finally:
            own.close()
    log = proc.output()
    assert ok and rc == 0, log
    summary = json.loads((tmp_path / "summary.json").read_text())
    hs = summary["start_handshake"]
    # repeats every 50 ms for 3 s (59 or 60 by the clock; timer ticks under load may come late: at least a few)
    assert not hs["answered"] and 3 <= hs["repeats"] <= 60 and hs["extra_answers"] == 0, hs
    assert summary["lockstep_timeouts"] == 1 and summary["commands"]["accepted"] == N - 1, summary
    rt = summary["realtime"]
    assert (rt["samples"], rt["commands_on_time"], rt["commands_missing"]) == (N, N - 1, 1), rt
    rec = np.load(tmp_path / "record.npz")
    np.testing.assert_array_equal(rec["command_index"], np.r_[-1, np.arange(1, N)])
    np.testing.assert_allclose(rec["force"], np.vstack([np.zeros(5), np.tile(S_OWN, (N - 1, 1))]), atol=1e-12)
    assert "no command of this run answered sample 0 within wait_timeout 3 s" in log, log


@pytest.mark.timeout(120)
def test_bridge_lockstep_start_handshake_forwards_only_this_runs_answer_once(tmp_path: Path, ros_domain: int) -> None:
    cmap = ChannelMap.default(MODEL)
    daq = udp_socket()
    (listen_port,) = free_udp_ports(1)
    n_frames = 10
    got: list = []

    def frame(seq: int) -> bytes:
        y = np.full(len(MODEL.sensor_names), 1e-3 * (seq + 1))
        z = np.zeros(MODEL.n_floors)
        return encode(SENSOR_FRAME, seq, seq / RATE, cmap.sensors_to_raw(y, 0.0, z, z, z), link=0xABC)

    def answers(seq: int) -> list:
        return [f for f in got if f.type == ACTUATOR_FRAME and f.ref_seq == seq]

    params = {"model": "lab-5story-si", "sample_rate": RATE, "listen_port": listen_port,
              "daq_port": daq.getsockname()[1], "lockstep": True, "keepalive_period": 0.05, "stale_periods": 1000.0,
              "command_timeout": 0.5, "run_id": "run-a", "wait_for_subscribers": 1, "start_gate": "lockstep_gate",
              "start_repeat_period": 0.05, "summary_file": str(tmp_path / "bridge.json")}
    nodes: list[TopicObserver] = []
    try:
        with ProcessGroup(ros_env(tmp_path, ros_domain), tmp_path) as group:
            foreign = Controller(ros_domain, "other_run_controller", "run-b", S_FOREIGN)
            gate = Controller(ros_domain, "lockstep_gate", "run-a", S_OWN, gate=True)
            nodes += [foreign, gate]
            proc = group.start("testbed-bridge", params)
            # the start gate subscribed: keep-alives go out (what starts a DAQ)
            assert _spin(nodes, 40.0, lambda: got.extend(drain_frames(daq)) or bool(got)), proc.output()
            assert got[0].ref_seq == NO_REF
            dest = ("127.0.0.1", listen_port)
            daq.sendto(frame(0), dest)
            assert _spin(nodes, 20.0, lambda: len(gate.sensors) >= 6 and foreign.sent >= 4), proc.output()
            got.extend(drain_frames(daq))
            assert {_k(m) for m in gate.sensors} == {0} and not answers(0), [(f.ref_seq) for f in got]
            own = Controller(ros_domain, "own_run_controller", "run-a", S_OWN, ignore=2)
            nodes.append(own)
            for seq in range(n_frames):  # a lock-step DAQ: the next frame once this one is answered
                assert _spin(nodes, 30.0, lambda s=seq: got.extend(drain_frames(daq)) or bool(answers(s))), (
                    seq, proc.output())
                if seq + 1 < n_frames:
                    daq.sendto(frame(seq + 1), dest)
            _spin(nodes, 0.5)
            got.extend(drain_frames(daq))
            rc = proc.stop()
    finally:
        daq.close()
        for n in nodes:
            n.close()
    log = proc.output()
    assert rc == 0, log
    for seq in range(n_frames):  # each frame answered once, with this run's force
        (a,) = answers(seq)
        np.testing.assert_allclose(cmap.actuators_from_raw(a.values), S_OWN)
    assert all(f.ref_seq in (NO_REF, *range(n_frames)) for f in got if f.type == ACTUATOR_FRAME)
    assert all(not np.any(cmap.actuators_from_raw(f.values)) for f in got if f.ref_seq == NO_REF)
    ks = [_k(m) for m in gate.sensors]
    first = ks.index(1)
    assert ks[:first] == [0] * first and ks[first:] == list(range(1, n_frames)), ks
    b = json.loads((tmp_path / "bridge.json").read_text())
    hs = b["start_handshake"]
    assert hs["answered"] and hs["lockstep"] and hs["repeats"] >= first - 1, hs
    assert 0 <= hs["extra_answers"] <= own.answers_to_0 - 1, (hs, own.answers_to_0)
    c = b["commands"]
    assert c["accepted"] == n_frames and c["stale"] == 0 and c["malformed"] == 0, c
    assert 1 <= c["foreign_run"] <= foreign.sent, (c, foreign.sent)
    assert b["sensor_frames"]["accepted"] == n_frames and b["published"] == n_frames, b
    assert "lock-step start handshake over: this run's answer forwarded" in log, log
