"""Benchmark: the evaluation over >= 100 independent cases, serial vs a Dask LocalCluster (processes).

    python benchmarks/bench_evaluation.py                      # lu-skelton-5story, 108 cases, 50 Hz, whole records
    python benchmarks/bench_evaluation.py --model lab-5story-si --sample-rate 500 --duration 20 --scales 1 20 40

Designs: the uncontrolled building, a passive design (fixed p, K = 0), the active design (Step A at p = 0,
``--gamma1``) and, with ``--hybrid``, the hybrid design at the same gamma1.  Prints wall times and checks that
both runs give bit-identical numbers.
"""

from __future__ import annotations

import argparse
import os
import time
from functools import partial

import numpy as np
from hybrid_common.blas_threads import call_with_numeric_blas_threads
from hybrid_common.model import load_model
from hybrid_design.engine import design_active
from hybrid_design.hybrid import design_hybrid
from hybrid_testbed.eval_config import DesignSpec, EvalConfig, zero_controller
from hybrid_testbed.eval_jobs import make_jobs, run_case, run_jobs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="lu-skelton-5story")
    ap.add_argument("--gamma1", type=float, default=None, help="default 10 (normalised) / 146 (SI)")
    ap.add_argument("--hybrid", action="store_true", help="also the hybrid design (a design_hybrid run first)")
    ap.add_argument("--sample-rate", type=float, default=50.0)
    ap.add_argument("--duration", type=float, default=0.0, help="s of each record after time scaling (0 = all)")
    ap.add_argument("--scales", type=float, nargs="+", default=[0.5, 1.0, 1.5])
    ap.add_argument("--perturbations", type=int, default=3)
    ap.add_argument("--workers", type=int, default=None, help="local cluster workers (default: cores)")
    args = ap.parse_args()

    model = load_model(args.model)
    g = args.gamma1 or (10.0 if model.units == "normalised" else 146.0)
    t0 = time.perf_counter()
    a = design_active(model, g)
    p = 0.5 * model.p_upper
    designs = [DesignSpec("passive", p, zero_controller(model)), DesignSpec("active", a.p, a.controller)]
    if args.hybrid:
        h = design_hybrid(model, g)
        designs.append(DesignSpec("hybrid", h.p, h.controller))
    t_design = time.perf_counter() - t0
    cfg = EvalConfig(scales=tuple(args.scales), sample_rate=args.sample_rate, duration=args.duration,
                     perturbations=args.perturbations).validate()
    jobs = make_jobs(model, designs, cfg)
    n_samples = None
    print(f"{model.name}: {len(jobs)} cases ({len(designs)} designs + uncontrolled, {len(cfg.records)} records x "
          f"{len(cfg.scales)} scales, {cfg.perturbations} perturbations), {cfg.sample_rate:g} Hz; designs in "
          f"{t_design:.1f} s; {os.cpu_count()} cores")

    t = time.perf_counter()
    serial = run_jobs(jobs, "serial")
    t_serial = time.perf_counter() - t
    n_samples = sum(r["n_samples"] for r in serial)
    paths = {r["path"] for r in serial}
    print(f"serial:             {t_serial:7.2f} s  ({n_samples} samples, {1e6 * t_serial / n_samples:.2f} us/sample, "
          f"paths {sorted(paths)})")

    t = time.perf_counter()
    from dask.distributed import Client, LocalCluster

    workers = args.workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    t_start = time.perf_counter() - t
    try:
        t = time.perf_counter()
        # as run_jobs maps it: each case under the one BLAS thread count
        futures = client.map(partial(call_with_numeric_blas_threads, run_case), jobs, pure=False)
        dask = client.gather(futures)
        t_dask = time.perf_counter() - t
    finally:
        client.close()
        cluster.close()
    print(f"dask LocalCluster:  {t_dask:7.2f} s  ({workers} worker processes; cluster start {t_start:.2f} s, "
          f"speed-up {t_serial / t_dask:.2f}x, {t_serial / (t_dask + t_start):.2f}x with start-up)")
    same = all({k: v for k, v in s.items() if k != "wall_s"} == {k: v for k, v in d.items() if k != "wall_s"}
               for s, d in zip(serial, dask))
    print(f"bit-identical results: {same}")
    worst = max(r["drift_ratio_peak"] for r in serial if r["design"] == "active")
    print(f"(active design worst peak drift ratio {worst:.6g}; per-case wall "
          f"{np.median([r['wall_s'] for r in serial]) * 1e3:.1f} ms median)")


if __name__ == "__main__":
    main()
