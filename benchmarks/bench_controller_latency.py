"""Benchmark: active-controller latency (sensor message in -> command out) and CPU use at 200, 500, 1000 Hz.

A benchmark node publishes ``/structure/sensors`` at the rate and times the round trip to the answering
``/actuators/command`` (matched by stamp).  The same is done against a bare rclpy echo process (subscribe,
publish a JointState with the same stamp) -- the transport + rclpy floor; the controller's own latency is
estimated as controller round trip minus echo round trip (per percentile).  CPU use of the answering process is
read from ``/proc/<pid>/stat`` (utime + stime) over the measurement window (100 % = one core).

The controller runs twice per rate, side by side: as it is now (serialized CDR hot path on the EventsExecutor)
and as before (``serialized_io:=false executor:=single_threaded``).

Usage: ``python benchmarks/bench_controller_latency.py [--rates 200 500 1000] [--seconds 5] [--domain 230]``.
Prints figures; not a test.  Machine load from other processes shows up in the numbers.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from ros_harness import BIN, NodeProcess, TopicObserver, claim_domain, ros_env  # noqa: E402

ECHO = r"""
import sys, rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
rclpy.init()
node = Node("bench_echo")
qos = QoSProfile(depth=10)
pub = node.create_publisher(JointState, "/actuators/command", qos)
names = [f"story_{i}.tendon" for i in range(1, 6)]
def cb(msg):
    out = JointState()
    out.header.stamp = msg.header.stamp
    out.name = names
    out.effort = [0.0] * 5
    pub.publish(out)
node.create_subscription(JointState, "/structure/sensors", cb, qos)
ex = SingleThreadedExecutor(); ex.add_node(node)
try:
    ex.spin()
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node(); rclpy.try_shutdown()
"""


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime (fields 14, 15)


def measure(proc: NodeProcess, domain: int, rate: float, seconds: float, warmup: float, sensor_names: list[str]
            ) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    obs = TopicObserver(domain, "bench_latency")
    ex = obs.executor
    sent: dict[int, float] = {}
    rtt: dict[int, float] = {}

    def on_cmd(msg: JointState) -> None:
        t = time.perf_counter()
        k = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if k in sent and k not in rtt:
            rtt[k] = t - sent[k]

    own: dict[str, str] = {}  # the controller's own latency (callback entry -> command published), from its status

    def on_status(msg: DiagnosticArray) -> None:
        own.update({kv.key: kv.value for kv in msg.status[0].values if kv.key.startswith("latency_us.")})

    pub = obs.publisher("/structure/sensors", JointState)
    try:
        obs.node.create_subscription(JointState, "/actuators/command", on_cmd, obs.qos)  # timed: no recording
        obs.node.create_subscription(DiagnosticArray, "/controller/status", on_status, obs.qos)
        obs.spin_until(lambda: pub.get_subscription_count() > 0
                       and obs.node.get_publishers_info_by_topic("/actuators/command"), 30.0)
        obs.spin_for(1.0)
        dt = 1.0 / rate
        n_warm, n = int(warmup * rate), int(seconds * rate)
        msg = JointState()
        msg.header.frame_id = "ground"
        msg.name = sensor_names
        cpu0 = wall0 = None
        t0 = time.perf_counter()
        for k in range(n_warm + n):
            if k == n_warm:
                cpu0, wall0 = cpu_seconds(proc.pid), time.perf_counter()
            ns = int(round((k + 1) * dt * 1e9))
            msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
            msg.position = [1e-3 * np.sin(0.01 * k + i) for i in range(len(sensor_names))]
            target = t0 + k * dt
            while True:  # serve callbacks until the next send time
                left = target - time.perf_counter()
                if left <= 0:
                    break
                ex.spin_once(timeout_sec=min(left, 0.001))
            sent[ns] = time.perf_counter()
            pub.publish(msg)
            ex.spin_once(timeout_sec=0)
        cpu1, wall1 = cpu_seconds(proc.pid), time.perf_counter()
        obs.spin_for(1.2)  # one more 1 Hz status with the measured window's latencies
    finally:
        obs.close()
    keys = sorted(sent)[n_warm:]
    r = np.array([rtt[k] for k in keys if k in rtt]) * 1e6  # us
    return {"rtt_p50": float(np.percentile(r, 50)), "rtt_p99": float(np.percentile(r, 99)), "rtt_max": float(r.max()),
            "answered": len(r) / len(keys), "cpu_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
            "send_rate": n / (wall1 - wall0),
            **{k.split(".")[1]: float(v) for k, v in own.items() if k != "latency_us.samples"}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="*", default=[200.0, 500.0, 1000.0])
    ap.add_argument("--seconds", type=float, default=5.0, help="measured seconds per rate")
    ap.add_argument("--warmup", type=float, default=1.0)
    ap.add_argument("--domain", type=int, default=None, help="ROS domain (default: a free one)")
    ap.add_argument("--design", help="design file (default: lab-5story-si active, gamma1 5, computed)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-latency-"))
    claim = None if args.domain is not None else claim_domain()
    domain = args.domain if claim is None else claim.id
    env = ros_env(tmp, domain)
    design = args.design
    if not design:
        design = str(tmp / "design.yaml")
        subprocess.run([str(BIN / "hybrid-design"), "--model", "lab-5story-si", "--mode", "active", "--gamma1", "5",
                        "--out", design, "--no-plots", "--quiet"], check=True)
    from hybrid_common.design_io import load_design

    names = load_design(design).model.sensor_names
    rows = []
    for rate in args.rates:
        res = {}
        base = {"design_file": design, "sample_rate": float(rate)}
        for what, exe, params, argv in (
            ("controller", "active-controller", base, []),
            ("before", "active-controller", {**base, "serialized_io": False, "executor": "single_threaded"}, []),
            ("echo", sys.executable, None, ["-c", ECHO]),
        ):
            proc = NodeProcess(exe, env, tmp, params, argv, name=f"{what}_{rate:g}")
            try:
                res[what] = measure(proc, domain, rate, args.seconds, args.warmup, names)
            finally:
                proc.stop()
        rows.append((rate, res))
        c, e, b = res["controller"], res["echo"], res["before"]
        for label, r in (("now (serialized CDR, EventsExecutor)", c), ("before (message objects, SingleThreaded)", b)):
            if "p50" in r:
                print(f"{rate:6g} Hz  {label:42s} own latency (sensor callback -> command published): p50 "
                      f"{r['p50']:4.0f} p99 {r['p99']:4.0f} max {r['max']:5.0f} us | CPU {r['cpu_pct']:5.1f} % | "
                      f"rtt p50 {r['rtt_p50']:5.0f} p99 {r['rtt_p99']:6.0f} us | answered {100 * r['answered']:.1f} %",
                      flush=True)
        print(f"{rate:6g} Hz  controller rtt p50 {c['rtt_p50']:7.0f} p99 {c['rtt_p99']:7.0f} max {c['rtt_max']:7.0f} us"
              f"  | bare echo p50 {e['rtt_p50']:6.0f} p99 {e['rtt_p99']:6.0f} max {e['rtt_max']:7.0f} us"
              f"  | latency ~ p50 {c['rtt_p50'] - e['rtt_p50']:6.0f} p99 {c['rtt_p99'] - e['rtt_p99']:6.0f} us"
              f"  | CPU controller {c['cpu_pct']:5.1f} % (echo {e['cpu_pct']:4.1f} %)"
              f"  | answered {100 * c['answered']:.1f} %, sent at {c['send_rate']:.0f} Hz", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
