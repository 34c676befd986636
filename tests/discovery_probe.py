"""Participants started together: does each discover all the others?

Run as a script (one participant): ``discovery_probe.py NAME N TIMEOUT_S CLEAN`` makes node ``NAME`` the suite's way
(:func:`hybrid_common.dds_profile.configure_process`, ``rclpy.init``), spins until the graph shows ``N`` nodes or
``TIMEOUT_S`` passed, prints one JSON line ``{"name", "seen", "t_s"}`` and stays :data:`LINGER_S` more (so that
one that started late can still see it).  :func:`trial` starts ``n`` of them at once in one domain and returns
what each saw.

Why: Fast DDS's shared-memory clean-up (``fastdds shm clean``) running anywhere on the machine while participants
start can split them into groups that never see each other, or hang one (a clean-up every 20 ms: 3 of 250 split off,
1 hung); the suite no longer runs it but once, in the launcher, before its nodes start
(``hybrid_common.ros_runtime.clean_stale_shm``; ``benchmarks/bench_discovery.py`` compares that with every
participant cleaning up just before it starts, as the nodes did).  Without any clean-up, five started at the same
instant beside a running test suite still split now and then (two of six trials in a clean-clone suite: one group
not receiving the others' node lists): a Fast DDS race this suite does not fix; it is not a test.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Mapping

#: s a probe stays after it saw all the others (or gave up)
LINGER_S = 3.0


def trial(env: Mapping[str, str], n: int = 5, timeout_s: float = 10.0, clean_at_start: bool = False) -> list[dict]:
    """Start ``n`` probes at once with ``env`` (its ``ROS_DOMAIN_ID`` a fresh domain); each one's result.
    ``clean_at_start``: each runs Fast DDS's shared-memory clean-up before ``rclpy.init`` (what every node did)."""
    procs = [subprocess.Popen([sys.executable, __file__, f"probe{i}", str(n), str(timeout_s), str(int(clean_at_start))],
                              env=dict(env),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(n)]
    out = []
    for proc in procs:
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s + LINGER_S + 30.0)
        except subprocess.TimeoutExpired:  # a participant stuck in the middleware: killed, counted as not seeing
            proc.kill()
            stdout, stderr = proc.communicate()
            stderr += f"\nkilled: no end {timeout_s + LINGER_S + 30.0:g} s after the start"
        lines = [line for line in stdout.splitlines() if line.startswith("{")]
        out.append(json.loads(lines[-1]) if lines else {"name": "?", "seen": [], "error": stderr[-2000:]})
    return out


def _main(name: str, n: int, timeout_s: float, clean_at_start: bool) -> None:
    from hybrid_common.dds_profile import configure_process
    from hybrid_common.ros_runtime import clean_stale_shm

    configure_process(os.environ)
    if clean_at_start:
        clean_stale_shm()
    import rclpy
    from rclpy.node import Node

    rclpy.init()
    node = Node(name)
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s and len(node.get_node_names()) < n:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"name": name, "seen": sorted(node.get_node_names()), "t_s": time.monotonic() - t0}),
          flush=True)
    end = time.monotonic() + LINGER_S
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    _main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4] == "1")
