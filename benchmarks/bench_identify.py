"""Benchmark: ``hybrid-identify``'s accuracy and time on the issue-17 targets.

A 5-story lab building (lab-5story-si) whose story stiffness is perturbed from the nominal by up to 15 % and its
damping by up to 50 %, 60 s of band-limited white-noise ground excitation at 500 Hz, 2 % RMS sensor noise on the
displacements and velocities; the record is simulated independently (scipy ``lsim``,
tests/identification_synthetic.py).  Targets: story stiffness within 0.5 %, story damping within 5 %, natural
frequencies within 0.2 % of the truth, under 30 s.  Prints the errors, the reported uncertainties and the time of
the output-error fit (with ``--bootstrap`` refits) and of the subspace cross-check.

``--design hybrid|active`` then makes a design at ``--gamma1`` from the nominal and from the identified model and
checks each on the TRUE building independently (closed loop and ``||T1||inf`` from tests/independent.py): the
one from the identified model should meet ``gamma1``, the nominal one may not.  Usage:
``python benchmarks/bench_identify.py [--seconds 60] [--rate 500] [--bootstrap 10] [--seed 3] [--design hybrid]
[--gamma1 10]``.  Not a test.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the independent synthetic record
from identification_synthetic import MODEL, synthetic_record, true_frequencies, true_system  # noqa: E402
from independent import peak_gain, shear_building_loop  # noqa: E402


def check_designs(nominal, identified, truth, mode: str, gamma1: float) -> None:  # noqa: ANN001
    """Design at ``gamma1`` from ``nominal`` and from ``identified``; each checked on ``truth`` (independently)."""
    from hybrid_design.engine import design_active
    from hybrid_design.hybrid import design_hybrid

    for label, model in (("nominal", nominal), ("identified", identified)):
        t0 = time.perf_counter()
        if mode == "active":
            res = design_active(model, gamma1)
        else:
            res = design_hybrid(model, gamma1, None, solver="CLARABEL", max_iter=200, accelerate=True, progress=None)
        A, B, C, D = shear_building_loop(truth, res.p, res.controller)
        stable = bool(np.max(np.linalg.eigvals(A).real) < 0)
        gain = peak_gain(A, B, C, D) if stable else float("inf")
        ok = stable and gain <= gamma1 * (1 + 1e-6)
        print(f"{mode} design from the {label:10s} model: ||T1||inf on the true building {gain:.5g} "
              f"(gamma1 {gamma1:g}) {'meets' if ok else 'MISSES'}; design {time.perf_counter() - t0:.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=500.0, help="sample rate (Hz)")
    ap.add_argument("--bootstrap", type=int, default=10)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--design", choices=("none", "active", "hybrid"), default="hybrid",
                    help="check designs from the nominal and identified models on the true building")
    ap.add_argument("--gamma1", type=float, default=10.0)
    args = ap.parse_args()

    from hybrid_common.model import load_model
    from hybrid_testbed.identification_model import mac, model_modes, model_with
    from hybrid_testbed.identification_record import record_from_arrays
    from hybrid_testbed.output_error import fit_output_error
    from hybrid_testbed.subspace import identify_subspace

    nominal = load_model(MODEL)
    rng = np.random.default_rng(args.seed)
    k_f = 1.0 + rng.uniform(-0.15, 0.15, nominal.n_floors)
    d_f = 1.0 + rng.uniform(-0.5, 0.5, nominal.n_floors)
    data = synthetic_record(args.seconds, args.rate, seed=args.seed, k_factors=k_f, d_factors=d_f)
    rec = record_from_arrays(data, nominal)
    truth = np.concatenate([np.array(nominal.story_stiffness) * k_f, np.array(nominal.story_damping) * d_f])
    f_true, _ = true_frequencies(true_system(nominal, k_f, d_f)[0])

    t0 = time.perf_counter()
    fit = fit_output_error(nominal, rec, ("stiffness", "damping"), bootstrap=args.bootstrap, seed=args.seed)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    sub = identify_subspace(rec, 2 * nominal.n_floors, 1.5 * model_modes(fit.model).frequencies_hz.max())
    t_sub = time.perf_counter() - t0

    err = fit.values / truth - 1.0
    print(f"record: {rec.n_samples} samples at {args.rate:g} Hz ({args.seconds:g} s), 2 % noise on q, qdot; "
          f"truth/nominal stiffness {np.round(k_f, 3).tolist()}, damping {np.round(d_f, 3).tolist()}")
    print(f"{'parameter':20s} {'error %':>9s} {'sigma %':>9s} {'boot %':>9s} {'z':>6s}")
    boot = fit.sigma_bootstrap if fit.sigma_bootstrap is not None else np.full(err.size, np.nan)
    for j, name in enumerate(fit.names):
        print(f"{name:20s} {100 * err[j]:+9.4f} {100 * fit.sigma[j] / truth[j]:9.4f} "
              f"{100 * boot[j] / truth[j]:9.4f} {(fit.values[j] - truth[j]) / fit.sigma[j]:+6.2f}")
    f_fit = model_modes(fit.model).frequencies_hz
    f_err = f_fit / f_true - 1.0
    s_err = sub.frequencies_hz / f_true - 1.0
    print("frequencies (Hz) true  : " + " ".join(f"{f:.4f}" for f in f_true))
    print("fitted error %         : " + " ".join(f"{100 * e:+.4f}" for e in f_err))
    print("subspace error %       : " + " ".join(f"{100 * e:+.4f}" for e in s_err))
    print("MAC subspace vs fitted : " + " ".join(f"{v:.4f}" for v in np.diag(mac(sub.shapes,
                                                                                  model_modes(fit.model).shapes))))
    print(f"held-out NRMSE max {max(fit.nrmse.values()):.4f} (nominal {max(fit.nrmse_nominal.values()):.4f}); "
          f"{fit.evaluations} responses; warnings: {fit.warnings or 'none'}")
    k_max, d_max = np.abs(err[:5]).max(), np.abs(err[5:]).max()
    total = t_fit + t_sub
    print(f"fit {t_fit:.2f} s (bootstrap {args.bootstrap}), subspace {t_sub:.2f} s, total {total:.2f} s")
    print(f"targets: stiffness {100 * k_max:.4f} % <= 0.5 % {'ok' if k_max <= 0.005 else 'MISSED'}; "
          f"damping {100 * d_max:.3f} % <= 5 % {'ok' if d_max <= 0.05 else 'MISSED'}; "
          f"frequencies {100 * np.abs(f_err).max():.4f} % <= 0.2 % "
          f"{'ok' if np.abs(f_err).max() <= 0.002 else 'MISSED'}; time {total:.1f} s <= 30 s "
          f"{'ok' if total <= 30 else 'MISSED'}")
    if args.design != "none":
        check_designs(nominal, fit.model, model_with(nominal, fit.parameters, truth), args.design, args.gamma1)


if __name__ == "__main__":
    main()
