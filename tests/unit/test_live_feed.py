"""The ROS-free parts of ``hybrid-live`` (docs/live.md): addresses, the launcher's ``--live`` / ``--live-page``
options and config keys, the decimation to the display rate, the page's building config and its HTTP server, the
replay's play / pause / speed control."""

from __future__ import annotations

import json
import re
import urllib.request
from pathlib import Path

import pytest
from hybrid_common.model import load_model
from hybrid_testbed.children import live_argv
from hybrid_testbed.cli import build_parser
from hybrid_testbed.live_feed import (
    PAGE_FILES,
    UNDECIMATED,
    Decimator,
    LiveError,
    LiveFeed,
    PageServer,
    channel_table,
    live_addresses,
    page_config,
    page_file,
    parse_address,
)
from hybrid_testbed.live_replay import Replay, check_speed
from hybrid_testbed.mcap_reader import RecordedMessage
from hybrid_testbed.testbed_config import ConfigError, apply_overrides, load_config

from hybrid_common import contract


def _cfg(*argv: str):  # noqa: ANN202
    args = build_parser().parse_args(["lab-5story-si", *argv])
    return apply_overrides(load_config(args.config), args)


def test_addresses_default_host_and_the_page_on_the_next_port():
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad, msg in (("localhost", "integer"), ("1:2:x", "integer"), ("70000", "0..65535"), ("-1", "0..65535")):
        with pytest.raises(LiveError, match=msg) as exc:
            parse_address(bad, "--live")
        assert "--live" in str(exc.value)
    a = live_addresses("8765")
    assert a == {"host": "127.0.0.1", "port": 8765, "page_port": 8766, "feed": "ws://127.0.0.1:8765",
                 "page": "http://127.0.0.1:8766/", "subprotocol": "foxglove.sdk.v1"}
    assert live_addresses("10.0.0.2:9000", 8080)["page"] == "http://10.0.0.2:8080/"
    assert live_addresses("[::1]:9000")["feed"] == "ws://[::1]:9000"
    for live, page in (("9000", 9000), ("65535", 0), ("0", 0)):
        with pytest.raises(LiveError, match="two different ports 1..65535"):
            live_addresses(live, page)


def test_launcher_live_options_and_config_keys(tmp_path: Path):
    assert _cfg().live == "" and _cfg().live_page == 0
    cfg = _cfg("--live", "127.0.0.1:9100", "--live-page", "9200")
    assert (cfg.live, cfg.live_page) == ("127.0.0.1:9100", 9200)
    exe, argv, addr = live_argv(cfg)
    assert Path(exe).name == "hybrid-live" and addr["page"] == "http://127.0.0.1:9200/"
    assert argv[:6] == ["--live", "127.0.0.1:9100", "--live-page", "9200", "--model", cfg.model]
    assert argv[6] == "--ros-args"
    with pytest.raises(ConfigError, match="live"):
        _cfg("--live", "nowhere")
    with pytest.raises(ConfigError, match="two different ports"):
        _cfg("--live", "9100", "--live-page", "9100")
    with pytest.raises(ConfigError, match="--live-page"):
        _cfg("--live", "9100", "--live-page", "0")
    path = tmp_path / "live.yaml"
    path.write_text("model: lab-5story-si\nlive: '8765'\nlive_page: 9000\n")
    cfg = load_config(str(path))
    assert (cfg.live, cfg.live_page) == ("8765", 9000)
    path.write_text("model: lab-5story-si\nlive_page: 9000\n")
    with pytest.raises(ConfigError, match="live_page: needs live"):
        load_config(str(path))


def test_decimation_keeps_the_first_message_of_each_window_by_stamp():
    d = Decimator(50.0)
    t0 = 1_700_000_000_000_000_000  # on a 20 ms edge
    stamps = [t0 + k * 1_000_000 for k in range(1000)]  # 1 kHz for 1 s
    kept = [s for s in stamps if d.admit("/a", s)]
    assert kept == stamps[::20]  # one per 20 ms: samples 0, 20, 40, ...
    assert d.admit("/b", t0)  # per channel
    assert d.admit("/a", t0)  # a stamp that goes back (a new run) starts over
    assert not d.admit("/a", t0 + 5_000_000)
    assert d.admit("/a", None) and d.admit("/a", None)  # no header: every message
    every = Decimator(0.0)
    assert all(every.admit("/a", t0) for _ in range(5))
    with pytest.raises(LiveError, match="--rate"):
        Decimator(-1.0)


