"""Benchmark (issue 16 targets): the lab design on the testbed as it is, and what the evaluation plant costs.

1. The hybrid design of ``lab-5story-si`` (``gamma1`` 5, the lab config's) and, for comparison, its passive part
   and the active design at the same ``gamma1``, evaluated with :func:`hybrid_testbed.evaluation.evaluate` on the
   design model and on ``lab-5story-si-table`` (``hybrid-evaluate --evaluation-model``) under El Centro and Loma
   Prieta scaled to ``--pga-g`` (0.15 g, the lab config's level).  Printed per record and design: ``J1`` (peak
   drift ratio over the uncontrolled building) on each model, the share of the designed peak-drift reduction that
   survives (target for the hybrid design: >= 80 %), stability, saturation; and the design's margins line.
2. Plant CPU of a free-running 1 kHz run (``hybrid-testbed lab-5story-si --no-lockstep --sample-rate 1000``) with
   the ideal plant and with ``--evaluation-model lab-5story-si-table``, side by side for each plant
   (``plant_cpu_percent`` counted by the plant itself; target: the evaluation model costs <= 1.5x), with the
   on-time fraction and safe holds of each run.

Usage: ``.venv/bin/python benchmarks/bench_evaluation_model.py [--duration 0] [--cpu-duration 20]
[--plants sim bridge]``.  Prints figures; not a test (no timing is asserted).  Machine load from other processes
shows up in the CPU figures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hybrid_common.constants import G_STD
from hybrid_common.design_io import save_design
from hybrid_common.model import load_model
from hybrid_design.engine import design_active
from hybrid_design.hybrid import design_hybrid
from hybrid_design.margins import design_margins, margins_line
from hybrid_design.report import summary_dict
from hybrid_testbed.eval_config import DesignSpec, EvalConfig, zero_controller
from hybrid_testbed.evaluation import evaluate
from structure_sim.ground_motion import load_record

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from ros_harness import BIN, claim_domain, ros_env  # noqa: E402

MODEL, TABLE, GAMMA1, RATE = "lab-5story-si", "lab-5story-si-table", 5.0, 500.0
RECORDS = ("el_centro", "loma_prieta")
TARGET_KEPT = 0.80


def reduction_kept(designs: list[DesignSpec], pga_g: float, duration: float) -> None:
    model = load_model(MODEL)
    print(f"{MODEL} designs on {TABLE} at {RATE:g} Hz, records scaled to {pga_g:g} g"
          f"{f', first {duration:g} s' if duration else ', whole records'}")
    print(f"{'record':12s} {'design':8s} {'J1 design':>9s} {'J1 table':>9s} {'kept':>7s} {'target':>6s} "
          f"{'stable':>6s} {'sat':>6s} {'wall s':>7s}")
    for record in RECORDS:
        scale = pga_g * G_STD / load_record(record).pga
        cfg = EvalConfig(records=(record,), scales=(scale,), sample_rate=RATE, duration=duration,
                         evaluation_model=TABLE)
        t0 = time.perf_counter()
        ev = evaluate(model, designs, cfg, scheduler="serial")
        wall = time.perf_counter() - t0
        for row in ev.evaluation_table:
            kept = row["drift_reduction_kept"]
            ok = "ok" if row["design"] != "hybrid" or kept >= TARGET_KEPT else "MISSED"
            print(f"{record:12s} {row['design']:8s} {row['J1_design']:9.4f} {row['J1']:9.4f} {100 * kept:6.1f}% "
                  f"{ok if row['design'] == 'hybrid' else '':>6s} {'yes' if row['stable'] else 'NO':>6s} "
                  f"{row['saturated_fraction']:6.3f} {wall:7.1f}", flush=True)


def testbed_run(design: Path, plant: str, evaluation: bool, duration: float, tmp: Path, domain: int) -> dict:
    out = tmp / f"{plant}_{'table' if evaluation else 'ideal'}"
    cmd = [str(BIN / "hybrid-testbed"), MODEL, "--design", str(design), "--plant", plant, "--no-lockstep",
           "--sample-rate", "1000", "--duration", f"{duration:g}", "--json", "--out", str(out), "--quiet"]
    if evaluation:
        cmd += ["--evaluation-model", TABLE]
    p = subprocess.run(cmd, env=ros_env(tmp, domain), capture_output=True, text=True, timeout=120 + 10 * duration)
    try:
        summary = json.loads(p.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"exit": p.returncode, "error": p.stderr.strip().splitlines()[-3:]}
    run = summary.get("run", {})
    return {"exit": p.returncode, "rt": run.get("realtime") or {}, "ran": (run.get("evaluation_model") or {}),
            "drift": (summary.get("rows", {}).get("hybrid") or {}).get("peak_drift")}


def _f(v: object, fmt: str) -> str:
    return "?" if v is None else format(v, fmt)


def plant_cpu(design: Path, plants: list[str], duration: float) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench-evaluation-model-"))
    claim = claim_domain()
    print(f"\nplant CPU of a free-running 1 kHz run, {duration:g} s of El Centro (0.15 g), ideal plant vs {TABLE}")
    print(f"{'plant':7s} {'model':20s} {'exit':>4s} {'plant CPU':>9s} {'ratio':>6s} {'on time':>9s} {'holds':>5s} "
          f"{'peak drift':>11s}")
    for plant in plants:
        ideal = None
        for evaluation in (False, True):
            r = testbed_run(design, plant, evaluation, duration, tmp, claim.id)
            label = r.get("ran", {}).get("evaluation_model", "?") if evaluation else "design model"
            if "error" in r:
                print(f"{plant:7s} {label:20s} {r['exit']:4d} failed: {r['error']}")
                continue
            cpu = r["rt"].get("plant_cpu_percent")
            if not evaluation:
                ideal = cpu
            ratio = None if not evaluation or not ideal or cpu is None else cpu / ideal
            frac = r["rt"].get("on_time_fraction")
            print(f"{plant:7s} {label:20s} {r['exit']:4d} {_f(cpu, '8.1f')}% {_f(ratio, '6.2f')} "
                  f"{_f(None if frac is None else 100 * frac, '8.3f')}% {_f(r['rt'].get('safe_hold_episodes'), '5d')} "
                  f"{_f(r['drift'], '11.4g')}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pga-g", type=float, default=0.15, help="peak ground acceleration of the records (g)")
    ap.add_argument("--duration", type=float, default=0.0, help="s of each record for part 1 (0 = whole records)")
    ap.add_argument("--cpu-duration", type=float, default=20.0, help="s of the free-running runs of part 2")
    ap.add_argument("--plants", nargs="*", default=["sim", "bridge"], choices=["sim", "bridge"])
    ap.add_argument("--no-cpu", action="store_true", help="skip part 2 (the ROS runs)")
    ap.add_argument("--no-reduction", action="store_true", help="skip part 1 (the offline evaluation)")
    args = ap.parse_args()
    model = load_model(MODEL)
    t0 = time.perf_counter()
    h = design_hybrid(model, GAMMA1)
    a = design_active(model, GAMMA1)
    print(f"designs in {time.perf_counter() - t0:.1f} s; hybrid p {model.p_to_dict(h.p)}")
    margins = design_margins(model, h.p, h.controller, h.gamma1, RATE)
    print(f"hybrid {margins_line(margins)}")
    designs = [DesignSpec("hybrid", h.p, h.controller), DesignSpec("passive", h.p, zero_controller(model)),
               DesignSpec("active", a.p, a.controller)]
    if not args.no_reduction:
        reduction_kept(designs, args.pga_g, args.duration)
    if not args.no_cpu:
        path = Path(tempfile.mkdtemp(prefix="bench-evaluation-design-")) / "hybrid.yaml"
        summary = summary_dict(h)
        summary["margins"] = margins
        save_design(path, summary, model, h.history)
        plant_cpu(path, args.plants, args.cpu_duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
