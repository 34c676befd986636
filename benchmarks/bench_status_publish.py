"""Interpreter time of one ``controller/status`` publication: a message object converted by rclpy vs
:func:`hybrid_common.cdr.encode_diagnostic_array` + ``publish(bytes)``.

In DAQ mode the bridge's reader thread answers the samples and the executor's thread publishes the controller's
status once a second; both need the interpreter, and a real-time thread that finds it held waits until it is
released (every thread of the control host has the same ``SCHED_FIFO`` priority on one core).  A status that holds
it for a millisecond makes the next sample host-late.  This prints, side by side in one run, p50 / p99 / max (us)
over ``--n`` publications of a status with the key/values the controller publishes (``--keys``, default 67, the
lab building's), with one subscriber in this process's domain (loopback only; a domain claimed through
tests/ros_harness.py unless ``ROS_DOMAIN_ID`` is set):
  * ``message``: ``KeyValue`` objects, ``DiagnosticStatus``, ``DiagnosticArray``, ``publish(msg)`` (the code before);
  * ``serialized``: ``StatusEntry`` + ``encode_diagnostic_array`` + ``publish(bytes)`` (the controller now).
Run: ``.venv/bin/python benchmarks/bench_status_publish.py [--n 2000] [--keys 67]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from ros_harness import claim_domain  # noqa: E402


def _values(n_keys: int, k: int) -> dict[str, str]:
    """Key/values like the controller's: state texts, counters and limits, changing with ``k``."""
    out = {"state": "running", "mode": "armed", "design_id": "lab-5story-si-g5-abcdef"}
    out.update({f"count.kind_{i}": str(k * i) for i in range(min(20, n_keys))})
    out.update({f"limit.floor_{i}.position": f"{0.0123 * (i + 1):.6g}" for i in range(n_keys - len(out))})
    return out


def run(n: int, n_keys: int) -> dict[str, np.ndarray]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from hybrid_common.cdr import StatusEntry, encode_diagnostic_array

    rclpy.init()
    node = rclpy.create_node("bench_status_publish")
    pub = node.create_publisher(DiagnosticArray, "/bench/status", 10)
    got = [0]
    node.create_subscription(DiagnosticArray, "/bench/status", lambda _m: got.__setitem__(0, got[0] + 1), 10,
                             raw=True)
    end = time.monotonic() + 10.0
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)

    def message(values: dict[str, str]) -> None:
        st = DiagnosticStatus()
        st.name, st.hardware_id, st.level, st.message = "active_controller", values["design_id"], \
            DiagnosticStatus.OK, values["state"]
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.status = [st]
        pub.publish(msg)

    def serialized(values: dict[str, str]) -> None:
        status = StatusEntry(0, "active_controller", values["state"], values["design_id"], list(values.items()))
        ns = node.get_clock().now().nanoseconds
        pub.publish(encode_diagnostic_array(ns // 1_000_000_000, ns % 1_000_000_000, "", [status]))

    out: dict[str, list[float]] = {"message": [], "serialized": []}
    for k in range(n):  # interleaved: both see the same machine
        for name, fn in (("message", message), ("serialized", serialized)):
            values = _values(n_keys, k)
            t0 = time.thread_time()
            fn(values)
            out[name].append(time.thread_time() - t0)
        if k % 50 == 0:
            rclpy.spin_once(node, timeout_sec=0.0)
    node.destroy_node()
    rclpy.shutdown()
    return {k: np.asarray(v) * 1e6 for k, v in out.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="publications of each kind")
    ap.add_argument("--keys", type=int, default=67, help="key/values per status")
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if "ROS_DOMAIN_ID" in os.environ:
        res = run(args.n, args.keys)
    else:
        with claim_domain() as domain:
            os.environ["ROS_DOMAIN_ID"] = str(domain)
            res = run(args.n, args.keys)
    print(f"controller/status publication, {args.keys} key/values, {args.n} each, interpreter (thread CPU) time:")
    for name, us in res.items():
        print(f"  {name:10s} p50 {np.percentile(us, 50):7.1f} us  p99 {np.percentile(us, 99):7.1f} us  "
              f"max {us.max():7.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
