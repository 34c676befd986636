"""The feed's subscriptions are drained, not dispatched (issue 19, cost): :class:`hybrid_testbed.live_node.Inbox`
keeps raw subscriptions of a node outside the executor's wait set, with a KEEP_LAST queue deeper than the
contract's, and :meth:`~hybrid_testbed.live_node.Inbox.drain` takes every queued message.

Checked in one process over DDS (the test's own domain, loopback discovery): the subscription is in the graph as
the node's; 400 messages published while nobody drains (more than the contract's depth of 100) all come out of
one drain, in order, the raw CDR bytes decoding (``rclpy.serialization``) to what was published; an executor
spinning that node is not woken by them (``spin_once`` waits its whole timeout);
the drain period follows the display rate within its bounds; the feed's QoS is best effort but for latched
topics.  :class:`~hybrid_testbed.live_node.DrainThread` drains on a thread of its own (not an executor timer): it
survives a failing drain (counted, reported), stops on close; an inbox drained by it while an executor spins the
same node in the main thread delivers every message, in order, from the drain thread."""

from __future__ import annotations

import os
import threading
import time

import pytest
import rclpy
from hybrid_testbed.live_node import (
    DRAIN_PERIOD_EVERY_S,
    DRAIN_PERIOD_MAX_S,
    DRAIN_PERIOD_MIN_S,
    INBOX_DEPTH,
    DrainThread,
    Inbox,
    drain_period_s,
    feed_qos,
)
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from ros_harness import use_localhost_discovery
from sensor_msgs.msg import JointState

from hybrid_common import contract

TOPIC = "/structure/response"
N = 400


def test_drain_period_follows_the_display_rate_within_bounds() -> None:
    assert drain_period_s(50.0) == pytest.approx(0.02)
    assert drain_period_s(25.0) == pytest.approx(0.04)
    assert drain_period_s(1000.0) == DRAIN_PERIOD_MIN_S == 0.01
    assert drain_period_s(1.0) == DRAIN_PERIOD_MAX_S == 0.05
    assert drain_period_s(0.0) == DRAIN_PERIOD_EVERY_S
    assert INBOX_DEPTH > contract.QOS_DEPTH


def test_feed_qos_best_effort_except_latched_topics() -> None:
    for name in (contract.SENSORS, contract.RESPONSE, contract.COMMAND, contract.CONTROLLER_STATUS):
        q = feed_qos(name)
        assert q.reliability == ReliabilityPolicy.BEST_EFFORT and q.durability == DurabilityPolicy.VOLATILE
    q = feed_qos(contract.DESIGN_ID)
    assert q.reliability == ReliabilityPolicy.RELIABLE and q.durability == DurabilityPolicy.TRANSIENT_LOCAL


def _message(k: int) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = 1000 + k // 1000, (k % 1000) * 1_000_000
    m.header.frame_id = "ground"
    m.name = [f"floor_{i}" for i in range(1, 6)]
    m.position = [0.001 * k + i for i in range(5)]
    m.velocity = [-0.5 * k] * 5
    m.effort = [float(k)] * 5
    return m


def _wait_matched(pub, writer) -> None:  # noqa: ANN001
    """Until the writer's publisher has matched the inbox's subscription (node ``hybrid_live``), at most 20 s."""
    end = time.monotonic() + 20
    while pub.get_subscription_count() < 1 or "hybrid_live" not in {
            i.node_name for i in writer.get_subscriptions_info_by_topic(TOPIC)}:
        assert time.monotonic() < end, "the inbox's subscription never matched"
        time.sleep(0.05)


def test_inbox_queues_what_arrives_and_one_drain_takes_it_all(ros_domain: int, monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain))
    use_localhost_discovery()
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        reader = rclpy.create_node("hybrid_live", context=ctx)
        writer = rclpy.create_node("writer", context=ctx)
        inbox = Inbox(reader, [(TOPIC, "sensor_msgs/msg/JointState", feed_qos(contract.RESPONSE))])
        pub = writer.create_publisher(JointState, TOPIC, contract.qos())
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(reader)
        assert not list(reader.subscriptions)  # outside the executor's wait set
        _wait_matched(pub, writer)

        sent = []
        for k in range(N):
            m = _message(k)
            pub.publish(m)
            sent.append(m)
            if k % 50 == 49:
                time.sleep(0.01)
        time.sleep(0.3)
        t0 = time.monotonic()
        executor.spin_once(timeout_sec=0.5)  # nothing of the reader's is ready: waits the whole timeout
        assert time.monotonic() - t0 >= 0.4

        got: list[tuple[str, bytes, int]] = []
        end = time.monotonic() + 10
        while len(got) < N and time.monotonic() < end:
            inbox.drain(lambda topic, batch: got.extend((topic, bytes(d), ns) for d, ns in batch))
            time.sleep(0.05)
        assert len(got) == N  # more than the contract's depth (100): the inbox's depth holds them
        assert [deserialize_message(d, JointState) for _, d, _ in got] == sent
        assert all(d[:4] == serialize_message(sent[0])[:4] for _, d, _ in got)  # CDR, as it came
        assert {t for t, _, _ in got} == {TOPIC}
        now = time.time_ns()
        assert all(now - 60e9 < ns <= now for _, _, ns in got)  # the reception time (wall clock, ns)
        assert inbox.drain(lambda *_: None) == 0
        inbox.close()
        executor.shutdown()
        writer.destroy_node()
        reader.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_drain_thread_drains_on_its_own_thread_survives_errors_and_stops_on_close() -> None:
    calls: list[int] = []
    errors: list[BaseException] = []

    def drain() -> None:
        calls.append(threading.get_ident())
        if len(calls) == 2:
            raise RuntimeError("boom")

    with pytest.raises(ValueError, match="period_s"):
        DrainThread(drain, 0.0)
    d = DrainThread(drain, 0.01, errors.append)
    end = time.monotonic() + 20
    while len(calls) < 5:
        assert time.monotonic() < end, "the drain thread did not tick"
        time.sleep(0.01)
    d.close()
    assert not d.thread.is_alive()
    n = len(calls)
    time.sleep(0.05)
    assert len(calls) == n  # nothing after close
    assert set(calls) == {d.thread.ident} and d.thread.ident != threading.get_ident()
    assert d.errors == 1 and [str(e) for e in errors] == ["boom"]  # the third drain came after the failing one
    assert d.ticks == n


