"""The live feed of ``hybrid-live`` (ROS-free): the channel table, decimation to a display rate, the Foxglove
WebSocket server and the built-in page's HTTP server (docs/live.md).

* **Channels.**  One Foxglove channel per monitoring topic of the contract (:data:`LIVE_TOPICS`), named by its
  absolute topic, with its ROS 2 schema (schema encoding ``ros2msg``, the ``.msg`` text and its dependencies from
  :func:`hybrid_testbed.message_definitions.message_definition`, schema name ``pkg/msg/Type``) and message encoding
  ``cdr``: Foxglove and Lichtblick decode them as they decode a ROS 2 recording.  The payload is the CDR bytes as
  they came from the middleware (or the recording): never decoded, never re-encoded.
* **Decimation** (:class:`Decimator`): per channel, the first message of every ``1 / rate`` window of its
  ``header.stamp`` goes out (window ``floor(stamp_ns / round(1e9 / rate))``; a stamp that goes back starts over); types
  without a header (``std_msgs/String``) and the status topics (:data:`UNDECIMATED`) go out as they come.  ``rate``
  0: every message.
* **Slow clients** are never waited for: :meth:`LiveFeed.publish` hands the bytes to the SDK's server
  (``foxglove-sdk``, subprotocol ``foxglove.sdk.v1``), which queues at most ``backlog`` messages per client and
  drops the oldest when a client does not read (a client whose control queue fills is disconnected).
* **The page** (:class:`PageServer`): ``data/live/*`` of this package (HTML, JavaScript, CSS: nothing fetched at run
  time) over HTTP on its own port, ``/config.json`` (the building: floors, story heights and drift limits,
  actuators and force limits, the WebSocket port) and, in replay, ``POST /control`` (play / pause / speed).
"""

from __future__ import annotations

import json
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

from hybrid_common.model import BuildingModel

from hybrid_common import contract

from .eval_criteria import story_heights
from .message_definitions import has_header, header_stamp_ns, message_definition

#: The Foxglove WebSocket subprotocol the server speaks.
SUBPROTOCOL = "foxglove.sdk.v1"
#: Default WebSocket port (that of ``foxglove_bridge``); the page is on the next port unless given.
DEFAULT_PORT = 8765
#: Default address: this machine only.
DEFAULT_HOST = "127.0.0.1"
#: Default display rate of every channel (Hz).
DEFAULT_RATE_HZ = 50.0
#: Default per-client queue of the server (messages; the oldest is dropped when it is full).
DEFAULT_BACKLOG = 256
#: Default drift limit as a fraction of the story height (the usual allowable story drift, 2 %).
DEFAULT_DRIFT_LIMIT_RATIO = 0.02

#: The contract topics the feed publishes (relative names, resolved in the feed's namespace).
LIVE_TOPICS: tuple[str, ...] = (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION, contract.COMMAND,
                                contract.SHADOW_COMMAND, contract.FLOOR_FORCES, contract.TENDON_TENSION,
                                contract.PASSIVE_FORCES, contract.CONTROLLER_STATUS, contract.REALTIME_STATUS,
                                contract.DESIGN_ID)
#: Topics that go out as they come, not decimated: the status topics, published at their own low rates (at most
#: ``contract.REALTIME_STATUS_RATE_HZ``), whose last message of a run (the plant's figures of the whole record)
#: would otherwise share a display window with the one before it.
UNDECIMATED: frozenset[str] = frozenset({contract.CONTROLLER_STATUS, contract.REALTIME_STATUS})
#: The topics the built-in page draws, the only channels it subscribes to (``/config.json``'s ``shown``): a channel
#: no client subscribes to costs the server nothing per message.
PAGE_TOPICS: tuple[str, ...] = (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION, contract.COMMAND,
                                contract.SHADOW_COMMAND, contract.CONTROLLER_STATUS, contract.REALTIME_STATUS)
#: The page's files (package data of ``hybrid_testbed``, ``data/live/``) -> content type.
PAGE_FILES = {"index.html": "text/html; charset=utf-8", "live.js": "text/javascript; charset=utf-8",
              "cdr.js": "text/javascript; charset=utf-8", "live.css": "text/css; charset=utf-8"}


#: ``header.stamp`` (sec int32, nanosec uint32) of a little-endian CDR message, after the 4-byte encapsulation
_STAMP_LE = struct.Struct("<iI")


