"""Benchmark: structure-sim real-time factor (simulated seconds per wall second).

* ``core``: the ROS-free exact sampled core (:class:`structure_sim.simulation.StructureSimulator`), steps/s;
* ``lockstep``: ``structure-sim`` (lock-step sim time) closed with ``active-controller`` (use_sim_time), the
  configuration of ``hybrid-testbed``; the rate is bounded by the sim -> controller -> sim round trip;
* ``free``: ``structure-sim`` with ``clock: sim`` and ``real_time_factor`` F (timer at F x sample_rate), no
  controller; achieved factor vs requested.

The factor is measured on ``/clock`` (first to last message, wall time) by an observer node.  Model lab-5story-si
(design: active, gamma1 5), El Centro at 0.1 g.  Usage: ``python benchmarks/bench_sim_rtf.py [--rate 500]
[--duration 4] [--domain 230]``.  Prints figures; not a test.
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
from _procs import start, stop

BIN = Path(sys.executable).parent


def ros_args(params: dict) -> list[str]:
    out = ["--ros-args"]
    for k, v in params.items():
        out += ["-p", f"{k}:={'true' if v is True else 'false' if v is False else v}"]
    return out


def observe_clock(procs: list[subprocess.Popen], sim: subprocess.Popen, timeout: float) -> tuple[float, float, int]:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("bench_rtf", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    first: list[tuple[float, float]] = []
    last: list[tuple[float, float]] = [(0.0, 0.0)]
    n = [0]

    def on_clock(m: Clock) -> None:
        now = time.perf_counter()
        t = m.clock.sec + 1e-9 * m.clock.nanosec
        if not first:
            first.append((now, t))
        last[0] = (now, t)
        n[0] += 1

    node.create_subscription(Clock, "/clock", on_clock, QoSProfile(depth=1000))
    node.create_subscription(JointState, "/structure/sensors", lambda m: None, QoSProfile(depth=10))
    try:
        end = time.monotonic() + timeout
        while sim.poll() is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.02)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    if not first:
        return float("nan"), float("nan"), 0
    wall = last[0][0] - first[0][0]
    sim_t = last[0][1] - first[0][1]
    return sim_t, wall, n[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=500.0, help="sample rate (Hz)")
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per run")
    ap.add_argument("--factors", type=float, nargs="*", default=[1.0, 5.0, 20.0])
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "230") or 230))
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-rtf-"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(tmp / "ros_log"), PYTHONUNBUFFERED="1")
    os.environ.update(ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    design = str(tmp / "design.yaml")
    subprocess.run([str(BIN / "hybrid-design"), "--model", "lab-5story-si", "--mode", "active", "--gamma1", "5",
                    "--out", design, "--no-plots", "--quiet"], check=True)

    # core
    from hybrid_common.design_io import load_design
    from structure_sim.simulation import StructureSimulator

    d = load_design(design)
    sim = StructureSimulator(d.model, 1.0 / args.rate, d.p)
    n = 20000
    f = np.zeros(d.model.n_floors)
    t0 = time.perf_counter()
    for k in range(n):
        sim.step(f, 0.1 * np.sin(0.01 * k), 0.1 * np.sin(0.01 * (k + 1)))
        sim.measure()
        sim.response(f)
    wall = time.perf_counter() - t0
    print(f"core       : {n / wall:9.0f} steps/s  -> real-time factor {n / wall / args.rate:7.1f} at {args.rate:g} Hz",
          flush=True)

    base = {"design_file": design, "sample_rate": args.rate, "ground_motion": "el_centro", "pga_g": 0.1,
            "duration": args.duration, "exit_on_end": True}
    # lock-step closed loop
    sim_p = dict(base, lockstep=True, lockstep_timeout=2.0, wait_for_subscribers=2, wait_timeout=30.0)
    ctrl = start([str(BIN / "active-controller"), *ros_args({"design_file": design, "sample_rate": args.rate,
                                                             "use_sim_time": True})], env, tmp / "ctrl.log")
    simp = start([str(BIN / "structure-sim"), *ros_args(sim_p)], env, tmp / "sim_lockstep.log")
    try:
        st, w, nclk = observe_clock([ctrl], simp, 120 + args.duration * 50)
    finally:
        stop(simp)
        stop(ctrl)
    print(f"lockstep   : {st:.2f} sim s in {w:.2f} wall s -> real-time factor {st / w:6.2f} "
          f"({nclk / w:.0f} samples/s, closed loop with active-controller)", flush=True)
    # free-running sim clock
    for fac in args.factors:
        sim_p = dict(base, clock="sim", real_time_factor=fac, wait_for_subscribers=1, wait_timeout=30.0)
        simp = start([str(BIN / "structure-sim"), *ros_args(sim_p)], env, tmp / f"sim_free_{fac:g}.log")
        try:
            st, w, nclk = observe_clock([], simp, 60 + args.duration / fac * 5)
        finally:
            stop(simp)
        print(f"free x{fac:<5g}: {st:.2f} sim s in {w:.2f} wall s -> real-time factor {st / w:6.2f} "
              f"(requested {fac:g}; {nclk / w:.0f} samples/s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
