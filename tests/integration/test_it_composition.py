"""The composed control host (``hybrid-control-host``): the plant interface and the controller in one process.

* ``hybrid-control-host --plant bridge`` with the test acting as the DAQ on loopback UDP: every sensor frame is
  answered by an actuator frame naming it (``ref_seq``), carrying the story forces of the design's controller
  worked out here (``scipy.signal.cont2discrete`` ZOH at the sample rate, stepped by hand; the lab tendons' story
  forces as sums of the floor forces above); the graph has no ``actuators/command`` subscription on the bridge and
  no ``structure/sensors`` subscription on the controller; the monitoring topics come decimated at their phases
  (``contract.MONITOR_PHASE``); SIGINT ends it with exit 0 and both summary files.
* ``hybrid-testbed --no-lockstep`` runs composed by default, for both plants: a complete record, and with the sim
  every command answers its own sample in time.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from free_running import FreeRunningRuns
from hybrid_common.contract import COMMAND, FLOOR_FORCES, MONITOR_PHASE, SENSORS
from hybrid_common.design_io import load_design
from independent import tendon_story_forces, zoh_controller_outputs
from ros_harness import ProcessGroup, TopicObserver, drain_frames, free_udp_ports, udp_socket
from sensor_msgs.msg import JointState
from structure_sim.daq_channels import ChannelMap
from structure_sim.daq_codec import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, encode

RATE = 100.0
N_FRAMES = 100
MONITOR_EVERY = 4  # monitor_rate 25 Hz at 100 Hz
SEQ0 = 7000


def _motion(n: int, amp: float = 2e-3) -> np.ndarray:
    """Small floor motion (m, m/s) at 1.3 Hz with a slow drift (no two samples alike): 5 displacements, velocities
    of floors 1, 3, 5."""
    t = np.arange(n) / RATE
    w = 2 * np.pi * 1.3
    return np.array([amp * np.sin(w * t + 0.3 * i) + 1e-5 * t for i in range(5)]
                    + [amp * w * np.cos(w * t + 0.2 * i) for i in range(3)]).T


def _reference_u(design_file: Path, Y: np.ndarray) -> np.ndarray:
    """Floor forces (N) of the design's controller for samples Y: ZOH at 1/RATE, stepped by hand from zero."""
    return zoh_controller_outputs(load_design(design_file).controller, Y, 1.0 / RATE)


def _matching_index(rows: np.ndarray, v: np.ndarray) -> tuple[int, float]:
    """Index of the row of ``rows`` closest to ``v`` and the relative distance."""
    err = np.abs(rows - v).max(axis=1)
    i = int(np.argmin(err))
    return i, float(err[i] / max(np.abs(rows).max(), 1e-300))


def _nodes_by_name(obs: TopicObserver) -> set[str]:
    return {name for name, ns in obs.node.get_node_names_and_namespaces() if ns == "/"}


def _topics(kind: str, obs: TopicObserver, node: str) -> set[str]:
    fn = (obs.node.get_subscriber_names_and_types_by_node if kind == "sub"
          else obs.node.get_publisher_names_and_types_by_node)
    try:
        return {name for name, _ in fn(node, "/")}
    except Exception:  # noqa: BLE001 - the node not discovered yet
        return set()


