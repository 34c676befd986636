"""``hybrid-identify``: the building's story stiffness and damping from a run's record (ROS-free).

``hybrid-identify RECORD --model NOMINAL --out identified.yaml [--fit stiffness,damping[,mass]] [--json]``

Reads the plant record ``.npz`` (:mod:`hybrid_testbed.identification_record`), fits the bare building's physical
parameters by output error (:mod:`hybrid_testbed.output_error`), cross-checks the modes with a subspace
identification (:mod:`hybrid_testbed.subspace`) and writes a strict model file (``hybrid_common.model``) with the
identified values and an ``identification`` block, ready for ``hybrid-design --model identified.yaml``.  Exit
codes: :class:`hybrid_common.errors.ExitCode` (2: invalid record, model or argument; 4: the fit failed).
See docs/identification.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from hybrid_common.errors import ExitCode, run_tool, say_failure
from hybrid_common.model import BuildingModel, ModelError, load_model, model_from_dict

from .identification_model import FIT_KINDS, mac, model_modes
from .identification_record import CHANNELS, IdentificationRecord, RecordError, read_record
from .output_error import OutputErrorFit, fit_output_error
from .subspace import SubspaceResult, identify_subspace

METHOD = ("output error: exact sampled response (force ZOH, ground FOH) of the shear building, Levenberg-Marquardt "
          "on ln(value/nominal) from the nominal model; uncertainty sigma^2 (J'J)^-1 and residual bootstrap; "
          "cross-check PO-MOESP subspace identification")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hybrid-identify", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("record", help="the run's plant record (.npz with t, a_g, force and any of q, qdot, accel_abs)")
    ap.add_argument("--model", required=True, help="the NOMINAL model (built-in name or YAML/JSON path)")
    ap.add_argument("--out", required=True, type=Path, help="the identified model file to write (YAML)")
    ap.add_argument("--fit", default="stiffness,damping",
                    help=f"comma-separated parameter kinds to fit, of {', '.join(FIT_KINDS)}")
    ap.add_argument("--channels", help=f"comma-separated measured channels to fit, of {', '.join(CHANNELS)} "
                    "(default: every one the record holds)")
    ap.add_argument("--held-out", type=float, default=0.2,
                    help="final fraction of the record kept out of the fit, for the NRMSE (0 <= f < 0.9)")
    ap.add_argument("--bootstrap", type=int, default=10, help="residual-bootstrap refits (0: none, else >= 2)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the bootstrap resampling")
    ap.add_argument("--name", help="name of the identified model (default <nominal>-identified)")
    ap.add_argument("--json", action="store_true", help="print a machine-readable summary to stdout")
    return ap


def parse_fit(text: str) -> tuple[str, ...]:
    """``--fit``: kinds of :data:`FIT_KINDS`, comma separated, at least one."""
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in FIT_KINDS]
    if bad or not kinds:
        raise ValueError(f"--fit: must be a comma-separated list of {list(FIT_KINDS)}, got {text!r}")
    return kinds


def _num(v: float) -> float | None:
    """A float for JSON (``None`` for inf/NaN)."""
    return float(v) if math.isfinite(v) else None


def identification_block(record: str, nominal: BuildingModel, fit: OutputErrorFit, kinds: tuple[str, ...],
                         rec: IdentificationRecord, sub: SubspaceResult | None) -> dict[str, Any]:
    """The model file's ``identification`` block (plain YAML types; ``.inf`` sigma: not identifiable)."""
    params: dict[str, Any] = {}
    for j, p in enumerate(fit.parameters):
        params[p.name] = {"value": float(fit.values[j]), "nominal": p.nominal, "sigma": float(fit.sigma[j]),
                          "sigma_bootstrap": (None if fit.sigma_bootstrap is None
                                              else float(fit.sigma_bootstrap[j]))}
    modes = model_modes(fit.model)
    block_modes: dict[str, Any] = {"frequencies_hz": modes.frequencies_hz.tolist(),
                                   "damping_ratios": modes.damping_ratios.tolist(),
                                   "nominal_frequencies_hz": model_modes(nominal).frequencies_hz.tolist()}
    if sub is not None:
        m = mac(sub.shapes, modes.shapes)
        block_modes.update({"subspace_frequencies_hz": sub.frequencies_hz.tolist(),
                            "subspace_damping_ratios": sub.damping_ratios.tolist(),
                            "mac_subspace_vs_fitted": m.tolist()})
    return {
        "record": record, "method": METHOD, "nominal_model": nominal.name, "fitted": list(kinds),
        "samples": {"total": rec.n_samples, "fit": fit.fit_samples, "held_out": fit.held_out_samples,
                    "dt": rec.dt, "channels": rec.channel_names()},
        "parameters": params,
        "fit_quality": {"nrmse_held_out": fit.nrmse, "nrmse_held_out_nominal": fit.nrmse_nominal,
                        "condition_number": float(fit.condition_number), "evaluations": fit.evaluations,
                        "seconds": round(fit.seconds, 3)},
        "modes": block_modes,
        "warnings": list(fit.warnings),
    }


