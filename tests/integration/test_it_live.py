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
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped
from headless_browser import Browser
from hybrid_common.lifecycle import ACTIVATE, CONFIGURE, LifecycleClient
from hybrid_common.model import load_model
from hybrid_testbed.live_feed import LIVE_TOPICS, PAGE_TOPICS, UNDECIMATED
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from ros_harness import ProcessGroup, TopicObserver, claim_domain, free_tcp_port, wait_for_stderr
from ros_harness import ros_env as harness_env
from sensor_msgs.msg import JointState

from hybrid_common import contract

RATE = 50.0
PERIOD_NS = 20_000_000  # 1 / RATE
DT = 0.005
RUN_S = 3.0
SHADOW_S = 2.5
FED = (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION, contract.COMMAND,
       contract.FLOOR_FORCES)


def _stamp_ns(cdr: bytes) -> int:
    sec, nsec = struct.unpack_from("<iI", cdr, 4)
    return sec * 1_000_000_000 + nsec


class FoxgloveClient:
    """A real ``foxglove.sdk.v1`` client on its own thread: connects (retrying until the server is up, for at most
    ``connect_s``), subscribes to every advertised channel and keeps ``(topic, payload)`` of every message and its
    arrival time (``times``, monotonic s); ``read=False``: subscribes, then never reads again.  The server closing
    the connection ends the reading (``closed``)."""

    def __init__(self, port: int, read: bool = True, connect_s: float = 10.0) -> None:
        self.port, self.read, self.connect_s = port, read, connect_s
        self.messages: list[tuple[str, bytes]] = []
        self.times: list[float] = []
        self.channels: dict[int, dict[str, Any]] = {}
        self.subscribed = threading.Event()
        self.closed = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self.thread.start()

    async def _connect(self) -> Any:  # noqa: ANN401 - a websockets connection
        import websockets

        end = time.monotonic() + self.connect_s
        while True:
            try:
                return await websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"],
                                                max_size=None, max_queue=None if self.read else 1)
            except OSError:
                if time.monotonic() > end or self.stop.is_set():
                    raise
                await asyncio.sleep(0.1)

    async def _run(self) -> None:
        import websockets

        try:
            async with await self._connect() as ws:
                await self._session(ws)
        except websockets.ConnectionClosed:
            pass
        finally:
            self.closed.set()

    async def _session(self, ws: Any) -> None:  # noqa: ANN401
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
            except TimeoutError:
                continue
            if isinstance(data, bytes) and data[0] == 1:
                (sub,) = struct.unpack_from("<I", data, 1)
                self.messages.append((subs[sub], data[13:]))
                self.times.append(time.monotonic())

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory, lab_active_design: Path) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("live")
    model = load_model("lab-5story-si")
    ws_port, page_port = free_tcp_port(), free_tcp_port()
    out: dict[str, Any] = {"tmp": tmp, "page": []}
    with claim_domain() as domain, ProcessGroup(harness_env(tmp, domain), tmp / "logs") as group, \
            TopicObserver(domain, "live_observer") as obs:
        # a managed start (autostart false): configured -> shadow for SHADOW_S, then activated -> armed for RUN_S
        ctrl = group.start("active-controller", {"design_file": str(lab_active_design), "sample_rate": 1 / DT,
                                                 "stale_timeout": 0.3, "autostart": False})
        live = group.start("hybrid-live", args=["--live", f"127.0.0.1:{ws_port}", "--live-page", str(page_port),
                                                "--model", "lab-5story-si", "--rate", str(RATE)])
        lc = LifecycleClient(obs.node, "/active_controller", obs.spin_for)
        lc.wait(30.0)
        lc.change(CONFIGURE)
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
            stamp0 = time.time_ns()
            n_shadow, n = int(SHADOW_S / DT), int(RUN_S / DT)
            t0_stamp = stamp0 + round(n_shadow * DT * 1e9)  # the armed run's first sample
            t_wall = time.monotonic()
            for k in range(n_shadow + n):
                if k == n_shadow:  # the page in shadow (status at 1 Hz: SHADOW_S holds two), then arm
                    out["page_shadow"] = _page_state(browser)
                    lc.change(ACTIVATE)
                    t_wall = time.monotonic() - k * DT
                t = k * DT
                q = [0.002 * (i + 1) * math.sin(2 * math.pi * 1.5 * t) for i in range(model.n_floors)]
                v = [0.002 * (i + 1) * 2 * math.pi * 1.5 * math.cos(2 * math.pi * 1.5 * t)
                     for i in range(model.n_floors)]
                stamp = contract.stamp_parts(stamp0 / 1e9 + t)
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
                if k in (n_shadow + n // 3, n_shadow + 2 * n // 3):  # the page during the armed run
                    out["page"].append(browser.evaluate(
                        "({t: document.getElementById('t').textContent, "
                        "drift: document.getElementById('drift-table-1').textContent, "
                        "mode: document.getElementById('mode').textContent})"))
                while time.monotonic() < t_wall + (k + 1) * DT:
                    obs.spin_once(0.0005)
            out["publish_wall_s"] = time.monotonic() - t_wall - n_shadow * DT
            status_modes = [_status(b) for b in record["/controller/status"]]
            out["run_mode"] = status_modes[-1]["mode"]
            out["page_run_lights"] = browser.evaluate(
                "Object.fromEntries([...document.querySelectorAll('.light')].map(e => [e.id, e.dataset.on]))")
            # the fault: the sensors stop; the controller goes to safe hold within stale_timeout + its status period
            out["safe_hold_shown"] = browser.wait_for(
                "document.getElementById('light-safe_hold').dataset.on === '1'", 6.0)
            # the observer's queue drained (it spins only between samples: a loaded machine leaves a backlog): until
            # no message of the run arrives in 0.5 s (safe hold keeps publishing, stamped after the run)
            t_end = t0_stamp + round(RUN_S * 1e9)

            def in_run() -> int:
                return sum(1 for v in record.values() for b in v if _stamp_ns(b) < t_end)

            for _ in range(40):
                n_before = in_run()
                obs.spin_for(0.5)
                if in_run() == n_before:
                    break
            # the plant's real-time figures (structure/realtime_status, published here as a plant would): a status
            # whose interval was all on time lights "on time", one with a late sample turns it off; the page shows
            # the fraction so far
            pub_rt = obs.node.create_publisher(DiagnosticArray, f"/{contract.REALTIME_STATUS}", contract.qos())
            assert obs.spin_until(lambda: pub_rt.get_subscription_count() >= 1, 20.0), live.output()
            out["page_realtime"] = []
            for samples, on_time, interval_on_time in ((400, 400, 20), (420, 419, 19)):
                light = "1" if interval_on_time == 20 else "0"
                shown_js = (f"document.getElementById('light-on_time').dataset.on === '{light}' && "
                            f"document.getElementById('on-time').textContent === '{100 * on_time / samples:.3f} %'")
                # sent at 10 Hz until shown, as a plant sends it: the publisher sees the feed's reader matched
                # before the feed's side has matched the publisher, so a single first message can be lost
                shown, t_give_up = False, time.monotonic() + 5.0
                while not shown and time.monotonic() < t_give_up:
                    pub_rt.publish(_realtime_status(time.time_ns(), samples, on_time, interval_on_time))
                    shown = browser.wait_for(shown_js, 0.1)
                out["page_realtime"].append((shown, browser.evaluate(
                    "[document.getElementById('light-on_time').dataset.on, "
                    "document.getElementById('on-time').textContent, "
                    "document.getElementById('realtime-table').textContent]")))
            out["page_after"] = browser.evaluate(
                "({mode: document.getElementById('mode').textContent, "
                "armed: document.getElementById('light-armed').dataset.on, "
                "safe_hold: document.getElementById('light-safe_hold').dataset.on})")
            out["fault_mode"] = _status(record["/controller/status"][-1])["mode"]
            out["page_subscribed"] = browser.evaluate("Object.values(window.hybridLive.subs).map(c => c.topic)")
            out["screenshot"] = browser.screenshot(tmp / "hybrid_live_page.png")
            print(f"\nscreenshot: {out['screenshot']}")
            out["live_alive"] = live.alive() and ctrl.alive()
        finally:
            for c in clients:
                c.close()
            browser.close()
        out["record"] = record
        out["client"] = clients[0].messages
        out["channels"] = clients[0].channels
        out["t0"] = t0_stamp
    return out


def _page_state(browser: Browser) -> dict[str, str]:
    return browser.evaluate(
        "({mode: document.getElementById('mode').textContent, "
        "lights: Object.fromEntries([...document.querySelectorAll('.light')].map(e => [e.id, e.dataset.on]))})")


def _realtime_status(stamp_ns: int, samples: int, on_time: int, interval_on_time: int) -> DiagnosticArray:
    """A plant's ``structure/realtime_status`` (contract.REALTIME_STATUS_KEYS) after ``samples`` samples, ``on_time``
    of them on time, the others late; an interval of 20 samples, ``interval_on_time`` of them on time."""
    st = DiagnosticStatus(name="/structure_sim", level=DiagnosticStatus.OK if interval_on_time == 20 else
                          DiagnosticStatus.WARN)
    values = {"samples": samples, "commands_on_time": on_time, "commands_late": samples - on_time,
              "commands_missing": 0, "on_time_fraction": repr(on_time / samples), "max_command_age_samples": 1,
              "safe_hold_episodes": 0, "command_age_samples": 0 if interval_on_time == 20 else 1,
              "interval_samples": 20, "interval_on_time": interval_on_time, "tick_overruns": 0,
              "samples_late": 0}
    st.values = [KeyValue(key=k, value=str(values[k])) for k in contract.REALTIME_STATUS_KEYS]
    msg = DiagnosticArray(status=[st])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def _level(cdr: bytes) -> int:
    """The level of a ``diagnostic_msgs/DiagnosticArray``'s first status (0 OK, 1 WARN...)."""
    level = deserialize_message(cdr, DiagnosticArray).status[0].level
    return level[0] if isinstance(level, bytes) else int(level)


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
        windows = {_stamp_ns(b) // PERIOD_NS for b in recorded}
        received = [b for b in got.get(topic, []) if t0 <= _stamp_ns(b) < t1]
        if t in (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION):  # published by the test
            assert abs(len(windows) - RUN_S * RATE) <= 1, (topic, len(windows))  # t0 is not on a window edge
        else:  # the controller answers every sample
            assert len(windows) >= 0.95 * RUN_S * RATE, (topic, len(windows), len(live_run["record"][topic]))
        # values equal to the record: the message of that stamp, decoded (the wire may pad what serialize_message
        # does not, so bytes are not compared)
        cls = contract.message_class(contract.TOPIC_TYPES[t])
        by_stamp = {_stamp_ns(b): deserialize_message(b, cls) for b in recorded}
        for b in received:
            assert deserialize_message(b, cls) == by_stamp.get(_stamp_ns(b)), f"{topic}: differs from the record"
        rec_windows = [_stamp_ns(b) // PERIOD_NS for b in received]
        assert len(rec_windows) == len(set(rec_windows)), f"{topic}: two messages in one 1/{RATE:g} s window"
        assert len(received) >= 0.95 * len(windows), (topic, len(received), len(windows))


def test_page_shows_changing_values_and_the_controller_modes(live_run: dict[str, Any]) -> None:
    # the page subscribes to what it draws; the sensors (the floors' fallback) only until the true response came
    assert sorted(live_run["page_subscribed"]) == sorted(f"/{t}" for t in PAGE_TOPICS if t != contract.SENSORS)
    first, second = live_run["page"]
    assert first["t"] != "-" and first["t"] != second["t"], live_run["page"]
    assert first["drift"] != second["drift"], live_run["page"]
    shadow = live_run["page_shadow"]  # configured, not activated: the law runs, no force
    assert shadow["mode"] == "shadow", shadow
    assert shadow["lights"]["light-shadow"] == "1" and shadow["lights"]["light-armed"] == "0", shadow
    assert shadow["lights"]["light-safe_hold"] == "0", shadow
    assert live_run["run_mode"] == "armed" and second["mode"] == "armed", (live_run["run_mode"], second)
    lights = live_run["page_run_lights"]
    assert lights["light-armed"] == "1" and lights["light-shadow"] == "0", lights
    assert lights["light-safe_hold"] == "0", lights
    assert live_run["fault_mode"] == "safe_hold"
    assert live_run["safe_hold_shown"], live_run["page_after"]
    assert live_run["page_after"] == {"mode": "safe_hold", "armed": "0", "safe_hold": "1"}
    # the plant's real-time figures: on time lit by an all-on-time interval, off after a late one; the fraction shown
    (ok_shown, ok_page), (late_shown, late_page) = live_run["page_realtime"]
    assert ok_shown and ok_page[:2] == ["1", "100.000 %"], ok_page
    assert late_shown and late_page[:2] == ["0", "99.762 %"], late_page  # 419 / 420
    assert "late / missing1 / 0" in late_page[2] and "419 of 420 samples" in late_page[2], late_page
    shot = live_run["screenshot"]
    assert shot.is_file() and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 5000


def test_a_client_that_never_reads_does_not_slow_the_host(live_run: dict[str, Any]) -> None:
    # the publishing loop kept its pace and the feed stayed up while one client read nothing
    assert live_run["publish_wall_s"] < RUN_S * 1.5, live_run["publish_wall_s"]
    assert live_run["live_alive"]


def _decimated(messages: list[tuple[str, bytes]], topic: str) -> list[bytes]:
    """The test's own decimation of ``topic``'s messages (in order) to RATE: the first of each 1/RATE window of
    its header stamp."""
    out, last = [], None
    for t, data in messages:
        if t != topic:
            continue
        w = _stamp_ns(data) // PERIOD_NS
        if w != last:
            out.append(data)
            last = w
    return out


@pytest.mark.timeout(300)
def test_launcher_live_feed_then_replay_with_play_pause_and_speed(tmp_path: Path, ros_env: dict[str, str],
                                                                   lab_active_design: Path) -> None:
    """``hybrid-testbed --live HOST:PORT --live-page PORT --record``: both addresses at start and in the --json
    summary; a client connected during the run gets >= 95 % of the recording's decimated messages, equal.  Then
    ``hybrid-live --replay`` of that recording, steered from its page in headless Chromium: nothing while paused,
    speed 2 plays two recorded seconds per second, pause stops it, play at speed 1 plays the rest at the recorded
    pace, and the client gets every decimated message of the recording, byte for byte."""
    from hybrid_testbed.mcap_reader import read_messages

    ws_port, page_port = free_tcp_port(), free_tcp_port()
    mcap = tmp_path / "run.mcap"
    exe = str(Path(sys.executable).with_name("hybrid-testbed"))
    proc = subprocess.Popen([exe, "lab-5story-si", "--design", str(lab_active_design), "--sample-rate", "200",
                             "--duration", "4", "--no-lockstep", "--live", f"127.0.0.1:{ws_port}", "--live-page",
                             str(page_port), "--record", str(mcap), "--json", "--out", str(tmp_path / "run")],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    client = None
    try:
        text, m = wait_for_stderr(proc, r"live feed (\S+) \((\S+)\), page (\S+) ", 60.0)
        assert m, text
        assert m.groups() == (f"ws://127.0.0.1:{ws_port}", "foxglove.sdk.v1", f"http://127.0.0.1:{page_port}/"), text
        client = FoxgloveClient(ws_port, connect_s=30.0)
        assert client.subscribed.wait(30), text
        out, err = proc.communicate(timeout=200)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        if client is not None:
            client.close()
    assert proc.returncode == 0, err
    summary = json.loads(out)
    assert summary["live"] == {"host": "127.0.0.1", "port": ws_port, "page_port": page_port,
                               "feed": f"ws://127.0.0.1:{ws_port}", "page": f"http://127.0.0.1:{page_port}/",
                               "subprotocol": "foxglove.sdk.v1"}, summary["live"]
    assert summary["run"]["complete"], summary["run"]["failures"]
    # hybrid-live's structure/sensors subscription does not open the plant's start gate: the run starts only once
    # the launcher armed it (--arm auto: the first command armed), as without --live
    assert summary["arm"] == "auto" and summary["armed_at_sample"] == 0, (summary["arm"], summary["armed_at_sample"])
    # the plant's real-time figures during the run (structure/realtime_status, 10 Hz of sample time: every 20th
    # sample at 200 Hz, the sample k with k % 20 == 8), the last one those of the whole record: the summary's
    rt = summary["run"]["realtime"]
    statuses = [_status(b) for tt, b in client.messages if tt == f"/{contract.REALTIME_STATUS}"]
    assert statuses, [tt for tt, _ in client.messages][-5:]
    n = rt["samples"]
    periodic = [s for s in statuses if int(s["samples"]) % 20 == 9]
    assert len(periodic) >= 0.95 * len(range(8, n, 20)), (len(periodic), n)
    samples = [int(s["samples"]) for s in statuses]
    assert samples == sorted(samples) and samples[-1] == n, samples
    last = statuses[-1]
    for key in ("samples", "commands_on_time", "commands_late", "commands_missing", "max_command_age_samples",
                "safe_hold_episodes"):
        assert last[key] == ("" if rt[key] is None else str(rt[key])), (key, last[key], rt[key])
    assert float(last["on_time_fraction"]) == rt["on_time_fraction"], (last, rt)
    for s in periodic:  # so far = the count of the samples taken up to there; the fraction is theirs
        assert int(s["commands_on_time"]) + int(s["commands_late"]) + int(s["commands_missing"]) == int(s["samples"])
        assert float(s["on_time_fraction"]) == int(s["commands_on_time"]) / int(s["samples"])

    recorded = [(m.topic, m.data) for m in read_messages(mcap, decode=False).messages]
    # the recording holds the status topics (every contract topic is recorded): the plant's real-time figures at
    # 10 Hz of sample time, the last one the --json summary's, and the controller's status with its modes
    rec_rt = [_status(b) for tt, b in recorded if tt == f"/{contract.REALTIME_STATUS}"]
    assert [int(s["samples"]) for s in rec_rt] == [k + 1 for k in range(8, n, 20)] + [n], \
        [s["samples"] for s in rec_rt]
    for key in ("samples", "commands_on_time", "commands_late", "commands_missing", "max_command_age_samples",
                "safe_hold_episodes"):
        assert rec_rt[-1][key] == ("" if rt[key] is None else str(rt[key])), (key, rec_rt[-1], rt)
    assert float(rec_rt[-1]["on_time_fraction"]) == rt["on_time_fraction"], (rec_rt[-1], rt)
    rec_status = [_status(b) for tt, b in recorded if tt == f"/{contract.CONTROLLER_STATUS}"]
    ctrl_summary = json.loads((tmp_path / "run" / "logs" / "active_controller.summary.json").read_text())
    assert len(rec_status) == ctrl_summary["status_published"], (len(rec_status), ctrl_summary["status_published"])
    assert {s["run_id"] for s in rec_status} == {ctrl_summary["run_id"]} != {""}, rec_status
    # armed before the first sample (--arm auto): armed while the samples come (from the controller's first input to
    # the plant's last status, sent when the record ended; the launcher disarms after that), but for a safe hold
    t_ended = max(m.log_time_ns for m in read_messages(mcap, [f"/{contract.REALTIME_STATUS}"], decode=False).messages)
    during = [(m.log_time_ns, _status(m.data)) for m in read_messages(mcap, [f"/{contract.CONTROLLER_STATUS}"],
                                                                      decode=False).messages]
    modes = {s["mode"] for t, s in during if t < t_ended and int(s["samples"]) > 0}
    # a safe hold during the run (a stale or inconsistent sensor stream on a loaded machine) is in the controller's
    # own counts too; without one, armed throughout
    held = ctrl_summary["stale_episodes"] + sum(ctrl_summary["faults"].values())
    assert "armed" in modes and modes <= ({"armed", "safe_hold"} if held else {"armed"}), \
        ([(t, s["samples"], s["mode"]) for t, s in during], held)
    for t in (contract.SENSORS, contract.RESPONSE, contract.COMMAND):  # hybrid-record's file is the record
        topic = f"/{t}"
        expected = _decimated(recorded, topic)
        cls = contract.message_class(contract.TOPIC_TYPES[t])
        by_stamp = {_stamp_ns(b): deserialize_message(b, cls) for b in expected}
        got = [b for tt, b in client.messages if tt == topic]
        assert len(expected) >= 0.9 * 4 * RATE, (topic, len(expected))
        assert len([b for b in got if _stamp_ns(b) in by_stamp]) >= 0.95 * len(expected), \
            (topic, len(got), len(expected))
        for b in got:
            if _stamp_ns(b) in by_stamp:
                assert deserialize_message(b, cls) == by_stamp[_stamp_ns(b)], f"{topic}: differs from the record"

    # the replay of that recording, steered from its page; the status topics and the untimed ones go out undecimated
    feed_topics = {f"/{t}" for t in LIVE_TOPICS}
    log_time = {m.data: m.log_time_ns for m in read_messages(mcap, decode=False).messages if m.topic in feed_topics}
    expected_replay = {topic: (_decimated(recorded, topic) if contract.TOPIC_TYPES[topic[1:]] != "std_msgs/msg/String"
                               and topic[1:] not in UNDECIMATED else [b for tt, b in recorded if tt == topic])
                       for topic in feed_topics}
    assert all(expected_replay[f"/{t}"] for t in UNDECIMATED), {t: len(expected_replay[f"/{t}"]) for t in UNDECIMATED}
    rec_t0 = min(log_time.values())  # the pace's origin: the first message; the last one that goes out:
    rec_t1 = max(log_time[b] for msgs in expected_replay.values() for b in msgs)
    ws2, page2 = free_tcp_port(), free_tcp_port()
    with ProcessGroup(ros_env, tmp_path / "logs") as group:
        rp = group.start("hybrid-live", args=["--replay", str(mcap), "--paused", "--live", f"127.0.0.1:{ws2}",
                                              "--live-page", str(page2), "--model", "lab-5story-si"])
        end = time.monotonic() + 30
        while "hybrid-live: replay" not in rp.output() and rp.alive() and time.monotonic() < end:
            time.sleep(0.1)
        assert f"feed ws://127.0.0.1:{ws2} (foxglove.sdk.v1), page http://127.0.0.1:{page2}/" in rp.output(), \
            rp.output()
        client = FoxgloveClient(ws2)
        browser = Browser(tmp_path)
        try:
            assert client.subscribed.wait(10)
            browser.open(f"http://127.0.0.1:{page2}/")
            assert browser.wait_for("!document.getElementById('replay').hidden", 20)
            time.sleep(1.0)
            assert client.messages == [], "messages while paused"
            browser.evaluate("document.getElementById('speed').value = '2'; document.getElementById('play').click()")
            t_play = time.monotonic()
            time.sleep(1.0)
            browser.evaluate("document.getElementById('pause').click()")
            t_pause = time.monotonic()
            assert browser.wait_for("document.getElementById('replay-state').textContent.startsWith('paused x2')", 5), \
                browser.evaluate("document.getElementById('replay-state').textContent")
            time.sleep(0.3)  # in flight
            n_paused = len(client.messages)
            advanced = (max(log_time[b] for _, b in client.messages) - rec_t0) / 1e9
            time.sleep(1.0)
            assert len(client.messages) == n_paused, "messages after pause"
            # speed 2 for (t_pause - t_play) s: two recorded seconds per second (the clicks' latency aside)
            assert 1.4 <= advanced / (t_pause - t_play) <= 2.3, (advanced, t_pause - t_play)
            browser.evaluate("document.getElementById('speed').value = '1'; document.getElementById('play').click()")
            t_resume = time.monotonic()
            assert browser.wait_for("document.getElementById('replay-state').textContent.startsWith('playing x1')", 5)
            rec_span = (rec_t1 - rec_t0) / 1e9
            end = time.monotonic() + rec_span + 20
            seen: list[dict[str, Any]] = []  # what the page shows while the rest plays: mode, lights, real time

            def look() -> None:
                seen.append(browser.evaluate(
                    "({mode: document.getElementById('mode').textContent, "
                    "on: document.getElementById('light-on_time').dataset.on, "
                    "onTime: document.getElementById('on-time').textContent, "
                    "table: document.getElementById('realtime-table').textContent})"))

            while time.monotonic() < end and max(log_time[b] for _, b in client.messages) < rec_t1:
                look()
                time.sleep(0.1)
            t_end = client.times[-1]
            n = -1
            while n != len(client.messages):  # the rest in flight (the server's channels are not one queue)
                n = len(client.messages)
                for _ in range(5):  # the page gets the last messages too (its own connection): 0.5 s of looks
                    look()
                    time.sleep(0.1)
            # speed 1: the rest of the recording at its own pace
            rest = rec_span - advanced
            assert 0.7 <= (t_end - t_resume) / rest <= 1.4, (t_end - t_resume, rest)
            page_count = browser.evaluate("window.hybridLive.count")
            # the recorded run's real-time figures, as the page shows them once the last status was replayed
            final_on_time = browser.evaluate("document.getElementById('on-time').textContent")
            final_table = browser.evaluate("document.getElementById('realtime-table').textContent")
        finally:
            client.close()
            browser.close()
        assert rp.stop() == 0, rp.output()
    assert page_count > 0
    # the page shows the recorded on-time fraction (the --json summary's) and counts, the modes of the recorded
    # controller status, and the on-time light of the recorded plant status
    assert final_on_time == f"{100 * rt['on_time_fraction']:.3f} %", (final_on_time, rt)
    assert f"({rt['commands_on_time']} of {rt['samples']} samples)" in final_table, final_table
    t_resumed = rec_t0 + round(advanced * 1e9)
    statuses = [(log_time[b], _status(b)) for b in expected_replay[f"/{contract.CONTROLLER_STATUS}"]]
    shown = {v["mode"] for v in seen} - {"-"}
    assert shown and shown <= {s["mode"] for _, s in statuses}, (shown, statuses)
    assert {s["mode"] for t, s in statuses if t > t_resumed} <= shown, (shown, statuses)
    rt_after = [_level(b) for b in expected_replay[f"/{contract.REALTIME_STATUS}"] if log_time[b] > t_resumed]
    if rt_after and all(level == 0 for level in rt_after):  # every interval on time: the light was on
        assert any(v["on"] == "1" for v in seen), seen
    for topic, expected in expected_replay.items():  # every decimated message of the recording, in order, as is
        got = [b for tt, b in client.messages if tt == topic]
        assert got == expected, (topic, len(got), len(expected))