@pytest.mark.timeout(90)
def test_control_host_bridge_answers_every_frame_with_the_designed_force(tmp_path: Path, ros_env: dict[str, str],
                                                                        ros_domain: int,
                                                                        lab_active_design: Path) -> None:
    design = load_design(lab_active_design)
    model = design.model
    cmap = ChannelMap.default(model)
    daq = udp_socket()
    daq_port = daq.getsockname()[1]
    (listen_port,) = free_udp_ports(1)
    bridge_summary, ctrl_summary = tmp_path / "bridge.json", tmp_path / "controller.json"
    params = {
        "/testbed_bridge": {"ros__parameters": {
            "design_file": str(lab_active_design), "sample_rate": RATE, "listen_host": "127.0.0.1",
            "listen_port": listen_port, "daq_host": "127.0.0.1", "daq_port": daq_port, "wait_for_subscribers": 0,
            "keepalive_period": 0.05, "summary_file": str(bridge_summary), "monitor_rate": RATE / MONITOR_EVERY,
            # a paused test (loaded machine) must not count as a stale DAQ or a silent controller
            "stale_periods": 200.0, "command_timeout": 1.0}},
        "/active_controller": {"ros__parameters": {
            "design_file": str(lab_active_design), "sample_rate": RATE, "summary_file": str(ctrl_summary),
            "monitor_rate": RATE / MONITOR_EVERY, "stale_timeout": 2.0}},
    }
    params_file = tmp_path / "host.params.yaml"
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    Y = _motion(N_FRAMES)
    z = np.zeros(model.n_floors)
    received: list = []

    def drain() -> None:
        received.extend(drain_frames(daq))

    answers: dict[int, object] = {}
    try:
        with ProcessGroup(ros_env, tmp_path / "logs") as group:
            host = group.start("hybrid-control-host", args=["--plant", "bridge", "--ros-args", "--params-file",
                                                            str(params_file)])
            with TopicObserver(ros_domain, "composition_observer",
                               {SENSORS: JointState, COMMAND: JointState, FLOOR_FORCES: JointState}) as obs:
                # both nodes in the graph with their publishers, and the bridge sending keep-alives (it spins)
                ok = obs.spin_until(lambda: not host.alive() or (
                    {"testbed_bridge", "active_controller"} <= _nodes_by_name(obs)
                    and "/structure/sensors" in _topics("pub", obs, "testbed_bridge")
                    and "/actuators/command" in _topics("pub", obs, "active_controller")), 30.0)
                assert ok and host.alive(), host.output()
                assert obs.wait_matched(20.0, subscribed=[SENSORS, COMMAND, FLOOR_FORCES]), host.output()
                assert obs.spin_until(lambda: drain() or bool(received), 20.0), host.output()
                assert all(fr.ref_seq == NO_REF for fr in received)
                # the hot path is in-process: no subscription on either of its topics
                assert "/actuators/command" not in _topics("sub", obs, "testbed_bridge")
                assert "/structure/sensors" not in _topics("sub", obs, "active_controller")
                dest = ("127.0.0.1", listen_port)
                t_next = time.monotonic()
                for i in range(N_FRAMES):
                    seq = SEQ0 + i
                    raw = cmap.sensors_to_raw(Y[i], 0.0, z, z, z)
                    daq.sendto(encode(SENSOR_FRAME, seq, i / RATE, raw), dest)
                    deadline = time.monotonic() + 2.0  # the answer comes within the frame's handling
                    while seq not in answers and time.monotonic() < deadline:
                        drain()
                        for fr in received:
                            if fr.type == ACTUATOR_FRAME and fr.ref_seq != NO_REF:
                                answers.setdefault(fr.ref_seq, fr)
                        if seq not in answers:
                            obs.spin_once(0.0005)
                    t_next = max(t_next + 1.0 / RATE, time.monotonic())
                    while time.monotonic() < t_next:
                        obs.spin_once(0.001)
                obs.spin_for(0.5)
                drain()
                # still nothing subscribed on the hot path's topics after the run
                assert "/actuators/command" not in _topics("sub", obs, "testbed_bridge")
                assert "/structure/sensors" not in _topics("sub", obs, "active_controller")
                monitored = {t: list(obs.messages[t]) for t in (SENSORS, COMMAND, FLOOR_FORCES)}
                rc = host.stop(signal.SIGINT, timeout=15.0)
    finally:
        daq.close()
    log = host.output()
    assert rc == 0, log
    # every sensor frame answered by its own actuator frame (possibly the first few not yet: keep-alives only)
    cmds = [fr for fr in received if fr.type == ACTUATOR_FRAME and fr.ref_seq != NO_REF]
    answered = [fr.ref_seq - SEQ0 for fr in cmds]
    assert answered, log
    first = answered[0]
    assert first <= 5 and answered == list(range(first, N_FRAMES)), (answered, log)
    u_ref = _reference_u(lab_active_design, Y[first:])
    s_ref = tendon_story_forces(u_ref)
    assert np.abs(s_ref).max() > 1.0, "the samples should ask for a noticeable force"
    assert np.abs(s_ref).max() < 500.0, "the samples should not saturate the tendons"
    got = np.array([cmap.actuators_from_raw(fr.values) for fr in cmds])
    np.testing.assert_allclose(got, s_ref, rtol=1e-9, atol=1e-9 * np.abs(s_ref).max())
    np.testing.assert_allclose([fr.timestamp for fr in cmds], np.arange(first, N_FRAMES) / RATE, atol=1e-12)
    # monitoring: decimated, each topic at its own phase of the sample count (bridge: frames, controller: answers)
    n_ans = len(cmds)
    for topic, rows in ((SENSORS, Y), (COMMAND, s_ref), (FLOOR_FORCES, u_ref)):
        msgs = monitored[topic]
        values = [np.array(m.position if topic == SENSORS else m.effort) for m in msgs]
        expected = len(range(MONITOR_PHASE[topic] % MONITOR_EVERY, len(rows), MONITOR_EVERY))
        assert 0.8 * expected <= len(values) <= expected, (topic, len(values), expected)
        for v in values:
            i, err = _matching_index(rows, v)
            assert err < 1e-9 and i % MONITOR_EVERY == MONITOR_PHASE[topic] % MONITOR_EVERY, (topic, i, err)
    # both summaries, the controller's samples = the frames it answered
    b = json.loads(bridge_summary.read_text())
    c = json.loads(ctrl_summary.read_text())
    assert c["samples"] == n_ans and c["commands"] >= n_ans and c["valid"] == n_ans, c
    assert sum(c["faults"].values()) == 0 and c["saturated_samples"] == 0 and c["state_resets"] == 0, c
    assert b["sensor_frames"]["accepted"] == N_FRAMES and b["sensor_frames"]["lost"] == 0, b
    assert b["actuator_frames"] == n_ans and b["commands"]["malformed"] == 0, b
    assert b["watchdog"]["episodes"] == 0, b


