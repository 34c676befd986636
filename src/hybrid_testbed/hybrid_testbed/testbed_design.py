"""The design of a testbed run: the config's design file, or one computed with the design engine as a library
(:mod:`hybrid_design.engine`, written with :mod:`hybrid_design.report` and :func:`hybrid_common.design_io.save_design`)
and cached under ``$HYBRID_TESTBED_CACHE`` (default ``$XDG_CACHE_HOME/hybrid-testbed``)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

from hybrid_common.design_io import controller_to_dict, load_design, save_design
from hybrid_common.model import BuildingModel, ModelError, load_model
from hybrid_common.plant import Controller
from hybrid_design.engine import design_active
from hybrid_design.hybrid import design_hybrid
from hybrid_design.margins import design_margins
from hybrid_design.passive import design_passive
from hybrid_design.report import summary_dict, write_ros_params
from hybrid_design.results import DesignResult, InfeasibleGammaError

from .testbed_config import ConfigError, TestbedConfig

#: The engine's settings for a testbed design (those of ``hybrid-design``'s defaults).
SOLVER = "CLARABEL"
MAX_ITER = 200


def cache_dir() -> Path:
    """Directory of the cached designs."""
    root = os.environ.get("HYBRID_TESTBED_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "hybrid-testbed")
    return Path(root)


def cache_path(model: BuildingModel, mode: str, gamma1: float) -> Path:
    """The cache file of a design of ``model`` in ``mode`` at ``gamma1`` (keyed by the model's content)."""
    key = hashlib.sha256(json.dumps({"model": model.to_dict(), "mode": mode, "gamma1": gamma1},
                                    sort_keys=True).encode()).hexdigest()[:16]
    return cache_dir() / f"{model.name}-{mode}-g{gamma1:g}-{key}.yaml"


def compute_design(model: BuildingModel, mode: str, gamma1: float) -> DesignResult:
    """One design in ``mode`` (active at the bare ``p``, passive, or the accelerated hybrid iteration)."""
    if mode == "active":
        return design_active(model, gamma1, None, solver=SOLVER)
    if mode == "passive":
        return design_passive(model, gamma1)
    return design_hybrid(model, gamma1, None, solver=SOLVER, max_iter=MAX_ITER, accelerate=True, progress=None)


def write_design(result: DesignResult, out: Path) -> None:
    """The design file ``out`` and its ROS parameter file ``<stem>.params.yaml`` beside it (no plots), with the
    design's ``margins`` at the rate the testbed runs the model at (as ``hybrid-design`` writes them).

    Raises :class:`InfeasibleGammaError` for a passive design that needs control."""
    summary = summary_dict(result)
    summary["margins"] = design_margins(result.model, result.p, result.controller, result.gamma1,
                                        result.model.testbed_sample_rate)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_design(out, summary, result.model, result.history)
    write_ros_params(out.with_name(out.stem + ".params.yaml"), summary, out)
    for note in summary.get("notes", []):
        print(f"hybrid-design: note: {note}", file=sys.stderr)
    if result.mode == "passive" and summary.get("control_required"):
        raise InfeasibleGammaError(
            f"design: control is required: no passive design in the box meets gamma1 = {result.gamma1:g}; the "
            f"smallest gamma1 a passive design meets is {summary['gamma1_passive_min']:.6g}",
            float(summary["gamma1_passive_min"]))


def write_zero_design(model: BuildingModel, out: Path) -> None:
    """A design file for an identification run: no passive devices (``p = 0``) and the zero controller (no state,
    ``Dc = 0``), so the plant record holds the bare building's response to the ground excitation alone."""
    ny, nu = len(model.sensor_names), len(model.input_names)
    summary = {"design_id": f"identification-{model.name}", "model": model.name, "units": model.units,
               "mode": "identification", "gamma1": float("inf"), "p": {},
               "controller": controller_to_dict(Controller.zero(nu, ny), model.sensor_names, model.input_names)}
    out.parent.mkdir(parents=True, exist_ok=True)
    save_design(out, summary, model)


def _cached(path: Path, log: Callable[[str], None]) -> bool:
    if not path.is_file():
        return False
    try:
        load_design(path)
    except (ModelError, OSError, KeyError, ValueError):
        return False
    log(f"design: cached {path}")
    return True


def _store(out: Path, cached: Path) -> None:
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_suffix(f".tmp{os.getpid()}")
        shutil.copyfile(out, tmp)
        os.replace(tmp, cached)
    except OSError:
        pass


def ensure_design(cfg: TestbedConfig, workdir: Path, use_cache: bool = True,
                  log: Callable[[str], None] = print) -> Path:
    """Path of the design file: the configured file, or one computed with the design engine (cached)."""
    if cfg.design_file:
        if not Path(cfg.design_file).is_file():
            raise ConfigError(f"design file {cfg.design_file!r} does not exist")
        return Path(cfg.design_file)
    model = load_model(cfg.model)
    if cfg.design_mode == "identification":
        out = workdir / "design.yaml"
        write_zero_design(model, out)
        log(f"design: identification run of {model.name}: bare building (p = 0), zero controller")
        return out
    cached = cache_path(model, cfg.design_mode, cfg.gamma1)
    if use_cache and _cached(cached, log):
        return cached
    out = workdir / "design.yaml"
    log(f"design: computing {cfg.design_mode} design of {model.name} for gamma1 = {cfg.gamma1:g} ...")
    write_design(compute_design(model, cfg.design_mode, cfg.gamma1), out)
    if use_cache:
        _store(out, cached)
    return out
