"""``hybrid-record`` records the contract topics of its own namespace (relative names), an absolute ``topics`` entry
as given, a latched topic published before it started; ``--help`` prints help and records nothing.

Same private domains (241-250, Fast DDS profile) and helpers as tests/test_recording.py.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hybrid_testbed.mcap_reader import read_messages
from ros_harness import ros_env
from test_recording import _stop

PUBLISHER = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from geometry_msgs.msg import AccelStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    n = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("namespace_tester")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    status = node.create_publisher(String, "/lab1/hybrid_design/push_status", latched)
    status.publish(String(data=json.dumps({"design_id": "abc", "complete": True, "targets": {}})))
    mine = node.create_publisher(JointState, "/lab1/structure/sensors", QoSProfile(depth=10))
    other = node.create_publisher(JointState, "/structure/sensors", QoSProfile(depth=10))
    ground = node.create_publisher(AccelStamped, "/structure/ground_acceleration", QoSProfile(depth=10))
    end = time.monotonic() + 20
    while (mine.get_subscription_count() == 0 or ground.get_subscription_count() == 0) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    if mine.get_subscription_count() == 0 or ground.get_subscription_count() == 0:
        print("no subscriber", flush=True)
        sys.exit(3)
    time.sleep(0.3)
    for k in range(n):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = 7, k
        m.name = ["floor_1.position"]
        m.position = [float(k)]
        mine.publish(m)
        m.position = [-1.0 - k]
        other.publish(m)
        a = AccelStamped()
        a.header = m.header
        a.accel.linear.x = 0.5 * k
        ground.publish(a)
        ex.spin_once(timeout_sec=0.005)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    print("published", n, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
""")


@pytest.mark.timeout(90)
def test_records_its_namespace(tmp_path: Path, ros_domain: int) -> None:
    env = ros_env(tmp_path, ros_domain)
    out = tmp_path / "ns.mcap"
    n = 30
    log = open(tmp_path / "rec.log", "w")  # noqa: SIM115
    rec = subprocess.Popen(["hybrid-record", "--ros-args", "-r", "__ns:=/lab1", "-p", f"output:={out}",
                            "-p", "flush_interval:=0.1", "-p",
                            "topics:=['structure/sensors', 'hybrid_design/push_status', "
                            "'/structure/ground_acceleration']"],
                           env=env, stdout=log, stderr=subprocess.STDOUT)
    pub = None
    try:
        pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(n)], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        pub_out, _ = pub.communicate(timeout=40)
        assert pub.returncode == 0 and f"published {n}" in pub_out, pub_out
        end = time.monotonic() + 10
        while time.monotonic() < end and len(read_messages(out, decode=False).messages) < 2 * n + 1:
            time.sleep(0.05)
        rc = _stop(rec, signal.SIGINT)
    finally:
        for p in (pub, rec):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        log.close()
    assert rc == 0, (tmp_path / "rec.log").read_text()
    res = read_messages(out)
    assert res.complete, res.error
    assert {m.topic for m in res.messages} == {"/lab1/structure/sensors", "/lab1/hybrid_design/push_status",
                                               "/structure/ground_acceleration"}
    js = res.topic("/lab1/structure/sensors")  # only this namespace's samples (the root ones are negative)
    np.testing.assert_array_equal([m.decoded.position[0] for m in js], np.arange(n, dtype=float))
    assert [m.publish_time_ns for m in js] == [7 * 10**9 + k for k in range(n)]
    acc = res.topic("/structure/ground_acceleration")
    np.testing.assert_allclose([m.decoded.accel.linear.x for m in acc], 0.5 * np.arange(n))
    (status,) = res.topic("/lab1/hybrid_design/push_status")  # latched: published before the recorder subscribed
    assert json.loads(status.decoded.data) == {"design_id": "abc", "complete": True, "targets": {}}
    assert status.type_name == "std_msgs/String"


def test_help_prints_and_records_nothing(tmp_path: Path) -> None:
    r = subprocess.run(["hybrid-record", "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: hybrid-record")
    for name in ("output", "topics", "flush_every", "flush_interval", "time_source", "fsync", "queue_depth",
                 "--ros-args", "structure/sensors"):
        assert name in r.stdout, name
    assert list(tmp_path.iterdir()) == []  # no recording started
    r = subprocess.run(["hybrid-record", "--bogus"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--bogus" in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []
