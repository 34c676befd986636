"""``hybrid-design``: command-line front end of the design engine.

Exit codes: 0 design written; 2 bad input (the message names the field and allowed range); 3 ``gamma1``
cannot be met (below what any controller reaches, or -- passive mode -- control is required); 4 solver or
verification failure; 130 / 143 interrupted by SIGINT / SIGTERM (the table: ``hybrid_common.errors.CONSOLE_SCRIPTS``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.constants import DEFAULT_MODEL
from hybrid_common.design_io import save_design
from hybrid_common.errors import ExitCode, run_tool
from hybrid_common.model import ModelError, load_model

from .engine_options import GAIN_THRESHOLD, MEMORY_LIMIT, ORDER_BUDGET, ORDER_TOL, REDUCED_ORDER, EngineOptionError
from .margins import design_margins, margins_line
from .order import DEFAULT_ORDER_BUDGET_S, DEFAULT_ORDER_TOL, check_order_options, check_passive_order
from .report import energy_per_input, summary_dict, write_ros_params
from .results import DesignError, InfeasibleGammaError, RedesignError, SynthesisError
from .sizing import parse_memory

MODES = ("active", "passive", "hybrid", "sweep")  # --mode

#: The flag that sets each engine option (:mod:`hybrid_design.engine_options`); errors name the flags.
OPTION_FLAGS = {MEMORY_LIMIT: "--memory-limit", REDUCED_ORDER: "--reduced-order", GAIN_THRESHOLD: "--gain-threshold",
                ORDER_TOL: "--order-tol", ORDER_BUDGET: "--order-budget"}


def _parse_p(items: list[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for it in items or []:
        if "=" not in it:
            raise ModelError(f"--p: expected NAME=VALUE (e.g. story_1.damping=0.1), got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise ModelError(f"--p {k}: value {v!r} is not a number") from None
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hybrid-design", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--model", default=DEFAULT_MODEL, help="built-in model name or YAML/JSON path")
    ap.add_argument("--gamma1", type=float, default=10.0, help="H-infinity limit on ||T1||inf (drift/accel)")
    ap.add_argument("--mode", choices=MODES, default="hybrid")
    ap.add_argument("--p", nargs="*", metavar="NAME=VALUE",
                    help="fixed p (active mode) or start p (hybrid); missing devices are 0")
    ap.add_argument("--out", type=Path, help="design file (YAML) to write; plots and a ROS params file go beside it")
    ap.add_argument("--json", action="store_true", help="print one machine-readable summary to stdout (on failure: "
                    "{\"error\": kind, \"message\": text, ...} with the error's fields)")
    ap.add_argument("--solver", default="CLARABEL", help="cvxpy SDP solver (CLARABEL, SCS)")
    ap.add_argument("--max-iter", type=int, default=200, help="hybrid: iteration limit")
    ap.add_argument("--no-accelerate", action="store_true", help="hybrid: the plain iteration of the paper")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--gammas", type=float, nargs="*", help="sweep: explicit gamma1 values")
    ap.add_argument("--points", type=int, default=8, help="sweep: number of gamma1 values")
    ap.add_argument("--workers", type=int, default=None, help="sweep: worker processes (default: all cores)")
    ap.add_argument("--scheduler", default="local",
                    help="sweep: 'local' (Dask LocalCluster), 'serial', or a Dask scheduler address")
    ap.add_argument(OPTION_FLAGS[MEMORY_LIMIT], default=None, metavar="SIZE",
                    help="largest memory one SDP may need, e.g. 8G or 500M (default: 50%% of available memory); a "
                         "larger problem is refused up front with its estimate (exit 2)")
    ap.add_argument(OPTION_FLAGS[GAIN_THRESHOLD], type=float, default=0.01,
                    help="hybrid: relative gain over the active design at the start p below which the summary says "
                         "hybrid gains nothing and the iteration stops as soon as it can tell (0: never stop early)")
    ap.add_argument(OPTION_FLAGS[REDUCED_ORDER], default=None, metavar="auto|full|R",
                    help="model order of the synthesis (active, hybrid, sweep): 'full'; R = the lowest R modes (close "
                         "pairs kept together), every design checked and its bound certified on the full model; "
                         "'auto' = add modes until the certified bound changes by less than --order-tol; not given: "
                         "'auto' when the full-order Step A is estimated over --order-budget, else 'full' "
                         "(docs/method.md section 11)")
    ap.add_argument(OPTION_FLAGS[ORDER_TOL], type=float, default=DEFAULT_ORDER_TOL, metavar="REL",
                    help="auto order: relative change of the certified bound between orders that stops adding modes; "
                         "also the modal/certified bound gap above which the summary warns")
    ap.add_argument(OPTION_FLAGS[ORDER_BUDGET], type=float, default=DEFAULT_ORDER_BUDGET_S, metavar="S",
                    help="estimated time of one SDP solve (s) above which an order does not fit: the full order is "
                         "not the default and auto adds no mode past it")
    ap.add_argument("--sample-rate", type=float, default=None, metavar="HZ",
                    help="rate the design's margins are computed at (default: the model's sample_rate, the rate the "
                         "testbed runs it at)")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return ap


def _log(quiet: bool):  # noqa: ANN202
    if quiet:
        return None
    from tqdm import tqdm

    return lambda msg: tqdm.write(f"hybrid-design: {msg}", file=sys.stderr)


def _eta(e: dict[str, Any]) -> str:
    eta = e.get("eta_s")
    if eta is None:
        return "  ETA ?" if e.get("kind") == "iterate" else ""
    return f"  ETA ~{eta:.0f}s"


def _progress(quiet: bool):  # noqa: ANN202
    if quiet:
        return None
    from tqdm import tqdm

    def show(e: dict[str, Any]) -> None:
        if "iteration" in e:
            p = " ".join(f"{k.split('.')[0].replace('story_', 's')}{k.split('.')[1][0]}={v:.4g}"
                         for k, v in e["p"].items())
            tqdm.write(f"it {e['iteration']:3d}  bound {e['energy_bound']:.6g}  energy {e['energy_true']:.6g}  "
                       f"hinf {e['hinf_true']:.5g}  step x{e['step_scale']:g}  {e['time_s']:.2f}s"
                       f"{_eta(e)}  p: {p}", file=sys.stderr)
        else:
            tqdm.write(f"gamma1 {e['gamma1']:.5g}: energy {e.get('energy_true', float('nan')):.6g}  "
                       f"({e.get('iterations', 0)} it, {e.get('wall_s', 0):.1f}s) {e.get('error', '')}",
                       file=sys.stderr)
    return show


def run(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    # the engines (cvxpy, scipy.optimize) imported here, after the model: --help and a bad model start without them
    import cvxpy as cp

    from .engine import design_active
    from .hybrid import design_hybrid
    from .passive import design_passive
    from .sweep import sweep_gamma1

    sdp_solvers = [s for s in ("CLARABEL", "SCS", "MOSEK", "CVXOPT", "COPT") if s in cp.installed_solvers()]
    if args.solver.upper() not in sdp_solvers:
        raise ModelError(f"--solver: {args.solver!r} is not an installed SDP solver; allowed: {sdp_solvers}")
    args.solver = args.solver.upper()
    if not np.isfinite(args.gamma1) or args.gamma1 <= 0:
        raise ModelError(f"--gamma1: must be a positive number, got {args.gamma1}")
    sample_rate = model.testbed_sample_rate if args.sample_rate is None else float(args.sample_rate)
    if not (np.isfinite(sample_rate) and 0 < sample_rate <= 1e5):
        raise ModelError(f"--sample-rate: must be in (0, 1e5] Hz, got {args.sample_rate}")
    p_given = model.p_from_dict(_parse_p(args.p)) if args.p else None
    progress = _progress(args.quiet)
    log = _log(args.quiet)
    memory_limit = None if args.memory_limit is None else parse_memory(args.memory_limit)
    if not np.isfinite(args.gain_threshold) or not 0 <= args.gain_threshold < 1:
        raise EngineOptionError(GAIN_THRESHOLD, f"must be in [0, 1), got {args.gain_threshold}")
    check_order_options(args.order_tol, args.order_budget)
    order = dict(reduced_order=args.reduced_order, order_tol=args.order_tol, order_budget=args.order_budget)
    if args.mode == "sweep":
        if args.points < 2:
            raise ModelError(f"--points: must be >= 2, got {args.points}")
        res = sweep_gamma1(model, args.gammas, args.points, args.workers, args.solver, args.max_iter, progress,
                           args.scheduler, memory_limit=memory_limit, log=log, sample_rate=sample_rate, **order)
        res.update({"model": model.name, "mode": "sweep", "units": model.units})
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            import yaml

            args.out.write_text(yaml.safe_dump(res, sort_keys=False))
            if not args.no_plots:
                from .plots import plot_tradeoff

                ok = [r for r in res["points"] if "error" not in r]
                plot_tradeoff(ok, args.out.with_name(args.out.stem + "_tradeoff.png"), res["gamma1_passive_min"])
        if args.json:
            print(json.dumps(res))
        return 0
    if args.mode == "active":
        result = design_active(model, args.gamma1, p_given, solver=args.solver, memory_limit=memory_limit, log=log,
                               **order)
    elif args.mode == "passive":
        check_passive_order(args.reduced_order)
        result = design_passive(model, args.gamma1)
    else:
        result = design_hybrid(model, args.gamma1, p_given, solver=args.solver, max_iter=args.max_iter,
                               accelerate=not args.no_accelerate, progress=progress, memory_limit=memory_limit,
                               log=log, gain_threshold=args.gain_threshold, **order)
    summary = summary_dict(result)
    summary["margins"] = design_margins(model, result.p, result.controller, result.gamma1, sample_rate)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        save_design(args.out, summary, model, result.history)
        write_ros_params(args.out.with_name(args.out.stem + ".params.yaml"), summary, args.out)
        if not args.no_plots:
            from .plots import plot_all

            plot_all(result, energy_per_input(result), args.out.with_name(args.out.stem))
    if args.json:
        print(json.dumps(summary))
    elif not args.quiet:
        print(f"{model.name} {result.mode} gamma1={result.gamma1:g}: energy bound {summary['energy_bound']:.6g}, "
              f"true energy {summary['energy_true']:.6g}, ||T1||inf {summary['hinf_true']:.6g}, "
              f"{summary['iterations']} iterations, {summary['wall_s']:.1f} s"
              + (f", stop: {summary['stop_reason']}" if "stop_reason" in summary else ""), file=sys.stderr)
        print(margins_line(summary["margins"]), file=sys.stderr)
    for note in summary.get("notes", []):
        print(f"hybrid-design: note: {note}", file=sys.stderr)
    if result.mode == "passive" and summary.get("control_required"):
        print(f"control is required: no passive design in the box meets gamma1 = {args.gamma1:g}; the smallest "
              f"gamma1 a passive design meets is {summary['gamma1_passive_min']:.6g}", file=sys.stderr)
        return ExitCode.INFEASIBLE
    return 0


def _fail(args: argparse.Namespace, code: ExitCode, message: str, **fields: Any) -> int:  # noqa: ANN401
    """Say why on stderr (and, with ``--json``, as ``{"error", "message", **fields}`` on stdout); the exit code."""
    print(f"hybrid-design: {message}", file=sys.stderr)
    if args.json:
        print(json.dumps({"error": code.name.lower(), "message": message, **fields}))
    return code


def main(argv: list[str] | None = None) -> int:
    """``hybrid-design``; returns the exit code (``hybrid_common.errors.CONSOLE_SCRIPTS``)."""
    args = build_parser().parse_args(argv)

    def infeasible(exc: BaseException) -> int:
        assert isinstance(exc, InfeasibleGammaError)
        return _fail(args, ExitCode.INFEASIBLE, str(exc), gamma1_min=exc.gamma1_min)

    def bad_option(exc: BaseException) -> int:
        assert isinstance(exc, EngineOptionError)
        return _fail(args, ExitCode.INVALID_INPUT, f"invalid input: {exc.phrase(OPTION_FLAGS)}",
                     option=OPTION_FLAGS[exc.option], limit=exc.limit)

    return run_tool("hybrid-design", lambda: run(args), (
        ((InfeasibleGammaError,), infeasible),
        ((EngineOptionError,), bad_option),
        ((ModelError, ValueError), lambda exc: _fail(args, ExitCode.INVALID_INPUT, f"invalid input: {exc}")),
        ((SynthesisError, RedesignError, DesignError),
         lambda exc: _fail(args, ExitCode.SOLVER_OR_INCOMPLETE, str(exc)))))


if __name__ == "__main__":
    sys.exit(main())
