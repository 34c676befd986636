"""Publish and receive cost of the hot path's JointState: rclpy message objects vs pre-serialized CDR.

Prints, side by side in one run, the per-message cost (us, p50 over N messages; subscriber on a
SingleThreadedExecutor, and on rclpy's EventsExecutor for the ``-events`` columns) of
  * publishing: building a ``JointState`` and ``publish(msg)``  vs  ``JointStateTemplate.encode`` + ``publish(bytes)``
  * receiving:  a normal subscription (rclpy deserialises into a message)  vs  ``raw=True`` + ``JointStateDecoder``
with a subscriber in a second process (loopback only, a domain claimed through tests/ros_harness.py unless
``ROS_DOMAIN_ID`` is set).  Run:
``.venv/bin/python benchmarks/bench_cdr.py [--n 3000]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from ros_harness import claim_domain  # noqa: E402

NAMES = [f"floor_{i}.position" for i in range(1, 6)] + [f"floor_{i}.velocity" for i in range(1, 6)]


def _child(n: int, raw: bool, events: bool) -> None:
    import rclpy
    from hybrid_common.cdr import JointStateDecoder
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("bench_cdr_sub")
    dec = JointStateDecoder("ground", NAMES)
    costs: list[float] = []

    def on_msg(msg) -> None:  # noqa: ANN001
        t0 = time.perf_counter()
        if raw:
            out = dec.fast(msg)
            assert out is not None
            y = out[2]
        else:
            y = np.asarray(msg.position)
        float(y[0])
        costs.append(time.perf_counter() - t0)

    node.create_subscription(JointState, "bench/js", on_msg, 100, raw=raw)
    if events:
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor()
    else:
        ex = SingleThreadedExecutor()
    ex.add_node(node)
    end = time.monotonic() + 60
    while not costs and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
    cpu0, got0 = time.process_time(), len(costs)
    while len(costs) < n and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
    cpu = (time.process_time() - cpu0) / max(1, len(costs) - got0)
    print(f"{np.median(costs) * 1e6:.1f} {cpu * 1e6:.1f}" if costs else "nan nan", flush=True)
    rclpy.shutdown()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--child", choices=["raw", "msg", "raw-events", "msg-events"])
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if args.child:
        _child(args.n, args.child.startswith("raw"), args.child.endswith("events"))
        return 0
    claim = None if "ROS_DOMAIN_ID" in os.environ else claim_domain()  # held until this process exits
    if claim is not None:
        os.environ["ROS_DOMAIN_ID"] = str(claim.id)
    import rclpy
    from hybrid_common.cdr import JointStateTemplate
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("bench_cdr_pub")
    pub = node.create_publisher(JointState, "bench/js", 100)
    tpl = JointStateTemplate("ground", NAMES, "position")
    y = np.linspace(0.0, 1.0, len(NAMES))
    modes = ("msg", "raw", "msg-events", "raw-events")
    print(f"{'what':50s} " + " ".join(f"{m:>12s}" for m in modes))
    results = {}
    for mode in modes:
        child = subprocess.Popen([sys.executable, __file__, "--child", mode, "--n", str(args.n)],
                                 stdout=subprocess.PIPE, text=True, env=os.environ)
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        costs = []
        cpu0 = time.process_time()
        for k in range(args.n + 200):
            t0 = time.perf_counter()
            if mode.startswith("msg"):
                m = JointState()
                m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = k, 0, "ground"
                m.name = NAMES
                m.position = y.tolist()
                pub.publish(m)
            else:
                pub.publish(tpl.encode(k, 0, y))
            costs.append(time.perf_counter() - t0)
            time.sleep(0.001)
        cpu = (time.process_time() - cpu0) / (args.n + 200)
        recv = child.communicate(timeout=90)[0].split()
        results[mode] = (np.median(costs) * 1e6, cpu * 1e6, *recv)
    rows = [("publish call per message (us, p50)", 0), ("publisher CPU per message (us, incl. 1 ms sleeps)", 1),
            ("receive callback per message (us, p50)", 2), ("subscriber process CPU per message (us)", 3)]
    for label, i in rows:
        print(f"{label:50s} " + " ".join(f"{float(results[m][i]):12.1f}" for m in modes))
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
