"""Benchmark (issue 9 targets): the free-running testbed at testbed rates, against the lock-step run.

For each plant (``sim``, ``bridge``) runs ``hybrid-testbed lab-5story-si --plant P --sample-rate R --duration D
--json`` three times — lock-step (the exact sampled closed loop), ``--no-lockstep`` as it runs by default (the
plant interface and the controller composed in one process, ``hybrid-control-host``) and ``--no-lockstep
--no-composition`` (separate processes, the hot path a DDS round trip: how it ran before composition) — and
prints side by side: the real-time accounting counted on the
plant side (on-time fraction, late/missing commands, largest command age, safe-hold episodes), the controller's
own latency and CPU, the plant's CPU and real-time factor, whether the plant's record is complete, and the
hybrid peak drift of each run with the difference of the free-running one from the lock-step one.

Targets: on-time fraction >= 0.999, 0 safe holds, a complete record, peak drift within 5 % of lock-step;
controller latency p99 <= 150 us and CPU <= 30 % of a core at 1 kHz.

Usage: ``.venv/bin/python benchmarks/bench_free_running.py [--plants sim bridge] [--rate 1000] [--duration 60]``.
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

#: The runs of each plant: (label, lock-step, composition or None for the default).
MODES = (("lockstep", True, None), ("composed", False, None), ("separate", False, False))


def run(plant: str, rate: float, duration: float, lockstep: bool, composition: bool | None, tmp: Path,
        domain: int) -> dict:
    out = tmp / f"{plant}_{'lockstep' if lockstep else 'free'}_{composition}"
    cmd = [str(BIN / "hybrid-testbed"), "lab-5story-si", "--plant", plant, "--sample-rate", f"{rate:g}",
           "--duration", f"{duration:g}", "--json", "--out", str(out)]
    if not lockstep:
        cmd.append("--no-lockstep")
    if composition is not None:
        cmd.append("--composition" if composition else "--no-composition")
    p = subprocess.run(cmd, env=ros_env(tmp, domain), capture_output=True, text=True, timeout=60 + 20 * duration)
    try:
        summary = json.loads(p.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"exit": p.returncode, "error": p.stderr.strip().splitlines()[-3:]}
    run_s = summary.get("run", {})
    hybrid = summary.get("rows", {}).get("hybrid", {})
    drift = hybrid.get("peak_drift")
    timing = {}
    if plant == "bridge":  # the DAQ's own view: round trip sensor frame out -> actuator frame back
        try:
            timing = json.loads((out / "logs" / "fake_daq.summary.json").read_text()).get("timing") or {}
        except (OSError, ValueError):
            timing = {}
    return {"exit": p.returncode, "rt": run_s.get("realtime") or {}, "drift": drift,
            "complete": run_s.get("complete"), "recorded": run_s.get("recorded_samples"),
            "rtt": timing.get("round_trip_us") or {}}


def _f(v: object, fmt: str) -> str:
    return "?" if v is None else format(v, fmt)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plants", nargs="*", default=["sim", "bridge"], choices=["sim", "bridge"])
    ap.add_argument("--rate", type=float, default=1000.0, help="sample rate (Hz)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of El Centro")
    ap.add_argument("--modes", nargs="*", default=[m[0] for m in MODES], choices=[m[0] for m in MODES])
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-free-"))
    claim = claim_domain()
    print(f"lab-5story-si at {args.rate:g} Hz, {args.duration:g} s of El Centro")
    print(f"{'plant':7s} {'mode':9s} {'exit':>4s} {'complete':>8s} {'on time':>9s} {'late':>6s} {'missing':>7s} "
          f"{'max age':>7s} {'holds':>5s} {'ctrl p50/p99/max us':>20s} {'ctrl CPU':>8s} {'plant CPU':>9s} "
          f"{'plant RTF':>9s} {'peak drift':>11s} {'vs lock-step':>12s} {'DAQ RTT p50/p99/p99.9 us':>24s}")
    for plant in args.plants:
        ref = None
        for label, lockstep, composition in MODES:
            if label not in args.modes:
                continue
            r = run(plant, args.rate, args.duration, lockstep, composition, tmp, claim.id)
            if "error" in r:
                print(f"{plant:7s} {label:9s} {r['exit']:4d} failed: {r['error']}")
                continue
            rt, lat = r["rt"], r["rt"].get("controller_latency_us") or {}
            if lockstep:
                ref = r["drift"]
            rel = (None if ref in (None, 0) or r["drift"] is None or lockstep
                   else 100.0 * (r["drift"] - ref) / abs(ref))
            frac = rt.get("on_time_fraction")
            rtt = r["rtt"]
            print(f"{plant:7s} {label:9s} {r['exit']:4d} {str(r['complete']):>8s} "
                  f"{_f(None if frac is None else 100 * frac, '8.3f')}% {_f(rt.get('commands_late'), '6d')} "
                  f"{_f(rt.get('commands_missing'), '7d')} {_f(rt.get('max_command_age_samples'), '7d')} "
                  f"{_f(rt.get('safe_hold_episodes'), '5d')} "
                  f"{_f(lat.get('p50'), '.0f'):>6s}/{_f(lat.get('p99'), '.0f')}/{_f(lat.get('max'), '.0f'):<6s} "
                  f"{_f(rt.get('controller_cpu_percent'), '7.1f')}% {_f(rt.get('plant_cpu_percent'), '8.1f')}% "
                  f"{_f(rt.get('plant_real_time_factor'), '9.3f')} {_f(r['drift'], '11.4g')} "
                  f"{_f(rel, '+11.2f')}% "
                  f"{_f(rtt.get('p50'), '.0f'):>8s}/{_f(rtt.get('p99'), '.0f')}/{_f(rtt.get('p999'), '.0f')}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