def test_inbox_drained_by_its_thread_while_an_executor_spins_the_node(ros_domain: int, monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain))
    use_localhost_discovery()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        reader = rclpy.create_node("hybrid_live", context=ctx)
        writer = rclpy.create_node("writer", context=ctx)
        inbox = Inbox(reader, [(TOPIC, "sensor_msgs/msg/JointState", feed_qos(contract.RESPONSE))])
        pub = writer.create_publisher(JointState, TOPIC, contract.qos())
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(reader)  # its parameter services spin in this (the main) thread
        _wait_matched(pub, writer)
        time.sleep(0.3)  # the reader's side matched too
        got: list[tuple[int, bytes]] = []
        drainer = DrainThread(lambda: inbox.drain(lambda _t, batch: got.extend((threading.get_ident(), bytes(d))
                                                                               for d, _ in batch)), 0.02)
        sent = []
        try:
            for k in range(N):
                m = _message(k)
                pub.publish(m)
                sent.append(m)
                executor.spin_once(timeout_sec=0.002)
            end = time.monotonic() + 10
            while len(got) < N and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
        finally:
            drainer.close()
        assert len(got) == N
        assert [deserialize_message(d, JointState) for _, d in got] == sent
        assert {i for i, _ in got} == {drainer.thread.ident} != {threading.get_ident()}
        inbox.close()
        executor.shutdown()
        writer.destroy_node()
        reader.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_inbox_leaves_unwanted_topics_unread_drops_their_stale_backlog_and_delivers_a_latched_one(
        ros_domain: int, monkeypatch) -> None:
    """``drain(deliver, wanted)``: a topic no client wants is not taken; once wanted, what it received before is
    dropped (stale), what comes after is delivered; a latched topic's queue (the state in force) is delivered."""
    from std_msgs.msg import String

    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain))
    use_localhost_discovery()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    latched = "/hybrid_design/design_id"
    try:
        reader = rclpy.create_node("hybrid_live", context=ctx)
        writer = rclpy.create_node("writer", context=ctx)
        inbox = Inbox(reader, [(TOPIC, "sensor_msgs/msg/JointState", feed_qos(contract.RESPONSE)),
                               (latched, "std_msgs/msg/String", feed_qos(contract.DESIGN_ID))])
        assert inbox.latched == {latched}
        pub = writer.create_publisher(JointState, TOPIC, contract.qos())
        pub_id = writer.create_publisher(String, latched, contract.latched_qos())
        end = time.monotonic() + 20
        while pub.get_subscription_count() < 1 or pub_id.get_subscription_count() < 1:
            assert time.monotonic() < end, "the inbox's subscriptions never matched"
            time.sleep(0.05)
        time.sleep(0.3)
        wanted: set[str] = set()
        got: list[tuple[str, bytes]] = []

        def drain() -> int:
            return inbox.drain(lambda t, batch: got.extend((t, bytes(d)) for d, _ in batch), wanted.__contains__)

        assert drain() == 0
        pub_id.publish(String(data="design-1"))
        for k in range(50):
            pub.publish(_message(k))
            if k % 25 == 24:
                time.sleep(0.01)
        time.sleep(0.5)
        assert drain() == 0 and not got  # nobody wants them: not even taken
        wanted.update({TOPIC, latched})
        assert drain() == 51 and [(t, deserialize_message(d, String).data) for t, d in got] == [(latched, "design-1")]
        got.clear()
        for k in range(50, 80):
            pub.publish(_message(k))
        end = time.monotonic() + 10
        while len(got) < 30 and time.monotonic() < end:
            drain()
            time.sleep(0.05)
        assert [deserialize_message(d, JointState) for _, d in got] == [_message(k) for k in range(50, 80)]
        inbox.close()
        writer.destroy_node()
        reader.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
