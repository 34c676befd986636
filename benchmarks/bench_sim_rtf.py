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
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from ros_harness import BIN, NodeProcess, ProcessGroup, TopicObserver, claim_domain, ros_env  # noqa: E402


def observe_clock(domain: int, sim: NodeProcess, timeout: float) -> tuple[float, float, int]:
    """(simulated s, wall s, messages) from the first to the last ``/clock`` message while ``sim`` runs."""
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    with TopicObserver(domain, "bench_rtf", {"/structure/sensors": JointState}) as obs:
        obs.subscribe("/clock", Clock, qos=QoSProfile(depth=1000))
        obs.spin_until(lambda: not sim.alive(), timeout)
        obs.spin_for(0.5)
        clock = obs.received["/clock"]
    if not clock:
        return float("nan"), float("nan"), 0
    (wall0, first), (wall1, last) = clock[0], clock[-1]
    sim_t = (last.clock.sec + 1e-9 * last.clock.nanosec) - (first.clock.sec + 1e-9 * first.clock.nanosec)
    return sim_t, wall1 - wall0, len(clock)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=500.0, help="sample rate (Hz)")
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per run")
    ap.add_argument("--factors", type=float, nargs="*", default=[1.0, 5.0, 20.0])
    ap.add_argument("--domain", type=int, default=None, help="ROS domain (default: a free one)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-rtf-"))
    claim = None if args.domain is not None else claim_domain()
    domain = args.domain if claim is None else claim.id
    env = ros_env(tmp, domain)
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
    with ProcessGroup(env, tmp) as procs:
        procs.start("active-controller", {"design_file": design, "sample_rate": args.rate, "use_sim_time": True},
                    name="ctrl")
        simp = procs.start("structure-sim", sim_p, name="sim_lockstep")
        st, w, nclk = observe_clock(domain, simp, 120 + args.duration * 50)
    print(f"lockstep   : {st:.2f} sim s in {w:.2f} wall s -> real-time factor {st / w:6.2f} "
          f"({nclk / w:.0f} samples/s, closed loop with active-controller)", flush=True)
    # free-running sim clock
    for fac in args.factors:
        sim_p = dict(base, clock="sim", real_time_factor=fac, wait_for_subscribers=1, wait_timeout=30.0)
        with ProcessGroup(env, tmp) as procs:
            simp = procs.start("structure-sim", sim_p, name=f"sim_free_{fac:g}")
            st, w, nclk = observe_clock(domain, simp, 60 + args.duration / fac * 5)
        print(f"free x{fac:<5g}: {st:.2f} sim s in {w:.2f} wall s -> real-time factor {st / w:6.2f} "
              f"(requested {fac:g}; {nclk / w:.0f} samples/s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
