"""``hybrid-live``: watch a test live, in Foxglove / Lichtblick or in the built-in page (docs/live.md).

Live (default): the rclpy node ``hybrid_live`` subscribes to the contract's monitoring topics
(:data:`hybrid_testbed.live_feed.LIVE_TOPICS`, in its namespace, raw: the CDR bytes are passed on, never decoded)
and hands them to the feed (:class:`hybrid_testbed.live_feed.LiveFeed`: decimated to ``--rate``, slow clients
dropped).  The executor does not wake for them at all (:class:`Inbox`): the subscriptions are kept outside its
wait set, each with a KEEP_LAST queue of :data:`INBOX_DEPTH` messages, and a plain thread of the feed's own
(:class:`DrainThread`, not an executor timer) takes them all at the display rate (:func:`drain_period_s`), but those
whose channel no client subscribes to (:meth:`LiveFeed.wanted`), which are not read at all.  The executor (in the
main thread) spins only the node's parameter services.
It is a process of its own, subscribing over DDS like any observer: nothing
of it runs on the control host's hot path.  ``--replay FILE.mcap`` serves a recording instead (no ROS), with
play / pause / speed.  Both print the two addresses at start: the WebSocket (``ws://HOST:PORT``, subprotocol
``foxglove.sdk.v1``) and the page (``http://HOST:PAGE_PORT/``).  SIGINT / SIGTERM stop it (exit 0); invalid input
exits 2 naming the option and its range.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hybrid_common.errors import CONSOLE_SCRIPTS, ExitCode
from hybrid_common.model import BuildingModel, ModelError, load_model

from hybrid_common import contract

from .live_feed import (
    DEFAULT_BACKLOG,
    DEFAULT_DRIFT_LIMIT_RATIO,
    DEFAULT_PORT,
    DEFAULT_RATE_HZ,
    LIVE_TOPICS,
    SUBPROTOCOL,
    LiveError,
    LiveFeed,
    PageServer,
    channel_table,
    check_rate,
    page_config,
    parse_address,
)

NODE_NAME = "hybrid_live"
PROG = "hybrid-live"
#: Topics published once and latched (subscribed transient local).
LATCHED = frozenset({contract.DESIGN_ID})
#: KEEP_LAST depth (messages) of each feed subscription between two drains: more than two of the longest drain
#: periods (50 ms) at a sample rate of 10 kHz, twenty at 1 kHz (the contract's own depth is 100).
INBOX_DEPTH = 500
#: Bounds of the drain period (s): the display period ``1 / rate`` clipped to them; ``rate`` 0 drains every 20 ms.
DRAIN_PERIOD_MIN_S, DRAIN_PERIOD_MAX_S, DRAIN_PERIOD_EVERY_S = 0.01, 0.05, 0.02


def feed_qos(name: str) -> Any:  # noqa: ANN401 - an rclpy QoSProfile
    """The QoS of the feed's subscription to contract topic ``name``: latched topics as the contract latches them
    (reliable, transient local); every other one best effort (the contract's writers are reliable: compatible), so
    the control host's writers send to the feed without waiting for, or resending on, its acknowledgements; a
    message lost on the way is one frame less on a display."""
    from rclpy.qos import ReliabilityPolicy

    if name in LATCHED:
        return contract.latched_qos()
    qos = contract.qos()
    qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return qos


def drain_period_s(rate_hz: float) -> float:
    """How often (s) the feed's subscriptions are drained: ``1 / rate_hz`` clipped to [10 ms, 50 ms]; 20 ms for
    ``rate_hz`` 0 (every message).  Decimation goes by stamp, so a drain period shorter than the display period
    changes nothing that goes out, only how late (at most one drain period) it goes."""
    if rate_hz <= 0:
        return DRAIN_PERIOD_EVERY_S
    return min(max(1.0 / rate_hz, DRAIN_PERIOD_MIN_S), DRAIN_PERIOD_MAX_S)


class Inbox:
    """Raw subscriptions of ``node`` that no executor waits on: the middleware queues what arrives (KEEP_LAST
    ``depth``, the contract's reliability and durability otherwise) and :meth:`drain` takes it all.

    rclpy 7 waits on (and wakes per message for) every subscription in ``Node.subscriptions``; these are made on the
    node's handle as ``Node.create_subscription`` makes them but not added to that list, so they are in the ROS graph
    as the node's subscriptions while no executor wakes for them: only :meth:`drain` (one thread: :class:`DrainThread`)
    takes from them."""

    def __init__(self, node: Any, topics: list[tuple[str, str, Any]], depth: int = INBOX_DEPTH) -> None:  # noqa: ANN401
        """``topics``: ``(absolute topic, pkg/msg/Type, QoSProfile)``; the profile's depth is raised to ``depth``."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.qos import DurabilityPolicy
        from rclpy.type_support import check_is_valid_msg_type

        self.subs: list[tuple[str, Any, Any]] = []
        #: the transient-local (latched) topics
        self.latched: set[str] = {t for t, _, qos in topics if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL}
        self._idle: set[str] = set()
        try:
            for topic, type_name, qos in topics:
                msg_type = contract.message_class(type_name)
                check_is_valid_msg_type(msg_type)  # imports the type support
                qos.depth = max(int(qos.depth), int(depth))
                with node.handle:
                    handle = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
                self.subs.append((topic, msg_type, handle))
        except BaseException:
            self.close()
            raise

    def drain(self, deliver: Callable[[str, list[tuple[bytes, int]]], object],
              wanted: Callable[[str], bool] | None = None) -> int:
        """Take every queued message, topic by topic, and ``deliver(topic, [(cdr bytes, received_ns), ...])`` (in
        arrival order; not called for a topic with nothing to deliver); the count taken.  ``received_ns``: the
        middleware's reception time (wall clock), the drain's time when it gives none.

        ``wanted(topic)`` (None: every topic): a topic not wanted (no client subscribes to its channel) is not
        taken at all, its messages left to the middleware's KEEP_LAST queue.  When it is wanted again, what it
        received before (stale by then) is taken and dropped, unless it is latched (transient local: the queue holds
        the state in force, e.g. the design id), which is delivered."""
        n = 0
        now_ns = 0
        idle = self._idle
        for topic, msg_type, handle in self.subs:
            since = 0
            if wanted is not None:
                if not wanted(topic):
                    idle.add(topic)
                    continue
                if topic in idle:
                    idle.discard(topic)
                    if topic not in self.latched:
                        now_ns = now_ns or time.time_ns()
                        since = now_ns
            batch: list[tuple[bytes, int]] = []
            with handle:
                take = handle.take_message
                while (got := take(msg_type, True)) is not None:
                    n += 1
                    data, info = got
                    ns = info.get("received_timestamp")
                    if not ns:
                        now_ns = now_ns or time.time_ns()
                        ns = now_ns
                    if ns >= since:
                        batch.append((data, ns))
            if batch:
                deliver(topic, batch)
        return n

    def close(self) -> None:
        for _, _, handle in self.subs:
            handle.destroy_when_not_in_use()
        self.subs = []


class DrainThread:
    """Calls ``drain()`` every ``period_s`` seconds on a daemon thread of its own until :meth:`close`.

    Not an executor timer: an rclpy executor wake-up costs about 150 us of Python (the timer's event, the callback's
    dispatch), a plain thread's wait on an :class:`threading.Event` a few microseconds.  The ticks follow a fixed
    schedule (``start + k * period_s``, monotonic clock; a tick that is late by more than a period is skipped, not
    caught up).  ``drain`` raising does not end the thread: ``on_error(exc)`` is called (counted in :attr:`errors`)
    and the next tick drains again.  The subscriptions drained must be kept out of every executor
    (:class:`Inbox`): this thread is then the only one taking from them."""

    def __init__(self, drain: Callable[[], object], period_s: float,
                 on_error: Callable[[BaseException], None] | None = None) -> None:
        if not (period_s == period_s and 0.0 < period_s <= 1.0):
            raise ValueError(f"period_s: must be in (0, 1] s, got {period_s!r}")
        self.drain, self.period_s, self.on_error = drain, float(period_s), on_error
        self.ticks = 0
        self.errors = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="live-drain", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        period, stop = self.period_s, self._stop
        due = time.monotonic() + period
        while not stop.wait(max(0.0, due - time.monotonic())):
            try:
                self.drain()
            except Exception as exc:  # noqa: BLE001 - logged and counted; the feed goes on
                self.errors += 1
                if self.on_error is not None:
                    self.on_error(exc)
            self.ticks += 1
            due += period
            now = time.monotonic()
            if due < now:  # late by more than a period (a loaded machine): the next tick one period from now
                due = now + period

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the thread and wait (at most ``timeout_s``) for a drain in progress to finish."""
        self._stop.set()
        if self.thread is not threading.current_thread():
            self.thread.join(timeout=timeout_s)


@dataclass
class LiveSettings:
    """The command line of ``hybrid-live``, checked."""

    host: str
    port: int
    page_port: int
    rate: float
    backlog: int
    model: BuildingModel
    drift_limit_ratio: float
    replay: str
    speed: float
    paused: bool


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``hybrid-live`` (in front of ``--ros-args``)."""
    exits = CONSOLE_SCRIPTS[PROG]
    ap = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Serve the contract's monitoring topics live over the Foxglove WebSocket protocol (subprotocol "
                    f"{SUBPROTOCOL}) and a built-in page over HTTP; --replay serves a recording instead. "
                    f"Exit codes: {', '.join(str(int(c)) for c in exits.codes)}; SIGINT / SIGTERM: 0. "
                    "ROS arguments (e.g. --ros-args -r __ns:=/lab1) follow --ros-args.",
        epilog="example: hybrid-live --live 127.0.0.1:8765 --model lab-5story-si   (page: http://127.0.0.1:8766/)")
    ap.add_argument("--live", default=f"127.0.0.1:{DEFAULT_PORT}", metavar="[HOST:]PORT",
                    help="address of the WebSocket server (0 = any free port)")
    ap.add_argument("--live-page", type=int, default=None, metavar="PORT",
                    help="port of the page (same host; default PORT + 1, any free port when PORT is 0)")
    ap.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ, metavar="HZ",
                    help="display rate of every channel (0 = every message)")
    ap.add_argument("--backlog", type=int, default=DEFAULT_BACKLOG, metavar="N",
                    help="messages queued per client; the oldest is dropped when a client does not read")
    ap.add_argument("--model", default="lu-skelton-5story", help="the building (model name or file) the page draws")
    ap.add_argument("--drift-limit-ratio", type=float, default=DEFAULT_DRIFT_LIMIT_RATIO, metavar="R",
                    help="drift limit shown per story, as a fraction of its height")
    ap.add_argument("--replay", default="", metavar="FILE.mcap", help="serve this recording instead of the topics")
    ap.add_argument("--speed", type=float, default=1.0, help="--replay: speed (factor of the recorded pace)")
    ap.add_argument("--paused", action="store_true", help="--replay: start paused")
    return ap