@pytest.mark.timeout(120)
def test_launcher_free_running_is_composed(free_running_run: tuple[subprocess.CompletedProcess, Path],
                                          plant: str) -> None:
    """On the free-running run shared with test_it_launcher (conftest ``free_running_run``: 200 Hz, 2 s)."""
    r, out = free_running_run
    assert r.returncode == 0, r.stderr
    run = json.loads(r.stdout)["run"]
    n = 401  # 200 Hz x 2 s + 1
    assert (FreeRunningRuns.RATE, FreeRunningRuns.DURATION) == (200.0, 2.0)
    assert run["composition"] is True, run
    # nothing missing (behind the bridge the control PC's record also counts rows without a response value)
    assert run["complete"] and run["recorded_samples"] == n and run["missing"]["samples"] == 0, run
    assert set(run["missing"]) >= {"samples", "non_finite"} and not any(run["missing"].values()), run["missing"]
    rt = run["realtime"]
    assert rt["samples"] == n and rt["commands_on_time"] + rt["commands_late"] + rt["commands_missing"] == n, rt
    if plant == "sim":  # in-process, in the sample's own timer callback: every command answers its sample in time
        assert rt["commands_on_time"] == rt["samples"], rt
    logs = out / "logs"
    assert (logs / "control_host.params.yaml").is_file(), sorted(p.name for p in logs.iterdir())