def identified_model_dict(nominal: BuildingModel, fit: OutputErrorFit, block: dict[str, Any], name: str
                          ) -> dict[str, Any]:
    """The identified model in the file format (checked by :func:`hybrid_common.model.model_from_dict`)."""
    data = fit.model.to_dict()
    data["name"] = name
    data["description"] = (f"{nominal.name} with the story values identified by hybrid-identify from "
                           f"{block['record']}. {nominal.description}").strip()
    if "story_heights" in nominal.extra:
        data["story_heights"] = nominal.extra["story_heights"]
    data["identification"] = block
    model_from_dict(data)  # strict: the file must load
    return data


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _report(block: dict[str, Any], out: Path) -> str:
    lines = [f"hybrid-identify: wrote {out}"]
    for name, e in block["parameters"].items():
        sig = e["sigma"]
        rel = f"+- {100 * sig / e['value']:.3g} %" if math.isfinite(sig) else "not identifiable"
        lines.append(f"  {name:20s} {e['value']:.6g} ({rel}; nominal {e['nominal']:.6g})")
    nr = block["fit_quality"]["nrmse_held_out"]
    lines.append(f"  NRMSE held out: max {max(nr.values()):.3g} (nominal model: "
                 f"{max(block['fit_quality']['nrmse_held_out_nominal'].values()):.3g})")
    modes = block["modes"]
    lines.append("  frequencies (Hz): " + " ".join(f"{f:.4g}" for f in modes["frequencies_hz"]))
    if "subspace_frequencies_hz" in modes:
        lines.append("  subspace (Hz):    " + " ".join(f"{f:.4g}" for f in modes["subspace_frequencies_hz"]))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    kinds = parse_fit(args.fit)
    nominal = load_model(args.model)
    rec = read_record(args.record, nominal)
    if args.channels:
        wanted = [c.strip() for c in args.channels.split(",") if c.strip()]
        missing = [c for c in wanted if c not in rec.outputs]
        if missing or not wanted:
            raise ValueError(f"--channels: {missing or args.channels!r} not in the record's channels "
                             f"{list(rec.outputs)}")
        rec = rec.with_outputs({c: rec.outputs[c] for c in wanted})
    print(f"hybrid-identify: fitting {', '.join(kinds)} of {nominal.name} to {args.record} "
          f"({len(rec.outputs)} channels)", file=sys.stderr)
    fit = fit_output_error(nominal, rec, kinds, held_out=args.held_out, bootstrap=args.bootstrap, seed=args.seed)
    if not (np.all(np.isfinite(fit.values)) and np.all(fit.values > 0)):
        print(f"hybrid-identify: the fit failed (non-finite values {fit.model.story_stiffness})", file=sys.stderr)
        return ExitCode.SOLVER_OR_INCOMPLETE
    sub = None
    try:
        f_max = 1.5 * float(model_modes(fit.model).frequencies_hz.max())
        sub = identify_subspace(rec, 2 * nominal.n_floors, f_max)
    except (ValueError, np.linalg.LinAlgError) as exc:
        fit.warnings.append(f"subspace cross-check skipped: {exc}")
    block = identification_block(str(args.record), nominal, fit, kinds, rec, sub)
    data = identified_model_dict(nominal, fit, block, args.name or f"{nominal.name}-identified")
    _write_atomic(args.out, yaml.safe_dump(data, sort_keys=False))
    for w in fit.warnings:
        print(f"hybrid-identify: warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(_json_safe({"out": str(args.out), **block}), indent=1))
    else:
        print(_report(block, args.out))
    return ExitCode.OK


def _json_safe(x: Any) -> Any:
    """``x`` with inf/NaN floats as ``None`` (strict JSON)."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    if isinstance(x, float):
        return _num(x)
    return x


def main(argv: list[str] | None = None) -> int:
    """``hybrid-identify``; returns the exit code (:class:`hybrid_common.errors.ExitCode`)."""
    args = build_parser().parse_args(argv)
    prog = "hybrid-identify"
    return run_tool(prog, lambda: run(args), (
        ((RecordError, ModelError, ValueError), say_failure(prog, ExitCode.INVALID_INPUT, "invalid input: ")),
        ((OSError,), say_failure(prog, ExitCode.RUNTIME))))


if __name__ == "__main__":
    sys.exit(main())