def test_status_topics_go_out_as_they_come_the_others_decimated():
    """Two messages 5 ms apart (one 20 ms window at 50 Hz): a monitoring topic's second is dropped, every message of
    the status topics goes out (the plant's last real-time status of a run follows its previous one closely)."""
    import struct

    assert UNDECIMATED == {contract.CONTROLLER_STATUS, contract.REALTIME_STATUS}
    channels = channel_table("lab1")
    assert {c.topic for c in channels if not c.decimated} == {"/lab1/controller/status",
                                                              "/lab1/structure/realtime_status"}
    feed = LiveFeed(channels, port=0, rate_hz=50.0)
    try:
        t0 = 1_700_000_000_000_000_000

        def cdr(stamp_ns: int) -> bytes:  # the encapsulation header, then header.stamp (what the decimation reads)
            return b"\x00\x01\x00\x00" + struct.pack("<iI", *divmod(stamp_ns, 1_000_000_000)) + bytes(8)

        sent = {t: [feed.publish(t, cdr(t0 + dt), t0 + dt) for dt in (0, 5_000_000)]
                for t in ("/lab1/structure/response", "/lab1/structure/realtime_status", "/lab1/controller/status")}
        assert sent == {"/lab1/structure/response": [True, False], "/lab1/structure/realtime_status": [True, True],
                        "/lab1/controller/status": [True, True]}
    finally:
        feed.close()


def test_publish_decimates_little_and_big_endian_cdr_as_the_stamp_windows_say():
    """``LiveFeed.publish`` (its inlined drop path): 1 kHz stamps, little-endian CDR then big-endian, then a stamp
    that goes back: what goes out is, by hand, the first message of each 20 ms window (samples 0, 20, 40, ...)."""
    import struct

    feed = LiveFeed(channel_table(""), port=0, rate_hz=50.0)
    topic = "/structure/sensors"
    try:
        t0 = 1_700_000_000_000_000_000 + 7_000_000  # 7 ms past a 20 ms edge

        def cdr(stamp_ns: int, little: bool) -> bytes:
            sec, nsec = divmod(stamp_ns, 1_000_000_000)
            head = b"\x00\x01\x00\x00" if little else b"\x00\x00\x00\x00"
            return head + struct.pack("<iI" if little else ">iI", sec, nsec) + bytes(8)

        out = [k for k in range(200) if feed.publish(topic, cdr(t0 + k * 1_000_000, k < 100), 0)]
        assert out == [0, 13, 33, 53, 73, 93, 113, 133, 153, 173, 193]  # window edges at k = 13 + 20 j
        assert feed.publish(topic, cdr(t0, True), 0)  # went back: starts over
        assert not feed.publish(topic, cdr(t0 + 1_000_000, True), 0)
        assert feed.received[topic] == 202 and feed.published[topic] == 12
        assert feed.publish(topic, b"\x00\x01", 0)  # too short for a stamp: goes out as it comes
        assert not feed.publish("/not/a/channel", cdr(t0, True), 0)
    finally:
        feed.close()


