"""The ``hybrid-record`` node, each process in the test's claimed ROS domain (``ros_domain``, tests/ros_harness.py):
it declares exactly RECORDER_PARAMETERS with the table's descriptors; bad values exit 2 naming the parameter; a
fresh recording is a valid (empty) MCAP for the standard reader before the first message; it records the contract
topics and exits cleanly on SIGINT/SIGTERM; it records the contract topics of its own namespace (relative names),
an absolute ``topics`` entry as given, a latched topic published before it started; ``--help`` prints help and
records nothing."""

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
import rclpy
from hybrid_testbed.mcap_reader import read_messages
from ros_harness import ros_env

# may run beside another test (pytest.ini, marker parallel): recorded messages counted exactly, no real-time check
pytestmark = pytest.mark.parallel

RCLPY_OWN = {"use_sim_time", "start_type_description_service"}  # every rclpy node declares these


@pytest.mark.timeout(60)
def test_declared_parameters_are_the_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          ros_domain: int) -> None:
    from hybrid_testbed.parameters import RECORDER_PARAMETERS
    from hybrid_testbed.recorder_node import make_node
    from mcap.reader import make_reader

    monkeypatch.chdir(tmp_path)  # output '' -> hybrid_record_<UTC time>.mcap here
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    rclpy.init(args=["hybrid-record", "--ros-args", "-p", "flush_every:=5"], domain_id=ros_domain)
    node = None
    try:
        node = make_node()
        assert set(node.list_parameters([], 0).names) - RCLPY_OWN == {p.name for p in RECORDER_PARAMETERS}
        for row in RECORDER_PARAMETERS:
            desc = node.describe_parameter(row.name)
            assert row.description in desc.description and desc.read_only, row.name
            if row.kind == "int":
                (rng,) = desc.integer_range
                assert (rng.from_value, rng.to_value) == (row.low, row.high), row.name
        assert node.get_parameter("flush_every").value == 5 and node.recorder.flush_every == 5
        (path,) = tmp_path.glob("hybrid_record_*.mcap")
        with path.open("rb") as fh:  # nothing recorded yet: still a valid file
            reader = make_reader(fh)
            assert reader.get_header().profile == "ros2"
            assert list(reader.iter_messages()) == []
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("param", ["flush_every:=0", "flush_interval:=-1.0", "time_source:=bogus",
                                   "queue_depth:=0", "topics:=['structure/sensors', 'structure/sensors']"])
def test_bad_parameter_exits_2_naming_it(tmp_path: Path, param: str, ros_domain: int) -> None:
    r = subprocess.run(["hybrid-record", "--ros-args", "-p", f"output:={tmp_path / 'x.mcap'}", "-p", param],
                       env=ros_env(tmp_path, ros_domain), cwd=tmp_path, capture_output=True, text=True, timeout=40)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert param.split(":=")[0] in r.stderr and "Traceback" not in r.stderr, r.stderr


# ----------------------------------------------------------------------------------------------
# Recording the contract topics, exit on a signal
# ----------------------------------------------------------------------------------------------


PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    from geometry_msgs.msg import AccelStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    n = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("hybrid_record_tester")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    pj = node.create_publisher(JointState, "/structure/sensors", QoSProfile(depth=10))
    pa = node.create_publisher(AccelStamped, "/structure/ground_acceleration", QoSProfile(depth=10))
    end = time.monotonic() + 20
    while (pj.get_subscription_count() == 0 or pa.get_subscription_count() == 0) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    if pj.get_subscription_count() == 0:
        print("no subscriber", flush=True)
        sys.exit(3)
    time.sleep(0.3)
    for k in range(n):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = 1000, k * 1000
        m.header.frame_id = "ground"
        m.name = ["floor_1.position", "floor_2.position"]
        m.position = [0.001 * k, -0.002 * k]
        pj.publish(m)
        a = AccelStamped()
        a.header = m.header
        a.accel.linear.x = 0.1 * k
        pa.publish(a)
        ex.spin_once(timeout_sec=0.005)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    print("published", n, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
""")


def _stop(proc: subprocess.Popen, sig: int) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


@pytest.mark.timeout(90)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_record_node_writes_contract_topics_and_exits_cleanly(tmp_path: Path, sig: int, ros_domain: int) -> None:
    env = ros_env(tmp_path, ros_domain)
    out = tmp_path / "rec.mcap"
    log = open(tmp_path / "node.log", "w")  # noqa: SIM115
    rec = subprocess.Popen(["hybrid-record", "--ros-args", "-p", f"output:={out}", "-p", "flush_interval:=0.1"],
                           env=env, stdout=log, stderr=subprocess.STDOUT)
    pub = None
    n = 40
    try:
        t_before = time.time_ns()  # log time = receive time (the middleware's, system clock): within the publishing
        pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(n)], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        pub_out, _ = pub.communicate(timeout=40)
        t_after = time.time_ns()
        assert pub.returncode == 0 and f"published {n}" in pub_out, pub_out
        end = time.monotonic() + 10
        while time.monotonic() < end:  # flushed while still running: readable before any shutdown
            if out.is_file() and len(read_messages(out, decode=False).messages) >= 2 * n:
                break
            time.sleep(0.05)
        assert len(read_messages(out, decode=False).messages) == 2 * n
        rc = _stop(rec, sig)
    finally:
        if pub is not None and pub.poll() is None:
            pub.kill()
            pub.wait()
        if rec.poll() is None:
            rec.kill()
            rec.wait()
        log.close()
    node_log = (tmp_path / "node.log").read_text()
    assert rc == 0, node_log
    res = read_messages(out)
    assert res.complete, res.error  # summary and footer written on SIGINT/SIGTERM
    js = res.topic("/structure/sensors")
    acc = res.topic("/structure/ground_acceleration")
    assert len(js) == n and len(acc) == n
    np.testing.assert_allclose([m.decoded.position[0] for m in js], 0.001 * np.arange(n))
    np.testing.assert_allclose([m.decoded.accel.linear.x for m in acc], 0.1 * np.arange(n))
    assert [m.publish_time_ns for m in js] == [1000 * 10**9 + k * 1000 for k in range(n)]
    log_times = [m.log_time_ns for m in js + acc]
    assert t_before <= min(log_times) and max(log_times) <= t_after, (t_before, min(log_times), max(log_times), t_after)


@pytest.mark.timeout(60)
def test_record_node_rejects_unknown_topic(tmp_path: Path, ros_domain: int) -> None:
    proc = subprocess.Popen(["hybrid-record", "--ros-args", "-p", f"output:={tmp_path / 'x.mcap'}",
                             "-p", "topics:=['/not/a/contract/topic']"], env=ros_env(tmp_path, ros_domain),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 2 and "topics" in out, out


# ----------------------------------------------------------------------------------------------
# Namespaces, latched topics, --help
# ----------------------------------------------------------------------------------------------


NAMESPACE_PUBLISHER = textwrap.dedent("""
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
        pub = subprocess.Popen([sys.executable, "-c", NAMESPACE_PUBLISHER, str(n)], env=env, stdout=subprocess.PIPE,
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
