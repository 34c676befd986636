"""Benchmark: wall time and iterations of the gamma1 = 10 hybrid design of lu-skelton-5story to reach the
paper's energy (0.3729), accelerated vs the plain iteration of the paper.

Target (issue 2): under 30 s on a 2-core machine. Run: ``.venv/bin/python benchmarks/bench_hybrid_design.py``
(``--plain-iterations N`` also times N plain iterations for comparison; 0 skips them).
"""

from __future__ import annotations

import argparse
import time

from hybrid_common.model import load_model
from hybrid_design.hybrid import design_hybrid

PAPER_ENERGY = 0.3729


def run(accelerate: bool, max_iter: int) -> dict:
    model = load_model("lu-skelton-5story")
    t0 = time.perf_counter()
    reached: dict = {}

    def progress(e: dict) -> None:
        if not reached and e["energy_true"] <= PAPER_ENERGY:
            reached.update(iteration=e["iteration"], wall_s=time.perf_counter() - t0)

    r = design_hybrid(model, 10.0, accelerate=accelerate, max_iter=max_iter, progress=progress)
    return {"reached": reached, "iterations": r.iterations, "wall_s": r.wall_s,
            "energy_true": r.verification.energy_true, "energy_bound": r.energy_bound, "converged": r.converged}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--plain-iterations", type=int, default=10)
    args = ap.parse_args()
    acc = run(True, 200)
    print(f"accelerated: reached energy <= {PAPER_ENERGY} at iteration {acc['reached'].get('iteration')} "
          f"after {acc['reached'].get('wall_s', float('nan')):.1f} s; converged={acc['converged']} after "
          f"{acc['iterations']} iterations, {acc['wall_s']:.1f} s, energy {acc['energy_true']:.4f} "
          f"(bound {acc['energy_bound']:.4f})")
    if args.plain_iterations > 0:
        plain = run(False, args.plain_iterations)
        per_it = plain["wall_s"] / plain["iterations"]
        print(f"plain: {plain['iterations']} iterations in {plain['wall_s']:.1f} s ({per_it:.2f} s/iteration), "
              f"energy {plain['energy_true']:.4f} -- paper's energy "
              f"{'reached' if plain['reached'] else 'not reached'}")


if __name__ == "__main__":
    main()
