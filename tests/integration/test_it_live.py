"""``hybrid-live`` at topic level, one run shared by the tests (module fixture): the real controller
(``active-controller``) answers sensor samples the test publishes at 200 Hz for 3 s (a sine motion, with the true
response and the ground acceleration), ``hybrid-live`` feeds them; a real WebSocket client speaking
``foxglove.sdk.v1`` subscribes to every channel, a second client subscribes and never reads, and the built-in page
runs in headless Chromium.  Then the sensors stop (the fault): the controller goes to safe hold.

The record is what the test's own raw subscriptions received (the CDR bytes); the expected feed is its decimation
to 50 Hz by header stamp (the first message of each 20 ms window), computed here."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from geometry_msgs.msg import AccelStamped
from headless_browser import Browser
from hybrid_common.model import load_model
from ros_harness import ProcessGroup, TopicObserver, claim_domain
from ros_harness import ros_env as harness_env
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from hybrid_common import contract

RATE = 50.0
DT = 0.005
RUN_S = 3.0
FED = (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION, contract.COMMAND,
       contract.FLOOR_FORCES)


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stamp_ns(cdr: bytes) -> int:
    sec, nsec = struct.unpack_from("<iI", cdr, 4)
    return sec * 1_000_000_000 + nsec


class FoxgloveClient:
    """A real ``foxglove.sdk.v1`` client on its own thread: subscribes to every advertised channel and keeps
    ``(topic, payload)`` of every message; ``read=False``: subscribes, then never reads again."""

    def __init__(self, port: int, read: bool = True) -> None:
        self.port, self.read = port, read
        self.messages: list[tuple[str, bytes]] = []
        self.channels: dict[int, dict[str, Any]] = {}
        self.subscribed = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self.thread.start()

    async def _run(self) -> None:
        import websockets

        async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"],
                                      max_size=None, max_queue=None if self.read else 1) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"
            subs: dict[int, str] = {}
            while not self.subscribed.is_set():
                msg = json.loads(await ws.recv())
                if msg["op"] == "advertise":
                    for i, ch in enumerate(msg["channels"], start=1):
                        self.channels[ch["id"]] = ch
                        subs[i] = ch["topic"]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": i, "channelId": ch["id"]} for i, ch in enumerate(msg["channels"], start=1)]}))
                    self.subscribed.set()
            if not self.read:
                ws.transport.pause_reading()  # the stalled client: the server's writes back up
                while not self.stop.is_set():
                    await asyncio.sleep(0.05)
                return
            while not self.stop.is_set():
                try:
                    data = await asyncio.wait_for(ws.recv(), 0.1)
                except asyncio.TimeoutError:
                    continue
                if isinstance(data, bytes) and data[0] == 1:
                    (sub,) = struct.unpack_from("<I", data, 1)
                    self.messages.append((subs[sub], data[13:]))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory, lab_active_design: Path) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("live")
    model = load_model("lab-5story-si")
    ws_port, page_port = _free_tcp_port(), _free_tcp_port()
    out: dict[str, Any] = {"tmp": tmp, "page": []}
    with claim_domain() as domain, ProcessGroup(harness_env(tmp, domain), tmp / "logs") as group, \
            TopicObserver(domain, "live_observer") as obs:
        ctrl = group.start("active-controller", {"design_file": str(lab_active_design), "sample_rate": 1 / DT,
                                                 "stale_timeout": 0.3})
        live = group.start("hybrid-live", args=["--live", f"127.0.0.1:{ws_port}", "--live-page", str(page_port),
                                                "--model", "lab-5story-si", "--rate", str(RATE)])
        # the record: what the test published (serialized as the middleware sends it) and, for the controller's
        # topics, what a raw subscription with a deep history received
        record: dict[str, list[bytes]] = {f"/{t}": [] for t in (*FED, contract.CONTROLLER_STATUS)}
        for topic in (contract.COMMAND, contract.FLOOR_FORCES, contract.CONTROLLER_STATUS):
            obs.node.create_subscription(contract.message_class(contract.TOPIC_TYPES[topic]), f"/{topic}",
                                         lambda data, t=f"/{topic}": record[t].append(bytes(data)),
                                         QoSProfile(depth=5000), raw=True)
        pubs = {t: obs.node.create_publisher(cls, f"/{t}", contract.qos()) for t, cls in
                ((contract.SENSORS, JointState), (contract.RESPONSE, JointState),
                 (contract.GROUND_ACCELERATION, AccelStamped))}
        assert obs.spin_until(lambda: pubs[contract.SENSORS].get_subscription_count() >= 2
                              and all(p.get_subscription_count() >= 1 for p in pubs.values())
                              and record["/controller/status"], 60.0), group.output()
        browser = Browser(tmp)
        clients: list[FoxgloveClient] = []
        try:
            browser.open(f"http://127.0.0.1:{page_port}/")
            assert browser.wait_for("document.getElementById('link').textContent === 'connected'", 20), \
                live.output()
            clients = [FoxgloveClient(ws_port), FoxgloveClient(ws_port, read=False)]
            assert all(c.subscribed.wait(10) for c in clients)
            obs.spin_for(0.5)  # the server's subscriptions are in place
            t0_stamp = time.time_ns()
            t_wall = time.monotonic()
            n = int(RUN_S / DT)
            for k in range(n):
                t = k * DT
                q = [0.002 * (i + 1) * math.sin(2 * math.pi * 1.5 * t) for i in range(model.n_floors)]
                v = [0.002 * (i + 1) * 2 * math.pi * 1.5 * math.cos(2 * math.pi * 1.5 * t)
                     for i in range(model.n_floors)]
                stamp = contract.stamp_parts(t0_stamp / 1e9 + t)
                s = JointState()
                s.header.stamp.sec, s.header.stamp.nanosec = stamp
                s.header.frame_id = "ground"
                s.name = list(model.sensor_names)
                values = dict(zip([f"floor_{i + 1}.position" for i in range(model.n_floors)], q))
                values.update(zip([f"floor_{i + 1}.velocity" for i in range(model.n_floors)], v))
                s.position = [float(values.get(nm, 0.0)) for nm in s.name]
                pubs[contract.SENSORS].publish(s)
                record[f"/{contract.SENSORS}"].append(serialize_message(s))
                r = JointState()
                r.header = s.header
                r.name = [f"floor_{i + 1}" for i in range(model.n_floors)]
                r.position, r.velocity, r.effort = q, v, [0.0] * model.n_floors
                pubs[contract.RESPONSE].publish(r)
                record[f"/{contract.RESPONSE}"].append(serialize_message(r))
                a = AccelStamped()
                a.header = s.header
                a.accel.linear.x = 0.5 * math.sin(2 * math.pi * 1.5 * t)
                pubs[contract.GROUND_ACCELERATION].publish(a)
                record[f"/{contract.GROUND_ACCELERATION}"].append(serialize_message(a))
                if k in (n // 3, 2 * n // 3):  # the page during the run
                    out["page"].append(browser.evaluate(
                        "({t: document.getElementById('t').textContent, "
                        "drift: document.getElementById('drift-table-1').textContent, "
                        "mode: document.getElementById('mode').textContent})"))
                while time.monotonic() < t_wall + (k + 1) * DT:
                    obs.spin_once(0.0005)
            out["publish_wall_s"] = time.monotonic() - t_wall
            status_modes = [_status(b) for b in record["/controller/status"]]
            out["run_mode"] = status_modes[-1]["mode"]
            out["page_run_lights"] = browser.evaluate(
                "Object.fromEntries([...document.querySelectorAll('.light')].map(e => [e.id, e.dataset.on]))")
            # the fault: the sensors stop; the controller goes to safe hold within stale_timeout + its status period
            out["safe_hold_shown"] = browser.wait_for(
                "document.getElementById('light-safe_hold').dataset.on === '1'", 6.0)
            obs.spin_for(0.3)
            out["page_after"] = browser.evaluate(
                "({mode: document.getElementById('mode').textContent, "
                "armed: document.getElementById('light-armed').dataset.on, "
                "safe_hold: document.getElementById('light-safe_hold').dataset.on})")
            out["fault_mode"] = _status(record["/controller/status"][-1])["mode"]
            out["screenshot"] = browser.screenshot(tmp / "hybrid_live_page.png")
            print(f"\nscreenshot: {out['screenshot']}")
            out["live_alive"] = live.alive and ctrl.alive
        finally:
            for c in clients:
                c.close()
            browser.close()
        out["record"] = record
        out["client"] = clients[0].messages
        out["channels"] = clients[0].channels
        out["t0"] = t0_stamp
    return out


def _status(cdr: bytes) -> dict[str, str]:
    from diagnostic_msgs.msg import DiagnosticArray

    msg = deserialize_message(cdr, DiagnosticArray)
    return {kv.key: kv.value for kv in msg.status[0].values}


def test_channels_carry_ros2_schemas_and_cdr(live_run: dict[str, Any]) -> None:
    from hybrid_testbed.message_definitions import message_definition

    by_topic = {c["topic"]: c for c in live_run["channels"].values()}
    for t in (*FED, contract.CONTROLLER_STATUS):
        ch = by_topic[f"/{t}"]
        assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg"
        assert ch["schemaName"] == contract.TOPIC_TYPES[t]
        assert ch["schema"] == message_definition(contract.TOPIC_TYPES[t])


def test_client_gets_95_percent_of_the_decimated_record_with_equal_values(live_run: dict[str, Any]) -> None:
    got: dict[str, list[bytes]] = {}
    for topic, payload in live_run["client"]:
        got.setdefault(topic, []).append(payload)
    for t in FED:
        topic = f"/{t}"
        t0, t1 = live_run["t0"], live_run["t0"] + round(RUN_S * 1e9)  # the samples of the run
        recorded = [b for b in live_run["record"][topic] if t0 <= _stamp_ns(b) < t1]
        windows = {int(_stamp_ns(b) * RATE) // 1_000_000_000 for b in recorded}
        received = [b for b in got.get(topic, []) if t0 <= _stamp_ns(b) < t1]
        if t in (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION):  # published by the test
            assert abs(len(windows) - RUN_S * RATE) <= 1, (topic, len(windows))  # t0 is not on a window edge
        else:  # the controller answers every sample
            assert len(windows) >= 0.95 * RUN_S * RATE, (topic, len(windows))
        # values equal to the record: the message of that stamp, decoded (the wire may pad what serialize_message
        # does not, so bytes are not compared)
        cls = contract.message_class(contract.TOPIC_TYPES[t])
        by_stamp = {_stamp_ns(b): deserialize_message(b, cls) for b in recorded}
        for b in received:
            assert deserialize_message(b, cls) == by_stamp.get(_stamp_ns(b)), f"{topic}: differs from the record"
        rec_windows = [int(_stamp_ns(b) * RATE) // 1_000_000_000 for b in received]
        assert len(rec_windows) == len(set(rec_windows)), f"{topic}: two messages in one 1/{RATE:g} s window"
        assert len(received) >= 0.95 * len(windows), (topic, len(received), len(windows))


def test_page_shows_changing_values_and_the_controller_modes(live_run: dict[str, Any]) -> None:
    first, second = live_run["page"]
    assert first["t"] != "-" and first["t"] != second["t"], live_run["page"]
    assert first["drift"] != second["drift"], live_run["page"]
    assert live_run["run_mode"] in ("armed", "shadow") and second["mode"] == live_run["run_mode"]
    lights = live_run["page_run_lights"]
    assert lights[f"light-{'armed' if live_run['run_mode'] == 'armed' else 'shadow'}"] == "1", lights
    assert lights["light-safe_hold"] == "0", lights
    assert live_run["fault_mode"] == "safe_hold"
    assert live_run["safe_hold_shown"], live_run["page_after"]
    assert live_run["page_after"] == {"mode": "safe_hold", "armed": "0", "safe_hold": "1"}
    shot = live_run["screenshot"]
    assert shot.is_file() and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 5000


def test_a_client_that_never_reads_does_not_slow_the_host(live_run: dict[str, Any]) -> None:
    # the publishing loop kept its pace and the feed stayed up while one client read nothing
    assert live_run["publish_wall_s"] < RUN_S * 1.5, live_run["publish_wall_s"]
    assert live_run["live_alive"]
