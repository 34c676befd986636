"""``fake-daq`` never holds a force when the bridge goes silent and keeps its own full-rate record with the
real-time accounting.  The test plays the bridge on loopback UDP (no ROS): in lock-step it answers
sensor frames 0..79 and 90.. with story forces ``S``, stays silent for 80..89, and meanwhile sends a stale frame
(old ``ref_seq``), a "no command" frame carrying a force, and a frame from a foreign socket -- none may move the
building.  Expected forces are worked out by hand; the record is checked against an offline simulation."""

from __future__ import annotations

import json
import signal
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.actuation import incidence_matrix
from hybrid_common.errors import ExitCode
from hybrid_common.model import load_model
from ros_harness import NodeProcess, free_udp_ports, ros_env, udp_socket
from structure_sim.daq_channels import ChannelMap
from structure_sim.daq_codec import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, decode, encode
from structure_sim.fake_daq import FakeDaq
from structure_sim.fake_daq import main as fake_daq_main
from structure_sim.ground_motion import make_ground_motion
from structure_sim.simulation import simulate

MODEL = load_model("lab-5story-si")
S = np.array([100.0, -50.0, 30.0, 0.0, 20.0])


@pytest.mark.timeout(60)
def test_fake_daq_watchdog_stale_foreign_record_and_accounting(tmp_path: Path, ros_domain: int) -> None:
    rate, duration, n = 100.0, 1.0, 101
    silent = set(range(80, 90))
    cmap = ChannelMap.default(MODEL)
    bridge, foreign = udp_socket(blocking=True), udp_socket(blocking=True)
    bridge.settimeout(10.0)
    (daq_port,) = free_udp_ports(1)
    args = ["--model", "lab-5story-si", "--sample-rate", str(rate), "--ground-motion", "sine",
            "--sine-amplitude", "0.5", "--sine-frequency", "2.0", "--duration", str(duration), "--lockstep",
            "--lockstep-timeout", "0.05", "--exit-on-end", "--port", str(daq_port), "--bridge-port",
            str(bridge.getsockname()[1]), "--command-timeout", "0.03", "--summary-file", str(tmp_path / "s.json"),
            "--record-file", str(tmp_path / "r.npz")]
    proc = NodeProcess("fake-daq", ros_env(tmp_path, ros_domain), tmp_path, args=args)
    dest = ("127.0.0.1", daq_port)
    tx = 0

    def send(ref: int, forces: np.ndarray, sock: socket.socket = bridge) -> None:
        nonlocal tx
        sock.sendto(encode(ACTUATOR_FRAME, tx, 0.0, cmap.actuators_to_raw(forces), ref), dest)
        tx += 1

    try:
        first = None
        end = time.monotonic() + 15.0
        bridge.settimeout(0.2)
        while first is None and time.monotonic() < end:  # keep-alives until the DAQ listens and starts its record
            send(NO_REF, np.zeros(5))
            try:
                first = bridge.recv(65535)
            except TimeoutError:
                continue
        assert first is not None, "the fake DAQ never started"
        bridge.settimeout(10.0)
        seen = 0
        while seen < n:
            frame = decode(first if seen == 0 else bridge.recv(65535))
            assert frame.type == SENSOR_FRAME
            k = frame.seq
            seen += 1
            if k == 82:  # during the silence: none of these may apply a force
                send(3, 5 * S)  # stale: answers sample 3, 79 > 64 samples old
                send(NO_REF, 7 * S)  # "no command" carrying a force
                foreign.sendto(encode(ACTUATOR_FRAME, tx, 0.0, cmap.actuators_to_raw(9 * S), k), dest)
            if k not in silent:
                send(k, S)
        rc = proc.wait(20.0)
    finally:
        proc.stop()
        bridge.close()
        foreign.close()
    assert rc == 0, proc.output()
    # by hand: the command of 79 (received during 79) is held over 80, 81, 82 (<= 3 samples since), zero over
    # 83..89; the stale, "no command" and foreign frames change nothing
    force = np.tile(S, (n, 1))
    force[83:90] = 0.0
    cidx = np.arange(n)
    cidx[80:83] = 79
    cidx[83:90] = -1
    rec = np.load(tmp_path / "r.npz")
    np.testing.assert_allclose(rec["force"], force, atol=1e-9)
    np.testing.assert_array_equal(rec["command_index"], cidx)
    _, a_k = make_ground_motion("sine", dt=1 / rate, duration=duration, sine_amplitude=0.5, sine_frequency=2.0)
    X, ACC = simulate(MODEL, a_k, 1 / rate, floor_forces=force @ incidence_matrix(MODEL).T)
    np.testing.assert_allclose(rec["q"], X[:, :5], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rec["qdot"], X[:, 5:], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rec["accel_abs"], ACC, rtol=1e-9, atol=1e-9)
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["samples"] == n and s["complete"] and s["lockstep_timeouts"] == len(silent)
    assert s["watchdog"]["episodes"] == 1 and s["watchdog"]["samples_zero_force"] == 7
    assert s["commands"]["no_command"] >= 2  # the keep-alive(s) that reached it and the NO_REF frame with a force
    assert s["commands"]["stale"] == 1
    assert s["commands"]["accepted"] == n - 10 and s["actuator_frames"]["foreign"] == 1
    rt = s["realtime"]
    assert (rt["commands_on_time"], rt["commands_late"], rt["commands_missing"]) == (n - 10, 0, 10)
    assert rt["max_command_age_samples"] == 3 and rt["safe_hold_episodes"] == 1


