"""The independent cases of an evaluation (design x record x scale x perturbation, and with an evaluation model
design x record x scale x building draw on its plant) and their execution, serial or on Dask (ROS-free).  Every
case is a pure function of its job dict."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from hybrid_common.evaluation_model import load_evaluation_model
from hybrid_common.model import BuildingModel, model_from_dict
from hybrid_common.plant import Controller
from hybrid_design.parallel import parallel_map

from .eval_config import DesignSpec, EvalConfig, zero_controller
from .eval_criteria import response_peaks, story_heights
from .eval_perturbation import perturbed_model
from .eval_simulation import ground_acceleration, simulate_closed_loop, simulate_on_evaluation_plant

#: ``plant`` of a case: the design model or the evaluation model's plant.
DESIGN_PLANT, EVALUATION_PLANT = "design", "evaluation"


def run_case(job: dict[str, Any]) -> dict[str, Any]:
    """One independent case (a pure function of ``job``; runs in a Dask worker or in-process)."""
    t0 = time.perf_counter()
    model = model_from_dict(job["model"])
    model = dataclasses.replace(model, extra=dict(job.get("extra", {})))
    K = Controller(*(np.asarray(job["K"][k], dtype=float) for k in ("Ac", "Bc", "Cc", "Dc")))
    p = np.asarray(job["p"], dtype=float)
    dt = 1.0 / job["sample_rate"]
    ag = ground_acceleration(job["record"], job["scale"], dt, job["time_scale"], job["duration"], job["tail"],
                             job["component"])
    plant = job.get("plant", DESIGN_PLANT)
    if plant == EVALUATION_PLANT:
        r = simulate_on_evaluation_plant(model, job["evaluation"], p, K, ag, dt, job["method"], job["saturation"],
                                         job["sensor_seed"], job["building_seed"])
        building = model if r.building is None else r.building
    else:
        r = simulate_closed_loop(model, p, K, ag, dt, job["method"], job["saturation"],
                                 job.get("force_stepwise", False))
        building = model
    out = {k: job[k] for k in ("design", "record", "scale", "perturbation")}
    out.update(plant=plant, draw=int(job.get("draw", 0)))
    out.update(response_peaks(building, p, r, np.asarray(job["heights"], float)))
    out.update({"path": r.path, "saturated_fraction": r.saturated, "stable": r.stable,
                "spectral_radius": r.spectral_radius, "n_samples": int(ag.size), "wall_s": time.perf_counter() - t0})
    if job.get("keep_history"):
        out["history"] = r
    return out


def _controller_dict(K: Controller) -> dict[str, np.ndarray]:
    return {"Ac": np.asarray(K.Ac), "Bc": np.asarray(K.Bc), "Cc": np.asarray(K.Cc), "Dc": np.asarray(K.Dc)}


def make_jobs(model: BuildingModel, designs: Sequence[DesignSpec], cfg: EvalConfig) -> list[dict[str, Any]]:
    """All cases: the uncontrolled building and every design, nominal and perturbed, x records x scales; with
    ``cfg.evaluation_model`` also each of them on its plant, for the building as the file gives it (draw 0) and for
    ``cfg.evaluation_draws`` more draws of its ``building.random`` (draw ``i``: building seed
    ``building.random.seed + i``), the sensor generator seeded by ``cfg.seed``."""
    heights = story_heights(model).tolist()
    ts = cfg.resolved_time_scale(model)
    base = {"sample_rate": float(cfg.sample_rate), "time_scale": ts, "duration": float(cfg.duration),
            "tail": float(cfg.tail), "component": cfg.component, "method": cfg.method,
            "saturation": bool(cfg.saturation), "heights": heights, "extra": dict(model.extra)}
    unc = DesignSpec("uncontrolled", np.zeros(len(model.devices)), zero_controller(model))
    jobs = []
    for i in range(int(cfg.perturbations) + 1):
        mdict = perturbed_model(model, i, cfg.perturbation_size, cfg.seed).to_dict()
        for d in ([unc] if i == 0 else []) + list(designs):
            for record_name in cfg.records:
                for sc in cfg.scales:
                    jobs.append(dict(base, model=mdict, design=d.name, p=np.asarray(d.p, float).tolist(),
                                     K=_controller_dict(d.controller), record=record_name, scale=float(sc),
                                     perturbation=i))
    if cfg.evaluation_model:
        evaluation = load_evaluation_model(cfg.evaluation_model)
        mdict = model.to_dict()
        for draw in range(int(cfg.evaluation_draws) + 1):
            building_seed = None if draw == 0 else evaluation.building.seed + draw
            for d in [unc, *designs]:
                for record_name in cfg.records:
                    for sc in cfg.scales:
                        jobs.append(dict(base, model=mdict, design=d.name, p=np.asarray(d.p, float).tolist(),
                                         K=_controller_dict(d.controller), record=record_name, scale=float(sc),
                                         perturbation=0, plant=EVALUATION_PLANT, evaluation=evaluation, draw=draw,
                                         building_seed=building_seed, sensor_seed=int(cfg.seed)))
    return jobs


def run_jobs(jobs: list[dict[str, Any]], scheduler: str = "local", n_workers: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run cases ``serial``-ly, on a fresh ``LocalCluster`` (``local``: processes, ``n_workers`` = cores, one
    thread each) or on the Dask scheduler at ``scheduler`` (an address like ``tcp://host:8786``).  Results come
    back in job order."""
    return parallel_map(run_case, jobs, scheduler, n_workers,
                        None if progress is None else (lambda i, n, _r: progress(i, n)))
