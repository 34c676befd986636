"""Benchmark (issue 18): is a ``--record`` recording complete at 1 kHz, free-running and lock-step?

Runs ``hybrid-testbed lab-5story-si --sample-rate R --duration D --record RUN.mcap --json`` free-running
(``--no-lockstep``: the composed host, the launcher's default; its monitoring topics decimated to the default
monitoring rate, ``free``, or every one at the sample rate, ``free-full``: ``--monitor-rate 0``) and lock-step
(every topic at every sample), and prints per recorded topic what
``hybrid-record`` counted in its summary (``logs/hybrid_record.summary.json``, ``docs/topic_contract.md``
"Recording"):
messages received and lost (gaps in the publishers' sequence numbers plus those published before it matched), the
launcher's exit code (1 when anything was lost) and the plant's sample count; messages received per second of the
recorder's life and the recorder's CPU (user + system, from ``/proc/<pid>/stat``, sampled every 0.1 s until it ends;
% of one core over its life) and its peak resident memory (``VmHWM``).

``--before SRC``: each mode is run first with the code of the source tree ``SRC`` (e.g. ``git archive main | tar -x
-C /tmp/main``: its ``src/*`` packages put first on ``PYTHONPATH``, ahead of this checkout's editable installs),
then with this checkout's, so a change is compared under the same machine load.

Usage: ``.venv/bin/python benchmarks/bench_recording.py [--rate 1000] [--duration 20] [--modes free lockstep]
[--before /tmp/main]``.  Prints figures; not a test.  Machine load from other processes shows up in the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from ros_harness import BIN, claim_domain, ros_env  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def find_recorder(mcap: Path) -> int | None:
    """The pid of the ``hybrid-record`` process writing ``mcap`` (its command line names the file), or None."""
    want = f"output:={mcap}".encode()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                args = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if want in args and any(a.endswith(b"hybrid-record") for a in args) and b"setpriv" not in args[0]:
                return int(d.name)
    return None


def cpu_and_age(pid: int) -> tuple[float, float, float] | None:
    """``(CPU seconds user + system, seconds since the process started, peak resident MB)`` of ``pid``, or None
    once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        hwm = next(int(line.split()[1]) for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                   if line.startswith("VmHWM:"))
    except (OSError, IndexError, ValueError, StopIteration):
        return None
    return (int(fields[11]) + int(fields[12])) / TICK, uptime - int(fields[19]) / TICK, hwm / 1024


def run(mode: str, rate: float, duration: float, tmp: Path, domain: int, src: Path | None = None) -> dict:
    """One recorded run (the code of ``src`` when given); the recorder's per-topic counts and CPU, the launcher's
    exit code and the run's samples."""
    tag = f"{mode}-{'before' if src else 'now'}"
    out, mcap = tmp / tag, tmp / f"{tag}.mcap"
    cmd = [str(BIN / "hybrid-testbed"), "lab-5story-si", "--sample-rate", f"{rate:g}", "--duration", f"{duration:g}",
           "--record", str(mcap), "--json", "--out", str(out)]
    if mode.startswith("free"):
        cmd.append("--no-lockstep")
    if mode == "free-full":  # every monitoring topic at the sample rate (free-running default: decimated)
        cmd += ["--monitor-rate", "0"]
    env = ros_env(tmp, domain)
    if src is not None:  # that tree's packages ahead of this checkout's editable installs (meta path finders)
        paths = [str(d) for d in sorted((src / "src").iterdir()) if (d / "setup.py").is_file()]
        env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cpu: tuple[float, float, float] | None = None
    pid = None
    deadline = time.monotonic() + 120 + 20 * duration
    while proc.poll() is None and time.monotonic() < deadline:  # the recorder's CPU, sampled until it ends
        pid = pid or find_recorder(mcap)
        now = cpu_and_age(pid) if pid else None
        cpu = now or cpu
        time.sleep(0.1)
    if proc.poll() is None:  # not done in time: stopped (its summary may still come)
        proc.send_signal(signal.SIGINT)
    try:
        stdout, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
    p = subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)
    try:
        summary = json.loads((out / "logs" / "hybrid_record.summary.json").read_text())  # the launcher's run logs
    except (OSError, ValueError):
        return {"exit": p.returncode, "error": p.stderr.strip().splitlines()[-3:]}
    try:
        samples = json.loads(p.stdout.strip().splitlines()[-1]).get("run", {}).get("recorded_samples")
    except (IndexError, ValueError):
        samples = None
    return {"exit": p.returncode, "topics": summary.get("topics", {}), "lost": summary.get("lost"),
            "samples": samples, "cpu_s": cpu[0] if cpu else None, "life_s": cpu[1] if cpu else None,
            "rss_mb": cpu[2] if cpu else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--modes", nargs="+", choices=("free", "free-full", "lockstep"),
                    default=["free", "free-full", "lockstep"])
    ap.add_argument("--before", type=Path, default=None,
                    help="a source tree (e.g. main's, exported) whose code runs each mode first")
    args = ap.parse_args()
    with claim_domain() as domain, tempfile.TemporaryDirectory() as d:
        for mode in args.modes:
            for src in ([args.before] if args.before else []) + [None]:
                r = run(mode, args.rate, args.duration, Path(d), domain, src)
                code = f"code of {src}" if src else "this checkout's code"
                if "error" in r:
                    print(f"{mode} ({code}): exit {r['exit']}, no recorder summary: {r['error']}")
                    continue
                received = sum(c.get("received", 0) for c in r["topics"].values())
                cpu = (f"recorder CPU {r['cpu_s']:.1f} s over {r['life_s']:.1f} s = "
                       f"{100 * r['cpu_s'] / r['life_s']:.0f} % of a core, {received / r['life_s']:.0f} msg/s, "
                       f"peak RSS {r['rss_mb']:.0f} MB"
                       if r["cpu_s"] is not None and r["life_s"] else "recorder CPU not measured")
                print(f"{mode} {args.rate:g} Hz, {args.duration:g} s ({code}): testbed exit {r['exit']}, plant "
                      f"samples {r['samples']}, received {received}, lost in all {r['lost']}; {cpu}")
                for topic, c in sorted(r["topics"].items()):
                    print(f"  {topic:40s} received {c.get('received', 0):7d}  lost {c.get('lost', 0):5d} "
                          f"(gaps {c.get('gaps', 0)}, before start {c.get('before_start', 0)})", flush=True)


if __name__ == "__main__":
    main()