def _daq_args(tmp: Path, bridge: socket.socket, *extra: str) -> list[str]:
    """A short real-time run (no bridge needed: it starts at once), sensor frames to ``bridge``."""
    return ["--model", "lab-5story-si", "--sample-rate", "100", "--ground-motion", "none", "--no-wait-for-bridge",
            "--port", "0", "--bridge-port", str(bridge.getsockname()[1]), "--summary-file", str(tmp / "s.json"),
            *extra]


def _wait_output(proc: NodeProcess, text: str, timeout: float = 20.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and text not in proc.output():
        time.sleep(0.01)
    return text in proc.output()


def _signal_until_exit(proc: NodeProcess, sigs: tuple[int, ...], timeout: float = 10.0) -> int | None:
    """Send ``sigs`` in turn, one every millisecond, until the process ends (its exit code) or ``timeout`` s."""
    end, i = time.monotonic() + timeout, 0
    while proc.alive() and time.monotonic() < end:
        proc.send(sigs[i % len(sigs)])
        i += 1
        time.sleep(0.001)
    return proc.wait(1.0)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("complete", [True, False])
def test_fake_daq_exits_0_on_signals_through_its_shutdown(tmp_path: Path, ros_domain: int, complete: bool) -> None:
    """Complete (``--exit-on-end``, signals from its summary line on) or stopped mid-run (signals until it ends):
    exit code 0 and the summary file, whatever the signals hit during the shutdown."""
    bridge = udp_socket(blocking=True)
    extra = ("--duration", "0.2", "--exit-on-end") if complete else ("--duration", "60")
    proc = NodeProcess("fake-daq", ros_env(tmp_path, ros_domain), tmp_path, args=_daq_args(tmp_path, bridge, *extra))
    try:
        assert _wait_output(proc, "fake_daq summary: " if complete else "fake_daq: model"), proc.output()
        if not complete:
            time.sleep(0.3)  # into the record
        rc = _signal_until_exit(proc, (signal.SIGINT,) if complete else (signal.SIGINT, signal.SIGTERM))
    finally:
        proc.stop()
        bridge.close()
    assert rc == 0, proc.output()
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["complete"] == complete and (s["samples"] == 21 if complete else 0 < s["samples"] < 6001), s
    assert "fake_daq summary: " in proc.output()


def test_fake_daq_signal_while_starting_exits_130(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGINT while the DAQ is being built (in this process): no KeyboardInterrupt, ``ExitCode.SIGINT``, nothing
    run (no summary file)."""
    built = []

    class InterruptedDaq(FakeDaq):
        def __init__(self, args) -> None:  # noqa: ANN001
            signal.raise_signal(signal.SIGINT)
            super().__init__(args)
            built.append(self)

    monkeypatch.setattr("structure_sim.fake_daq.FakeDaq", InterruptedDaq)
    bridge = udp_socket(blocking=True)
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        rc = fake_daq_main(_daq_args(tmp_path, bridge, "--duration", "0.2", "--exit-on-end"))
    except KeyboardInterrupt:
        pytest.fail("fake_daq.main let a SIGINT during its start-up through as KeyboardInterrupt")
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        bridge.close()
    assert rc == ExitCode.SIGINT and len(built) == 1 and not (tmp_path / "s.json").exists()
