"""Participants started at the same instant: how many are split off from the others (never discover them)?

Side by side in one run, alternating trial by trial: participants started while nothing else touches Fast DDS's
shared memory (the suite now: only the launcher cleans it up, once, before its nodes start) and while Fast DDS's
shared-memory clean-up (``fastdds shm clean``, ``hybrid_common.ros_runtime.clean_stale_shm``) runs elsewhere on the
machine, as it did when every node of the suite ran it at its start (a launcher's other children, the other test
worker's nodes, in any domain: the clean-up is machine-wide).  Each trial starts ``--n`` participants together in a
fresh domain (``tests/discovery_probe.py``, loopback only, the suite's profile), and once they ended, ``--n`` again in
that domain (as a lab's next run: the port files of the last are left), and counts those of the second round that
did not see all of them within ``--timeout`` s (or hung in the middleware); also the time to discovery.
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

CLEANER = ("import time\nfrom hybrid_common.ros_runtime import clean_stale_shm\n"
           "while True:\n    clean_stale_shm()\n    time.sleep(0.05)\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=20, help="trials per case")
    ap.add_argument("--n", type=int, default=5, help="participants started together per trial")
    ap.add_argument("--timeout", type=float, default=10.0, help="s each participant waits for all the others")
    ap.add_argument("--load", type=int, default=0, help="busy loops (processes) running during the trials")
    a = ap.parse_args()
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.load)]
    cases = ("nothing else", "a clean-up meanwhile")
    split, times = dict.fromkeys(cases, 0), {c: [] for c in cases}
    try:
        with tempfile.TemporaryDirectory(prefix="bench_discovery_") as tmp:
            for _ in range(a.trials):
                for case in cases:
                    cleaner = subprocess.Popen([sys.executable, "-c", CLEANER]) if case != cases[0] else None
                    try:
                        with claim_domain() as domain:
                            env = ros_env(Path(tmp), domain)
                            trial(env, a.n, a.timeout)  # the domain used before (its port files left)
                            results = trial(env, a.n, a.timeout)
                    finally:
                        if cleaner is not None:
                            cleaner.kill()
                            cleaner.wait()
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
