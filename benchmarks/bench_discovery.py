"""Participants started at the same instant: how many are split off from the others (never discover them)?

Side by side in one run, alternating trial by trial: participants started the way the suite's nodes start now (no
shared-memory clean-up: only the launcher runs one, once, before its nodes start) and the way they started before
(each ran Fast DDS's ``fastdds shm clean``, ``hybrid_common.ros_runtime.clean_stale_shm``, just before
``rclpy.init``; the clean-up is machine-wide, so it ran beside a launcher's other children and the other test
worker's nodes).  Each trial starts ``--n`` participants together in a fresh domain (``tests/discovery_probe.py``,
loopback only, the suite's profile), and once they ended, ``--n`` again in that domain (as a lab's next run: the port
files of the last are left), and counts those of the second round that did not see all of them within ``--timeout``
s (or hung in the middleware); also the time to discovery.
Run: ``.venv/bin/python benchmarks/bench_discovery.py [--trials 20] [--n 5] [--load 2]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from discovery_probe import trial  # noqa: E402
from ros_harness import claim_domain, ros_env  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=20, help="trials per case")
    ap.add_argument("--n", type=int, default=5, help="participants started together per trial")
    ap.add_argument("--timeout", type=float, default=10.0, help="s each participant waits for all the others")
    ap.add_argument("--load", type=int, default=0, help="busy loops (processes) running during the trials")
    a = ap.parse_args()
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.load)]
    cases = ("no clean-up (now)", "each cleans (before)")
    split, times = dict.fromkeys(cases, 0), {c: [] for c in cases}
    try:
        with tempfile.TemporaryDirectory(prefix="bench_discovery_") as tmp:
            for _ in range(a.trials):
                for case in cases:
                    with claim_domain() as domain:
                        env, clean = ros_env(Path(tmp), domain), case != cases[0]
                        trial(env, a.n, a.timeout, clean)  # the domain used before (its port files left)
                        results = trial(env, a.n, a.timeout, clean)
                    split[case] += sum(len(r["seen"]) < a.n for r in results)
                    times[case] += [r["t_s"] for r in results if len(r["seen"]) == a.n]
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
    print(f"{a.trials} trials x {a.n} participants started together, {a.load} busy loops "
          f"(load {os.getloadavg()[0]:.1f})")
    for case in cases:
        t = np.array(times[case] or [np.nan]) * 1e3
        print(f"  {case:22s} split off {split[case]:3d} of {a.trials * a.n} "
              f"({100 * split[case] / (a.trials * a.n):.1f} %); all seen in p50 {np.median(t):.0f} ms, "
              f"p95 {np.percentile(t, 95):.0f} ms")


if __name__ == "__main__":
    main()