def parse_settings(argv: list[str]) -> LiveSettings:
    """The settings from ``argv`` (without the program name; what follows ``--ros-args`` is ROS's)."""
    from .live_replay import check_speed

    cut = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    a = build_parser().parse_args(argv[:cut])
    host, port = parse_address(a.live, "--live")
    page_port = a.live_page if a.live_page is not None else (port + 1 if port else 0)
    if not 0 <= page_port <= 65535 or (port and page_port == port):
        raise LiveError(f"--live-page: must be a port 0..65535 other than the WebSocket port {port}, got {page_port}")
    if not 1 <= a.backlog <= 1_000_000:
        raise LiveError(f"--backlog: must be an integer 1..1000000 messages, got {a.backlog}")
    try:
        model = load_model(a.model)
    except (ModelError, OSError) as exc:
        raise LiveError(f"--model: {exc}") from None
    return LiveSettings(host, port, page_port, check_rate(a.rate), a.backlog, model, float(a.drift_limit_ratio),
                        a.replay, check_speed(a.speed), a.paused)


def _announce(feed: LiveFeed, page: PageServer, what: str) -> None:
    print(f"{PROG}: {what}: feed ws://{feed.host}:{feed.port} ({SUBPROTOCOL}), page http://{feed.host}:{page.port}/",
          flush=True)


