"""The independent cases of an evaluation (design x record x scale x perturbation) and their execution,
serial or on Dask (ROS-free).  Every case is a pure function of its job dict."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from hybrid_common.model import BuildingModel, model_from_dict
from hybrid_common.plant import Controller
from hybrid_design.parallel import parallel_map

from .eval_config import DesignSpec, EvalConfig, zero_controller
from .eval_criteria import response_peaks, story_heights
from .eval_perturbation import perturbed_model
from .eval_simulation import ground_acceleration, simulate_closed_loop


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
    r = simulate_closed_loop(model, p, K, ag, dt, job["method"], job["saturation"],
                             job.get("force_stepwise", False))
    out = {k: job[k] for k in ("design", "record", "scale", "perturbation")}
    out.update(response_peaks(model, p, r, np.asarray(job["heights"], float)))
    out.update({"path": r.path, "saturated_fraction": r.saturated, "stable": r.stable,
                "spectral_radius": r.spectral_radius, "n_samples": int(ag.size), "wall_s": time.perf_counter() - t0})
    if job.get("keep_history"):
        out["history"] = r
    return out


def _controller_dict(K: Controller) -> dict[str, np.ndarray]:
    return {"Ac": np.asarray(K.Ac), "Bc": np.asarray(K.Bc), "Cc": np.asarray(K.Cc), "Dc": np.asarray(K.Dc)}


def make_jobs(model: BuildingModel, designs: Sequence[DesignSpec], cfg: EvalConfig) -> list[dict[str, Any]]:
    """All cases: the uncontrolled building and every design, nominal and perturbed, x records x scales."""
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
    return jobs


def run_jobs(jobs: list[dict[str, Any]], scheduler: str = "local", n_workers: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run cases ``serial``-ly, on a fresh ``LocalCluster`` (``local``: processes, ``n_workers`` = cores, one
    thread each) or on the Dask scheduler at ``scheduler`` (an address like ``tcp://host:8786``).  Results come
    back in job order."""
    return parallel_map(run_case, jobs, scheduler, n_workers,
                        None if progress is None else (lambda i, n, _r: progress(i, n)))
