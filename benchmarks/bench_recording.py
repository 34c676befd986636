"""Benchmark (issue 18): is a ``--record`` recording complete at 1 kHz, free-running and lock-step?

Runs ``hybrid-testbed lab-5story-si --sample-rate R --duration D --record RUN.mcap --json`` free-running
(``--no-lockstep``: the composed host, the launcher's default; its monitoring topics decimated to the default
monitoring rate, ``free``, or every one at the sample rate, ``free-full``: ``--monitor-rate 0``) and lock-step
(every topic at every sample), and prints per recorded topic what
``hybrid-record`` counted in its summary (``logs/hybrid_record.summary.json``, ``docs/topic_contract.md``
"Recording"):
messages received and lost (gaps in the publishers' sequence numbers plus those published before it matched), the
launcher's exit code (1 when anything was lost) and the plant's sample count.

Usage: ``.venv/bin/python benchmarks/bench_recording.py [--rate 1000] [--duration 20] [--modes free lockstep]``.
Prints figures; not a test.  Machine load from other processes shows up in the numbers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from ros_harness import BIN, claim_domain, ros_env  # noqa: E402


def run(mode: str, rate: float, duration: float, tmp: Path, domain: int) -> dict:
    """One recorded run; the recorder's per-topic counts, the launcher's exit code and the run's samples."""
    out, mcap = tmp / mode, tmp / f"{mode}.mcap"
    cmd = [str(BIN / "hybrid-testbed"), "lab-5story-si", "--sample-rate", f"{rate:g}", "--duration", f"{duration:g}",
           "--record", str(mcap), "--json", "--out", str(out)]
    if mode.startswith("free"):
        cmd.append("--no-lockstep")
    if mode == "free-full":  # every monitoring topic at the sample rate (free-running default: decimated)
        cmd += ["--monitor-rate", "0"]
    p = subprocess.run(cmd, env=ros_env(tmp, domain), capture_output=True, text=True, timeout=120 + 20 * duration)
    try:
        summary = json.loads((out / "logs" / "hybrid_record.summary.json").read_text())  # the launcher's run logs
    except (OSError, ValueError):
        return {"exit": p.returncode, "error": p.stderr.strip().splitlines()[-3:]}
    try:
        samples = json.loads(p.stdout.strip().splitlines()[-1]).get("run", {}).get("recorded_samples")
    except (IndexError, ValueError):
        samples = None
    return {"exit": p.returncode, "topics": summary.get("topics", {}), "lost": summary.get("lost"),
            "samples": samples}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--modes", nargs="+", choices=("free", "free-full", "lockstep"),
                    default=["free", "free-full", "lockstep"])
    args = ap.parse_args()
    with claim_domain() as domain, tempfile.TemporaryDirectory() as d:
        for mode in args.modes:
            r = run(mode, args.rate, args.duration, Path(d), domain)
            if "error" in r:
                print(f"{mode}: exit {r['exit']}, no recorder summary: {r['error']}")
                continue
            print(f"{mode} {args.rate:g} Hz, {args.duration:g} s: testbed exit {r['exit']}, plant samples "
                  f"{r['samples']}, lost in all {r['lost']}")
            for topic, c in sorted(r["topics"].items()):
                print(f"  {topic:40s} received {c.get('received', 0):7d}  lost {c.get('lost', 0):5d} "
                      f"(gaps {c.get('gaps', 0)}, before start {c.get('before_start', 0)})")


if __name__ == "__main__":
    main()