def make_node(settings: LiveSettings) -> Any:  # noqa: ANN401 - an rclpy Node subclass
    """The ``hybrid_live`` node: one raw subscription per feed channel, the feed and the page."""
    from hybrid_common.ros_runtime import refuse_undeclared_parameters
    from rclpy.node import Node

    class LiveNode(Node):
        def __init__(self) -> None:
            super().__init__(NODE_NAME)
            refuse_undeclared_parameters(self)
            ns = self.get_namespace()
            channels = channel_table(ns)
            self.feed = LiveFeed(channels, settings.host, settings.port, settings.rate, settings.backlog)
            try:
                self.page = PageServer(settings.host, settings.page_port,
                                       page_config(settings.model, self.feed.port, settings.drift_limit_ratio, ns))
            except LiveError:
                self.feed.close()
                raise
            try:
                self.inbox = Inbox(self, [(ch.topic, ch.type_name, feed_qos(name))
                                          for name, ch in zip(LIVE_TOPICS, channels)])
            except BaseException:
                self.page.close()
                self.feed.close()
                raise
            self.drain_errors = 0
            self.drainer = DrainThread(self.drain, drain_period_s(settings.rate), self._drain_failed)
            _announce(self.feed, self.page, f"live {ns}")

        def drain(self) -> None:
            self.inbox.drain(self.feed.publish_batch, self.feed.wanted)

        def _drain_failed(self, exc: BaseException) -> None:
            self.drain_errors += 1
            if self.drain_errors <= 10:  # every one counted, the first ten logged
                self.get_logger().error(f"drain failed ({self.drain_errors} so far): {exc!r}")

        def close(self) -> None:
            self.drainer.close()  # before the subscriptions go: no take in progress on a destroyed handle
            self.inbox.close()
            self.page.close()
            self.feed.close()

    return LiveNode()