@pytest.mark.timeout(90)
def test_control_host_bridge_pause_goes_safe_and_restarts_from_zero_state(tmp_path: Path, ros_env: dict[str, str],
                                                                           ros_domain: int,
                                                                           lab_active_design: Path) -> None:
    """The DAQ pauses for 0.6 s: only zero-force keep-alives reach it meanwhile, the controller goes to safe hold
    (its zero command is not handed to the bridge, so nothing is counted there as a stale command), and after the
    pause the answers are the controller's from zero state again (docs/topic_contract.md, Timing)."""
    design = load_design(lab_active_design)
    model = design.model
    cmap = ChannelMap.default(model)
    daq = udp_socket()
    (listen_port,) = free_udp_ports(1)
    bridge_summary, ctrl_summary = tmp_path / "bridge.json", tmp_path / "controller.json"
    params = {
        "/testbed_bridge": {"ros__parameters": {
            "design_file": str(lab_active_design), "sample_rate": RATE, "listen_host": "127.0.0.1",
            "listen_port": listen_port, "daq_host": "127.0.0.1", "daq_port": daq.getsockname()[1],
            "wait_for_subscribers": 0, "keepalive_period": 0.05, "summary_file": str(bridge_summary),
            "stale_periods": 10.0, "command_timeout": 1.0}},
        "/active_controller": {"ros__parameters": {
            "design_file": str(lab_active_design), "sample_rate": RATE, "summary_file": str(ctrl_summary),
            "stale_timeout": 0.1}},
    }
    params_file = tmp_path / "host.params.yaml"
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    n_half = 30
    Y = _motion(2 * n_half)
    z = np.zeros(model.n_floors)
    frames: list = []
    phases: list[str] = []  # "run" / "pause" for each frame received

    def drain(phase: str) -> None:
        got = drain_frames(daq)
        frames.extend(got)
        phases.extend([phase] * len(got))

    def send(i: int, phase: str) -> None:
        seq = SEQ0 + i
        daq.sendto(encode(SENSOR_FRAME, seq, i / RATE, cmap.sensors_to_raw(Y[i], 0.0, z, z, z)),
                   ("127.0.0.1", listen_port))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            drain(phase)
            if any(f.ref_seq == seq for f in frames):
                break
            time.sleep(0.0005)
        time.sleep(1.0 / RATE)

    try:
        with ProcessGroup(ros_env, tmp_path / "logs") as group:
            host = group.start("hybrid-control-host", args=["--plant", "bridge", "--ros-args", "--params-file",
                                                            str(params_file)])
            deadline = time.monotonic() + 30.0
            while host.alive() and not frames and time.monotonic() < deadline:  # keep-alives: the host spins
                drain("start")
                time.sleep(0.01)
            assert frames and host.alive(), host.output()
            for i in range(n_half):
                send(i, "run")
            end = time.monotonic() + 0.6  # the pause: 60 sample periods, 6 controller stale timeouts
            while time.monotonic() < end:
                drain("pause")
                time.sleep(0.005)
            for i in range(n_half, 2 * n_half):
                send(i, "run")
            time.sleep(0.2)
            drain("run")
            rc = host.stop(signal.SIGINT, timeout=15.0)
    finally:
        daq.close()
    log = host.output()
    assert rc == 0, log
    paused = [f for f, ph in zip(frames, phases) if ph == "pause"]
    assert paused and all(f.ref_seq == NO_REF and not any(f.values) for f in paused), paused  # zero force only
    answers = {f.ref_seq - SEQ0: cmap.actuators_from_raw(f.values) for f in frames
               if f.type == ACTUATOR_FRAME and f.ref_seq != NO_REF}
    first = min(answers)
    assert first <= 5 and sorted(answers) == list(range(first, 2 * n_half)), (sorted(answers), log)
    # before the pause: the controller from zero state at its first sample; after it: from zero state again
    for lo, hi in ((first, n_half), (n_half, 2 * n_half)):
        s_ref = tendon_story_forces(_reference_u(lab_active_design, Y[lo:hi]))
        got = np.array([answers[i] for i in range(lo, hi)])
        np.testing.assert_allclose(got, s_ref, rtol=1e-9, atol=1e-9 * np.abs(s_ref).max())
    c = json.loads(ctrl_summary.read_text())
    b = json.loads(bridge_summary.read_text())
    assert c["stale_episodes"] >= 1 and sum(c["faults"].values()) == 0, c
    assert b["commands"]["stale"] == 0 and b["commands"]["malformed"] == 0, b  # no safe-hold command handed over
    assert b["actuator_frames"] == len(answers), b
