"""The DAQ link trusts no address (docs/daq_protocol.md, "Link id and authentication"): ``fake-daq`` on an
authenticated link (``--key-file``), the test playing the bridge on loopback UDP (no ROS), lock-step.  The bridge
(link id 11) answers samples 0..29 with story forces ``S``; meanwhile a forged datagram (another key's tag) and an
unauthenticated one (no tag) carrying a force come from the bridge's own port; at sample 30 the bridge's socket
closes and another local process binds its port -- it even has the key and continues the sequence numbers -- and
commands 1500 N per story (link id 12).  Only the bridge's commands may move the building: by hand, ``S`` over
0..32 (the command of 29 is held for the 3-sample command timeout), zero from 33 on; the sensor frames carry the
key's tag."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.model import load_model
from ros_harness import NodeProcess, free_udp_ports, ros_env, udp_socket
from structure_sim.daq_channels import ChannelMap
from structure_sim.daq_codec import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, DecodeError, decode, encode

MODEL = load_model("lab-5story-si")
S = np.array([100.0, -50.0, 30.0, 0.0, 20.0])
KEY = b"0123456789abcdef0123456789abcdef"


@pytest.mark.timeout(60)
def test_fake_daq_refuses_forged_unauthenticated_and_a_port_takeover(tmp_path: Path, ros_domain: int) -> None:
    rate, duration, n, takeover = 100.0, 0.6, 61, 30
    cmap = ChannelMap.default(MODEL)
    (tmp_path / "daq.key").write_bytes(KEY + b"\n")
    bridge = udp_socket(blocking=True)
    bridge_port = bridge.getsockname()[1]
    (daq_port,) = free_udp_ports(1)
    args = ["--model", "lab-5story-si", "--sample-rate", str(rate), "--ground-motion", "none", "--duration",
            str(duration), "--lockstep", "--lockstep-timeout", "0.02", "--exit-on-end", "--port", str(daq_port),
            "--bridge-port", str(bridge_port), "--command-timeout", "0.03", "--key-file", str(tmp_path / "daq.key"),
            "--summary-file", str(tmp_path / "s.json"), "--record-file", str(tmp_path / "r.npz")]
    proc = NodeProcess("fake-daq", ros_env(tmp_path, ros_domain), tmp_path, args=args)
    dest = ("127.0.0.1", daq_port)
    tx = [0]  # the taker-over continues the bridge's numbers (it heard none of them, but could guess): in order

    def send(sock: socket.socket, link: int, ref: int, forces: np.ndarray, key: bytes | None = KEY) -> None:
        sock.sendto(encode(ACTUATOR_FRAME, tx[0], 0.0, cmap.actuators_to_raw(forces), ref, link=link, key=key), dest)
        tx[0] += 1

    sock = bridge
    try:
        first = None
        end = time.monotonic() + 15.0
        bridge.settimeout(0.2)
        while first is None and time.monotonic() < end:  # keep-alives until the DAQ listens and starts its record
            send(bridge, 11, NO_REF, np.zeros(5))
            try:
                first = bridge.recv(65535)
            except TimeoutError:
                continue
        assert first is not None, "the fake DAQ never started"
        with pytest.raises(DecodeError, match="length"):
            decode(first)  # without the key: the tag is not a frame's
        bridge.settimeout(10.0)
        seen = 0
        while seen < n:
            frame = decode(first if seen == 0 else sock.recv(65535), KEY)
            assert frame.type == SENSOR_FRAME
            k = frame.seq
            seen += 1
            if k == 10:
                send(bridge, 11, k, 7 * S, key=b"another key, 32 bytes long......")  # forged tag
                send(bridge, 11, k, 7 * S, key=None)  # no tag
            if k == takeover:  # the bridge dies; a local process takes its port over, with the key
                bridge.close()
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind(("127.0.0.1", bridge_port))
                sock.settimeout(10.0)
            if k < takeover:
                send(bridge, 11, k, S)
            else:
                send(sock, 12, k, np.full(5, 1500.0))
        rc = proc.wait(20.0)
    finally:
        proc.stop()
        bridge.close()
        sock.close()
    assert rc == 0, proc.output()
    force = np.zeros((n, 5))
    force[:takeover + 3] = S
    rec = np.load(tmp_path / "r.npz")
    np.testing.assert_allclose(rec["force"], force, atol=1e-9)
    s = json.loads((tmp_path / "s.json").read_text())
    a = s["actuator_frames"]
    assert a["corrupt_by_reason"] == {"forged": 1, "unauthenticated": 1}, a
    assert a["foreign_link"] == n - takeover and a["restarts"] == 0, a
    assert s["link"]["bridge"] == 11 and s["link"]["authenticated"] and s["link"]["id"] == frame.link
    assert s["commands"]["accepted"] == takeover and s["watchdog"]["episodes"] == 1