def serve_replay(settings: LiveSettings) -> int:
    """``--replay``: serve the recording until SIGINT / SIGTERM (exit 0)."""
    import signal

    from .live_replay import Replay, load_recording

    messages, channels, ns = load_recording(settings.replay)
    replay_ref: list[Replay] = []

    def on_playback(command: str, speed: float) -> None:
        if replay_ref:
            replay_ref[0].control(command, speed)

    t0, t1 = messages[0].log_time_ns, messages[-1].log_time_ns
    feed = LiveFeed(channels, settings.host, settings.port, settings.rate, settings.backlog,
                    time_range=(t0, max(t1, t0 + 1)), on_playback=on_playback)
    replay = Replay(messages, feed, settings.speed, playing=not settings.paused)
    replay_ref.append(replay)
    try:
        page = PageServer(settings.host, settings.page_port,
                          page_config(settings.model, feed.port, settings.drift_limit_ratio, ns, replay=True),
                          on_control=replay.control)
    except LiveError:
        feed.close()
        raise
    stop: list[int] = []
    old = {s: signal.signal(s, lambda signum, _f: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        replay.start()
        _announce(feed, page, f"replay {settings.replay} ({len(messages)} messages, speed {settings.speed:g})")
        while not stop:
            time.sleep(0.1)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        replay.close()
        page.close()
        feed.close()
    return ExitCode.OK


def main(args: list[str] | None = None) -> int:
    """Entry point of ``hybrid-live``: 0 on SIGINT / SIGTERM, 2 for invalid input, 1 for a runtime failure."""
    argv = list(sys.argv if args is None else args)
    try:
        settings = parse_settings(argv[1:])
    except LiveError as exc:
        print(f"{PROG}: invalid input: {exc}", file=sys.stderr)
        return ExitCode.INVALID_INPUT
    if settings.replay:
        try:
            return serve_replay(settings)
        except LiveError as exc:
            print(f"{PROG}: invalid input: {exc}", file=sys.stderr)
            return ExitCode.INVALID_INPUT
    from hybrid_common.ros_runtime import run_node

    cut = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    return run_node(lambda: make_node(settings), NODE_NAME, [argv[0], *argv[cut:]], startup_errors=(LiveError,),
                    on_close=lambda node: node.close(), events_executor=True)


if __name__ == "__main__":
    sys.exit(main())
