"""Benchmark: the design engine on generated 5-, 10-, 12-, 15- and 20-story SI buildings (issues 10 and 20).

Buildings from :func:`hybrid_design.buildings.si_building` (issue 10's description: masses 2.2-3.2e5 kg, story
stiffness 4.0-1.6e8 N/m, 2 % damping, a stiffness and a damper device on every story, all displacements and every
other velocity measured, z1 = drifts (x100) and accelerations, control weight 1e-6); ``gamma1`` = 0.6 x the bare
building's ``||T1||inf`` unless given.  Each (size, mode) runs in its own process; printed per run: the order of
the synthesis (full, or ``r`` modes) and the orders tried, SDP solves, time per SDP (wall / solves), iterations,
wall time, peak resident memory of the process (VmHWM), the bound, the true energy and ``||T1||inf`` on the full
model, and why the order was chosen (``default_full``, ``given``, ``converged``, ``budget``, ``all_modes``).

Run: ``.venv/bin/python benchmarks/bench_design_scaling.py --sizes 5 10 12 15 20 --modes active hybrid``
(``--reduced-order default``: the engine's rule, full order where the full-order Step A is estimated within
``order_budget``, the automatic order above; ``auto``, ``full`` or a number of modes force one; the full order
runs side by side where it finishes: active up to ``--full-up-to`` stories, hybrid at 5).  Printed also: the
orders the automatic choice tried and why it stopped.
Targets (issue 20, 2 shared cores): 12- and 20-story hybrid with the automatic order each < 60 s, the certified
bound within 1 % of the best order tried, verified on the full model.

Measured 2026-12-24 on this 2-core machine (load average 8-9 from other sessions), default order, after the signal
compression and the other changes of issue 20 item 2 (docs/method.md section 11)::

    stories mode   order   tried gamma1 SDPs s/SDP iter wall s MiB bound      energy     hinf  reason, stop
    5       active full    -     33.01  1    2.01  1    2.0    154 0.026053   0.015688   32.3  default_full
    5       active full    -     33.01  1    2.86  1    2.9    154 0.026053   0.015688   32.3  given
    5       hybrid full    -     33.01  14   2.41  13   33.7   156 1.05e-09   6.3036e-11 32.2  default_full, solver_acc.
    5       hybrid full    -     33.01  14   0.75  13   10.5   154 1.05e-09   6.3036e-11 32.2  given, solver_accuracy
    10      active 3 modes 2,3   49.76  2    0.17  1    0.3    142 0.026666   0.01608    48.69 converged
    10      active full    -     49.76  1    24.74 1    24.7   387 0.02668    0.016076   48.69 given
    10      hybrid 3 modes 2,3   49.76  11   0.37  10   4.0    143 3.2673e-10 1.9823e-10 48.6  converged, no_descent
    12      active 3 modes 2,3   56.92  2    0.40  1    0.8    141 0.02733    0.016483   55.7  converged
    12      hybrid 3 modes 2,3   56.92  12   0.38  11   4.5    143 9.1802e-12 5.9942e-12 54.41 converged, no_descent
    15      active 3 modes 2,3   68.24  2    0.82  1    1.6    142 0.027772   0.016754   66.77 converged
    15      hybrid 3 modes 2,3   68.24  13   0.45  12   5.8    143 5.6757e-12 4.7725e-12 64.32 converged, no_descent
    20      active 3 modes 2,3   88.35  2    0.40  1    0.8    143 0.02722    0.016428   86.45 converged
    20      hybrid 3 modes 2,3   88.35  16   0.64  14   10.3   146 5.536e-11  5.0597e-11 81.46 converged, solver_acc.

(MiB: peak resident memory; the two 5-story hybrid runs are the same design, 3x apart from the load alone).  The
full-order Step A of 12, 15, 20 stories is estimated at 53 s, 3.3 min, 18 min (4.5 GiB): not started.

Measured 2026-12-16 on this 2-core machine (load average 2-4 from other sessions), after the Riccati certificate of
:mod:`hybrid_design.reduction` replaced the full-model analysis SDP:

    stories mode   order    gamma1 SDPs s/SDP iter  wall s peak MiB est MiB  bound     energy    hinf
    5       active full     33.01  1    0.45  1     0.4    165      36       0.026053  0.015688  32.3
    5       hybrid full     33.01  15   0.48  14    7.2    165      36       6.59e-10  3.96e-11  32.08
    10      active 4 modes  49.76  2    0.26  1     0.5    171      50       0.026666  0.01608   48.69
    10      hybrid 4 modes  49.76  20   0.38  10    7.6    174      50       1.92e-11  1.17e-11  48.61
    15      active 6 modes  68.24  2    1.13  1     2.3    252      183      0.027772  0.016753  66.77
    15      hybrid 6 modes  68.24  32   1.40  15    44.7   261      183      1.46e-11  1.06e-11  64.51
    20      active 6 modes  88.35  2    3.51  1     7.0    324      329      0.02722   0.016427  86.45
    20      hybrid 6 modes  88.35  26   3.53  13    91.7   323      329      1.84e-11  1.27e-11  82.02

Full order at 10 stories (load average ~10): active 16 s (one SDP, 22 interior-point iterations), hybrid 700 s
(19 iterations, 40 SDPs).  With the earlier analysis SDP (before the Riccati certificate, load 7-13): 15 stories
active 55.6 s, hybrid timed out at 1500 s; 20 stories active 63.8 s.  "SDPs" counts Step A solves and
certificates; "est" is the largest SDP's estimate, the peak includes the ~135 MiB of the interpreter and
libraries.  At gamma1 = 0.6 x the bare norm these buildings reach an (almost) passive design.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time


def _hwm_bytes() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) * 1024.0
    return float("nan")


def one(stories: int, mode: str, order: str, gamma1: float | None) -> dict:
    """One design in this process (``order``: ``default``, ``auto``, ``full`` or a number of modes); returns the
    measured figures."""
    import numpy as np
    from hybrid_common.model import model_from_dict
    from hybrid_common.plant import build_plant
    from hybrid_design.buildings import si_building
    from hybrid_design.engine import design_active
    from hybrid_design.hybrid import design_hybrid
    from hybrid_design.passive import passive_hinf

    model = model_from_dict(si_building(stories))
    if gamma1 is None:
        gamma1 = float(f"{0.6 * passive_hinf(build_plant(model), np.zeros(len(model.devices))):.4g}")
    red = None if order == "default" else order
    t0 = time.perf_counter()
    if mode == "active":
        r = design_active(model, gamma1, reduced_order=red)
        solves = 1
    else:
        r = design_hybrid(model, gamma1, reduced_order=red)
        solves = int(r.extra["sdp_solves"])
    wall = time.perf_counter() - t0
    v = r.verification
    rep = r.extra["reduced_order"]
    tried = rep.get("tried", [])
    solves += max(0, len(tried) - 1)  # the automatic choice's other orders
    chosen = rep["chosen"]
    best_tried = min((t["bound"] for t in tried if t["bound"] is not None), default=None)
    out = {"stories": stories, "mode": mode, "order": "full" if chosen == "full" else f"{chosen} modes",
           "tried": [t["R"] for t in tried], "reason": rep["reason"], "gamma1": gamma1,
           "sdp_solves": solves, "s_per_sdp": wall / solves, "iterations": r.iterations, "wall_s": wall,
           "peak_rss_mib": _hwm_bytes() / 2**20, "estimate_mib": r.extra["sdp_size"]["memory_bytes"] / 2**20,
           "energy_bound": r.energy_bound, "energy_true": v.energy_true, "hinf_true": v.hinf_true,
           "verified": v.ok, "start_bound": rep.get("certified_bound"), "best_tried_bound": best_tried}
    if mode == "hybrid":
        g = r.extra["hybrid_gain"]
        out.update(stop_reason=r.extra["stop_reason"], bound_reduction=g["bound_reduction"],
                   energy_reduction=g["energy_reduction"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 12, 15, 20])
    ap.add_argument("--modes", nargs="+", choices=("active", "hybrid"), default=["active", "hybrid"])
    ap.add_argument("--reduced-order", default="default",
                    help="'default' (the engine's rule), 'auto', 'full' or a number of modes")
    ap.add_argument("--full-up-to", type=int, default=10, metavar="STORIES",
                    help="also run the full order side by side (active up to this many stories, hybrid up to 5)")
    ap.add_argument("--gamma1", type=float, default=None, help="default: 0.6 x the bare ||T1||inf")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per run, seconds")
    ap.add_argument("--one", nargs=4, metavar=("STORIES", "MODE", "ORDER", "GAMMA1"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        s, mode, order, g = args.one
        print(json.dumps(one(int(s), mode, order, None if g == "none" else float(g))))
        return
    print(f"{'stories':>7} {'mode':>6} {'order':>8} {'tried':>10} {'gamma1':>7} {'SDPs':>5} {'s/SDP':>7} "
          f"{'iter':>5} {'wall s':>8} {'peak MiB':>9} {'bound':>11} {'energy':>11} {'hinf':>7}  reason/gain/stop")
    for n in args.sizes:
        for mode in args.modes:
            orders = [args.reduced_order]
            if args.reduced_order != "full" and (n <= 5 if mode == "hybrid" else n <= args.full_up_to):
                orders.append("full")
            for order in orders:
                _run(n, mode, order, args)


def _run(n: int, mode: str, order: str, args: argparse.Namespace) -> None:
    cmd = [sys.executable, __file__, "--one", str(n), mode, order, "none" if args.gamma1 is None else str(args.gamma1)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
    except subprocess.TimeoutExpired:
        print(f"{n:>7} {mode:>6} {order:>8}  timed out after {args.timeout:.0f} s", flush=True)
        return
    if p.returncode != 0:
        print(f"{n:>7} {mode:>6} {order:>8}  failed (exit {p.returncode}): {p.stderr.strip().splitlines()[-1:]}",
              flush=True)
        return
    r = json.loads(p.stdout.strip().splitlines()[-1])
    tail = f"  {r['reason']}"
    if mode == "hybrid":
        tail += (f", bound -{100 * r['bound_reduction']:.1f} %, energy -{100 * r['energy_reduction']:.1f} %, "
                 f"{r['stop_reason']}")
    if not r["verified"]:
        tail += ", NOT VERIFIED"
    tried = ",".join(str(t) for t in r["tried"]) or "-"
    print(f"{n:>7} {mode:>6} {r['order']:>8} {tried:>10} {r['gamma1']:>7.4g} {r['sdp_solves']:>5} "
          f"{r['s_per_sdp']:>7.2f} {r['iterations']:>5} {r['wall_s']:>8.1f} {r['peak_rss_mib']:>9.0f} "
          f"{r['energy_bound']:>11.5g} {r['energy_true']:>11.5g} {r['hinf_true']:>7.4g}{tail}", flush=True)


if __name__ == "__main__":
    main()