def test_publish_batch_goes_out_as_the_stamp_windows_say_whatever_the_batches():
    """``LiveFeed.publish_batch`` (what a drain hands over): the same 1 kHz stamps as above, little-endian then
    big-endian CDR, cut into batches of 1, 7, 20 and 33 messages (a window spanning two batches, a batch spanning
    the switch of byte order), then a batch whose stamps go back and one too short for a stamp: by hand, the first
    message of each 20 ms window goes out, with its own log time, in order, and the counts add up."""
    import struct

    t0 = 1_700_000_000_000_000_000 + 7_000_000  # 7 ms past a 20 ms edge
    topic = "/structure/sensors"

    def cdr(stamp_ns: int, little: bool) -> bytes:
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        head = b"\x00\x01\x00\x00" if little else b"\x00\x00\x00\x00"
        return head + struct.pack("<iI" if little else ">iI", sec, nsec) + bytes(8)

    msgs = [(cdr(t0 + k * 1_000_000, k < 100), 1000 + k) for k in range(200)]
    for size in (1, 7, 20, 33):
        feed = LiveFeed(channel_table(""), port=0, rate_hz=50.0)
        logged: list[tuple[bytes, int]] = []

        class Sdk:  # in place of the SDK's channel: what goes out to it
            def log(self, data: bytes, log_time: int, _l: list[tuple[bytes, int]] = logged) -> None:
                _l.append((data, log_time))

        feed._fox[topic] = Sdk()  # type: ignore[assignment]
        try:
            n = sum(feed.publish_batch(topic, msgs[i:i + size]) for i in range(0, len(msgs), size))
            assert n == 11 and [t - 1000 for _, t in logged] == [0, 13, 33, 53, 73, 93, 113, 133, 153, 173, 193]
            assert [d for d, _ in logged] == [msgs[t - 1000][0] for _, t in logged]
            back = feed.publish_batch(topic, [(cdr(t0, True), 1), (cdr(t0 + 1_000_000, True), 2), (b"\x00\x01", 3)])
            assert back == 2 and [t for _, t in logged[-2:]] == [1, 3]  # went back: starts over; too short: out
            assert feed.received[topic] == 203 and feed.published[topic] == 13
            assert feed.publish_batch("/not/a/channel", msgs[:3]) == 0
        finally:
            feed.close()


def test_a_channel_is_wanted_while_a_client_subscribes_to_it():
    """``LiveFeed.wanted`` (what the drain asks before reading a topic), with a real ``foxglove.sdk.v1`` client:
    no channel is wanted while no client subscribes (connected or not), the one subscribed is while it is."""
    import asyncio

    import websockets

    feed = LiveFeed(channel_table(""), port=0, rate_hz=50.0)
    seen: dict[str, set[str]] = {}

    def wanted() -> set[str]:
        return {t for t in feed.channels if feed.wanted(t)}

    async def client() -> None:
        async with websockets.connect(f"ws://127.0.0.1:{feed.port}", subprotocols=["foxglove.sdk.v1"]) as ws:
            channels = None
            while channels is None:
                m = json.loads(await ws.recv())
                channels = m["channels"] if m.get("op") == "advertise" else None
            await asyncio.sleep(0.2)
            seen["connected"] = wanted()
            cid = next(c["id"] for c in channels if c["topic"] == "/structure/response")
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": cid}]}))
            for _ in range(100):
                await asyncio.sleep(0.05)
                if wanted():
                    break
            seen["subscribed"] = wanted()
            await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [1]}))
            for _ in range(100):
                await asyncio.sleep(0.05)
                if not wanted():
                    break
            seen["unsubscribed"] = wanted()

    try:
        assert wanted() == set()
        asyncio.run(client())
        assert seen == {"connected": set(), "subscribed": {"/structure/response"}, "unsubscribed": set()}
        assert not feed.wanted("/not/a/channel")
    finally:
        feed.close()