class LiveError(ValueError):
    """Invalid live-feed input (address, rate, file); the message names the field and the allowed range."""


def parse_address(text: str, field: str = "--live") -> tuple[str, int]:
    """``[HOST:]PORT`` -> ``(host, port)`` (host :data:`DEFAULT_HOST` when omitted; port 1..65535, 0 = any free)."""
    s = str(text).strip()
    host, _, port_s = s.rpartition(":")
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_s)
    except ValueError:
        raise LiveError(f"{field}: expected [HOST:]PORT with PORT an integer 0..65535, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise LiveError(f"{field}: PORT must be 0..65535, got {port}")
    return host, port


def live_addresses(live: str, page_port: int = 0, field: str = "live") -> dict[str, Any]:
    """The two addresses of ``--live [HOST:]PORT`` / ``--live-page PORT`` (``page_port`` 0: PORT + 1), as the
    launcher prints them at start and puts them in its summary (``live``): ``host``, ``port``, ``page_port``,
    ``feed`` (``ws://HOST:PORT``), ``page`` (``http://HOST:PAGE_PORT/``) and ``subprotocol``."""
    host, port = parse_address(live, field)
    page = int(page_port) or port + 1
    if not 1 <= port <= 65535 or not 1 <= page <= 65535 or page == port:
        raise LiveError(f"{field}: the feed's PORT and the page's port must be two different ports 1..65535, got "
                        f"{port} and {page}")
    h = f"[{host}]" if ":" in host else host
    return {"host": host, "port": port, "page_port": page, "feed": f"ws://{h}:{port}", "page": f"http://{h}:{page}/",
            "subprotocol": SUBPROTOCOL}


def check_rate(rate_hz: float, field: str = "--rate") -> float:
    """A display rate in Hz: finite, >= 0 (0 = every message), at most 10 kHz."""
    r = float(rate_hz)
    if not (r == r and 0.0 <= r <= 10_000.0):
        raise LiveError(f"{field}: must be a number in [0, 10000] Hz (0 = every message), got {rate_hz!r}")
    return r


@dataclass(frozen=True)
class LiveChannel:
    """One channel of the feed: absolute topic, ROS type (``pkg/msg/Type``), ``ros2msg`` schema text."""

    topic: str
    type_name: str
    schema: str
    #: decimated to the display rate (else every message goes out: :data:`UNDECIMATED`)
    decimated: bool = True

    @property
    def stamped(self) -> bool:
        return has_header(self.type_name)


def channel_table(namespace: str = "", topics: tuple[str, ...] = LIVE_TOPICS) -> list[LiveChannel]:
    """The feed's channels for ``namespace`` ('' = the default one): absolute topic names, types, schemas."""
    ns = namespace.strip("/")
    out = []
    for t in topics:
        type_name = contract.TOPIC_TYPES[t]
        topic = contract.resolve(ns, t)
        out.append(LiveChannel(topic, type_name, message_definition(type_name), t not in UNDECIMATED))
    return out


class Decimator:
    """Per-channel decimation to ``rate_hz`` by message stamp (see the module docstring)."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = check_rate(rate_hz)
        #: the window length (ns): integer arithmetic, as a float product of a stamp since 1970 (~1.7e18 ns) and
        #: the rate would round to ~10 us and misplace window edges
        self.period_ns = round(1e9 / self.rate_hz) if self.rate_hz > 0 else 0
        self._last: dict[str, int] = {}

    def window(self, stamp_ns: int) -> int:
        """The display window of a stamp: ``floor(stamp_ns / period_ns)``, ``period_ns = round(1e9 / rate)``."""
        return int(stamp_ns) // self.period_ns

    def admit(self, topic: str, stamp_ns: int | None) -> bool:
        """Whether the message of ``topic`` stamped ``stamp_ns`` (None: no header) goes out."""
        if self.rate_hz <= 0 or stamp_ns is None:
            return True
        w = self.window(stamp_ns)
        last = self._last.get(topic)
        if last is not None and w == last:
            return False
        self._last[topic] = w  # a new window, or a stamp that went back (a new run): starts over
        return True


class LiveFeed:
    """The Foxglove WebSocket server with one channel per :class:`LiveChannel`; :meth:`publish` never blocks.

    ``playback``: advertise Foxglove's playback control (replay; ``time_range`` in ns) and call
    ``on_playback(command, speed)`` for a client's request (``command`` ``play``/``pause``).
    """

    def __init__(self, channels: list[LiveChannel], host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 rate_hz: float = DEFAULT_RATE_HZ, backlog: int = DEFAULT_BACKLOG, name: str = "hybrid-live",
                 time_range: tuple[int, int] | None = None,
                 on_playback: Callable[[str, float], None] | None = None) -> None:
        import foxglove

        if not 1 <= int(backlog) <= 1_000_000:
            raise LiveError(f"--backlog: must be an integer 1..1000000 messages, got {backlog!r}")
        self.decimator = Decimator(rate_hz)
        self.context = foxglove.Context()
        # duck-typed foxglove.websocket.ServerListener (the SDK is imported only here)
        listener: Any = _PlaybackListener(on_playback) if on_playback is not None else None
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                                message_backlog_size=int(backlog), server_listener=listener,
                                                playback_time_range=time_range)
        except Exception as exc:  # noqa: BLE001 - the SDK's bind error (address in use, bad host)
            raise LiveError(f"--live: cannot serve the feed on {host}:{port}: {exc}") from None
        self.host = host
        self.channels = {c.topic: c for c in channels}
        self._fox = {c.topic: foxglove.Channel(c.topic, message_encoding="cdr", context=self.context,
                                               schema=foxglove.Schema(name=c.type_name, encoding="ros2msg",
                                                                      data=c.schema.encode()))
                     for c in channels}
        #: per topic: whether it is decimated by stamp (stamped and not :data:`UNDECIMATED`)
        self._decimate = {c.topic: c.stamped and c.decimated for c in channels}
        self.received = dict.fromkeys(self.channels, 0)
        self.published = dict.fromkeys(self.channels, 0)
        self._lock = threading.Lock()

    @property
    def port(self) -> int:
        return int(self.server.port)

    def wanted(self, topic: str) -> bool:
        """Whether a client subscribes to the channel of ``topic`` (False for a topic that is not a channel)."""
        ch = self._fox.get(topic)
        return ch is not None and bool(ch.has_sinks())

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> bool:
        """Offer one CDR message of ``topic`` (decimated by its header stamp); True when it went out."""
        return self.publish_batch(topic, [(data, log_time_ns)]) == 1

    def publish_batch(self, topic: str, messages: list[tuple[bytes, int]]) -> int:
        """Offer the CDR messages ``(data, log_time_ns)`` of ``topic``, in arrival order, each decimated by its
        header stamp as :meth:`Decimator.admit` says; the number that went out.

        A drain hands every message of a 1 kHz topic taken since the last one, most of them dropped: the drop path
        is one loop iteration (the stamp read in place for little-endian CDR, the last window kept in a local), one
        lock and one count per batch, not per message."""
        decimate = self._decimate.get(topic)
        if decimate is None:
            return 0
        dec = self.decimator
        period = dec.period_ns
        with self._lock:
            self.received[topic] += len(messages)
            if decimate and period:
                out = []
                last = dec._last.get(topic)
                unpack = _STAMP_LE.unpack_from
                for m in messages:
                    data = m[0]
                    if len(data) >= 12 and data[1] == 0x01:  # little-endian CDR: header.stamp at bytes 4..11
                        sec, nsec = unpack(data, 4)
                        w = (sec * 1_000_000_000 + nsec) // period
                    else:
                        stamp = header_stamp_ns(data)
                        if stamp is None:  # too short for a stamp: goes out as it comes
                            out.append(m)
                            continue
                        w = stamp // period
                    if w == last:
                        continue
                    last = w  # a new window, or a stamp that went back (a new run): starts over
                    out.append(m)
                if last is not None:
                    dec._last[topic] = last
            else:
                out = messages
            self.published[topic] += len(out)
        channel = self._fox[topic]
        for data, log_time_ns in out:
            channel.log(bytes(data), log_time=int(log_time_ns))
        return len(out)

    def broadcast_playback(self, playing: bool, current_ns: int, speed: float, ended: bool = False) -> None:
        """Tell the clients the replay's state (Foxglove's playback bar)."""
        from foxglove.websocket import PlaybackState, PlaybackStatus

        status = PlaybackStatus.Ended if ended else PlaybackStatus.Playing if playing else PlaybackStatus.Paused
        self.server.broadcast_playback_state(PlaybackState(status, int(current_ns), float(speed), False, ""))

    def close(self) -> None:
        self.server.stop()


class _PlaybackListener:
    """Foxglove ``ServerListener``: forwards playback control requests (play / pause / speed)."""

    def __init__(self, on_playback: Callable[[str, float], None]) -> None:
        self.on_playback = on_playback

    def on_playback_control_request(self, request: Any) -> None:  # noqa: ANN401 - the SDK's request type
        from foxglove.websocket import PlaybackCommand

        cmd = "play" if request.playback_command == PlaybackCommand.Play else "pause"
        self.on_playback(cmd, float(request.playback_speed))


def page_config(model: BuildingModel, ws_port: int, drift_limit_ratio: float = DEFAULT_DRIFT_LIMIT_RATIO,
                namespace: str = "", replay: bool = False) -> dict[str, Any]:
    """What the page needs to draw the building (``/config.json``): model name and units, floors, story heights
    ``h_i`` and drift limits ``drift_limit_ratio * h_i``, actuators (name, story, force limit; null = none), the
    sample rate, the WebSocket port and subprotocol, the topics, those the page draws and subscribes to (``shown``:
    :data:`PAGE_TOPICS`), whether it is a replay."""
    if not (drift_limit_ratio == drift_limit_ratio and 0.0 < drift_limit_ratio <= 1.0):
        raise LiveError(f"--drift-limit-ratio: must be in (0, 1] (a fraction of the story height), "
                        f"got {drift_limit_ratio!r}")
    h = [float(x) for x in story_heights(model)]
    ns = namespace.strip("/")
    return {
        "model": model.name, "units": model.units, "floors": int(model.n_floors), "story_heights": h,
        "drift_limits": [drift_limit_ratio * x for x in h], "drift_limit_ratio": drift_limit_ratio,
        "actuators": [{"name": a.name, "story": int(a.story),
                       "force_limit": a.force_limit if a.force_limit != float("inf") else None}
                      for a in model.actuators],
        "sample_rate": float(model.testbed_sample_rate),
        "ws_port": int(ws_port), "subprotocol": SUBPROTOCOL, "replay": bool(replay),
        "topics": {t: contract.resolve(ns, t) for t in LIVE_TOPICS},
        "shown": [contract.resolve(ns, t) for t in PAGE_TOPICS],
    }


def page_file(name: str) -> bytes:
    """One file of the page (package data ``data/live/NAME``)."""
    return (resources.files("hybrid_testbed") / "data" / "live" / name).read_bytes()


class PageServer:
    """The page over HTTP (a daemon thread): ``/`` (index.html), the page's files, ``/config.json`` and, with
    ``on_control``, ``POST /control`` (JSON ``{"command": "play"|"pause", "speed": x}``)."""

    def __init__(self, host: str, port: int, config: dict[str, Any],
                 on_control: Callable[[str, float | None], dict[str, Any]] | None = None) -> None:
        files = {name: (page_file(name), kind) for name, kind in PAGE_FILES.items()}
        cfg = config

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002, ANN401 - quiet
                return

            def _send(self, code: int, body: bytes, kind: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self) -> None:  # noqa: N802 - http.server's name
                path = self.path.split("?", 1)[0].lstrip("/") or "index.html"
                if path == "config.json":
                    self._send(200, json.dumps(cfg).encode(), "application/json")
                elif path in files:
                    self._send(200, *files[path])
                else:
                    self._send(404, b"not found", "text/plain")

            def do_POST(self) -> None:  # noqa: N802
                if self.path != "/control" or on_control is None:
                    self._send(404, b"not found", "text/plain")
                    return
                try:
                    n = int(self.headers.get("Content-Length", "0"))
                    req = json.loads(self.rfile.read(min(n, 4096)) or b"{}")
                    cmd = str(req.get("command", ""))
                    speed = req.get("speed")
                    state = on_control(cmd, None if speed is None else float(speed))
                except (ValueError, TypeError, LiveError) as exc:
                    self._send(400, json.dumps({"error": str(exc)}).encode(), "application/json")
                    return
                self._send(200, json.dumps(state).encode(), "application/json")

        try:
            self.httpd = ThreadingHTTPServer((host, port), Handler)
        except OSError as exc:
            raise LiveError(f"--live-page: cannot serve the page on {host}:{port}: {exc}") from None
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="live-page", daemon=True)
        self.thread.start()

    @property
    def port(self) -> int:
        return int(self.httpd.server_address[1])

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
