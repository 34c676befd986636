"""Machine-readable summaries, ROS 2 parameter files and per-floor energies of a design."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla
import yaml
from hybrid_common.controller_params import controller_to_params
from hybrid_common.design_io import controller_to_dict
from hybrid_common.plant import build_plant, closed_loop, standard_plant

from .engine import DesignResult


def energy_per_input(result: DesignResult) -> list[float]:
    """True control energy of each actuated signal, ``diag(C2cl Wc C2cl')`` with ``Acl Wc + Wc Acl' + B B' = 0``
    (the per-floor split of ``energy_true``; Figure 5 of the paper)."""
    plant = build_plant(result.model)
    cl = closed_loop(standard_plant(plant, result.p), result.controller)
    B, C, _ = cl.h2
    if not np.any(C):
        return [0.0] * C.shape[0]
    W = sla.solve_continuous_lyapunov(cl.A, -B @ B.T)
    return [float(v) for v in np.diag(C @ W @ C.T)]


def design_id(summary: dict[str, Any]) -> str:
    """Short content hash of the design (model, p, controller): identifies it in parameters and logs."""
    key = json.dumps({k: summary[k] for k in ("model", "mode", "gamma1", "p", "controller")}, sort_keys=True)
    return hashlib.sha256(key.encode()).hexdigest()[:12]


def summary_dict(result: DesignResult) -> dict[str, Any]:
    """The ``--json`` summary (see README): names follow the one convention of ``model.py``."""
    m = result.model
    v = result.verification
    s: dict[str, Any] = {
        "model": m.name,
        "units": m.units,
        "mode": result.mode,
        "gamma1": float(result.gamma1),
        "p": m.p_to_dict(result.p),
        "energy_bound": None if result.energy_bound is None else float(result.energy_bound),
        "energy_true": float(v.energy_true),
        "hinf_true": float(v.hinf_true),
        "hinf_peak_rad_s": float(v.hinf_peak_rad_s),
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "wall_s": float(result.wall_s),
        "case": build_plant(m).case,
        "energy_per_input": dict(zip(m.input_names, energy_per_input(result))),
        "verification": {
            "stable": v.stable, "max_real_eig": v.max_real_eig, "meets_gamma1": v.meets_gamma1,
            "p_in_box": v.p_in_box, "bound_above_true": v.bound_above_true,
        },
        "controller": controller_to_dict(result.controller, m.sensor_names, m.input_names),
    }
    s.update(result.extra)
    s["design_id"] = design_id(s)
    return s


def ros_params(summary: dict[str, Any], design_path: str | Path) -> dict[str, Any]:
    """ROS 2 ``--params-file`` content for the sim and controller nodes (and the design node)."""
    K = summary["controller"]
    flat = controller_to_params(K)
    common = {"design_file": str(Path(design_path).resolve()), "design_id": summary["design_id"]}
    p_params = {f"p.{k}": float(v) for k, v in summary["p"].items()}
    sim = dict(common, **p_params)
    ctrl = dict(common, **flat, **p_params)
    design = dict(common, gamma1=summary["gamma1"], energy_bound=summary["energy_bound"] or 0.0,
                  energy_true=summary["energy_true"], hinf_true=summary["hinf_true"])
    return {"structure_sim": {"ros__parameters": sim}, "active_controller": {"ros__parameters": ctrl},
            "hybrid_design": {"ros__parameters": design}}


def write_ros_params(path: str | Path, summary: dict[str, Any], design_path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(ros_params(summary, design_path), sort_keys=False, width=120))