def test_page_config_and_its_http_server():
    model = load_model("lab-5story-si")
    cfg = page_config(model, 9999, 0.01)
    assert cfg["floors"] == model.n_floors and len(cfg["story_heights"]) == model.n_floors
    assert cfg["drift_limits"] == pytest.approx([0.01 * h for h in cfg["story_heights"]])
    assert [a["name"] for a in cfg["actuators"]] == [a.name for a in model.actuators]
    assert cfg["ws_port"] == 9999 and cfg["subprotocol"] == "foxglove.sdk.v1"
    assert cfg["topics"]["controller/status"] == "/controller/status"
    assert page_config(model, 1, namespace="lab1")["topics"]["structure/sensors"] == "/lab1/structure/sensors"
    # the page subscribes only to what it draws: exactly the topics its script reads (topicOf("...")), resolved
    used = set(re.findall(r'topicOf\("([^"]+)"\)', page_file("live.js").decode()))
    assert used and used <= set(cfg["topics"])
    assert sorted(page_config(model, 1, namespace="lab1")["shown"]) == sorted(f"/lab1/{t}" for t in used)
    assert "/controller/floor_forces" not in cfg["shown"] and "/hybrid_design/design_id" not in cfg["shown"]
    with pytest.raises(LiveError, match="--drift-limit-ratio"):
        page_config(model, 1, 0.0)
    page = PageServer("127.0.0.1", 0, cfg)
    try:
        base = f"http://127.0.0.1:{page.port}/"
        with urllib.request.urlopen(base, timeout=5) as r:
            assert b"hybrid-live" in r.read() and r.headers["Content-Type"].startswith("text/html")
        for name in PAGE_FILES:
            with urllib.request.urlopen(base + name, timeout=5) as r:
                assert r.status == 200 and len(r.read()) > 100
        with urllib.request.urlopen(base + "config.json", timeout=5) as r:
            assert json.loads(r.read()) == json.loads(json.dumps(cfg))
        with pytest.raises(urllib.error.HTTPError) as exc:
            urllib.request.urlopen(base + "control", data=b"{}", timeout=5)  # live: no replay control
        assert exc.value.code == 404
    finally:
        page.close()


def test_page_ships_all_its_code():
    # nothing fetched at run time: no absolute URL in the page's files
    from hybrid_testbed.live_feed import page_file

    for name in PAGE_FILES:
        text = page_file(name).decode()
        assert "http://" not in text and "https://" not in text and "//cdn" not in text, name


class _Feed:
    """Stands in for the WebSocket server: what the replay hands it, and the playback states it broadcasts."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes, int]] = []
        self.states: list[tuple[bool, int, float, bool]] = []

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> bool:
        self.sent.append((topic, data, log_time_ns))
        return True

    def broadcast_playback(self, playing: bool, current_ns: int, speed: float, ended: bool = False) -> None:
        self.states.append((playing, current_ns, speed, ended))


def test_replay_control_play_pause_speed_and_the_end():
    import time

    msgs = [RecordedMessage("/t", "std_msgs/msg/String", k * 10_000_000, 0, bytes([k])) for k in range(50)]  # 0.5 s
    feed = _Feed()
    r = Replay(msgs, feed, speed=1.0, playing=False)  # type: ignore[arg-type]
    r.start()
    try:
        time.sleep(0.3)
        assert feed.sent == []  # paused
        st = r.control("play", 10.0)  # 0.49 s of recording at x10: ~0.05 s
        assert st["playing"] and st["speed"] == 10.0
        end = time.monotonic() + 5
        while not r.state()["ended"] and time.monotonic() < end:
            time.sleep(0.01)
        st = r.state()
        assert st["ended"] and not st["playing"] and st["index"] == 50
        assert [d for _, d, _ in feed.sent] == [bytes([k]) for k in range(50)]  # in order, as recorded
        assert feed.states[-1] == (False, msgs[-1].log_time_ns, 10.0, True)
        r.control("pause")
        r.control("play", 0.5)  # after the end: from the start again, at half speed
        time.sleep(0.25)
        n = len(feed.sent) - 50
        assert 8 <= n <= 20, n  # 0.25 s at x0.5: 0.125 s of recording, 13 messages (10 ms apart)
        r.control("pause")
        time.sleep(0.05)
        n_paused = len(feed.sent)
        time.sleep(0.2)
        assert len(feed.sent) == n_paused
        with pytest.raises(LiveError, match="command"):
            r.control("rewind")
        with pytest.raises(LiveError, match="speed"):
            r.control("speed", 0.0)
    finally:
        r.close()
    assert check_speed(100.0) == 100.0
    with pytest.raises(LiveError, match=r"--speed: must be in \[0.01, 100\]"):
        check_speed(1000.0)
