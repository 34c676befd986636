"""Robustness draws (ROS-free): the building with perturbed story stiffness and damping, and the true
``||T1||inf`` of a continuous closed loop."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hybrid_common.model import BuildingModel, model_from_dict
from hybrid_common.plant import Controller, build_plant, closed_loop, standard_plant
from hybrid_design.norms import hinf_norm, is_stable


def perturbed_model(model: BuildingModel, index: int, rel: float = 0.10, seed: int = 0) -> BuildingModel:
    """The building with story stiffness and damping multiplied by ``1 + U(-rel, rel)`` (draw ``index`` >= 1;
    ``index = 0`` is the nominal model).  Deterministic in ``(seed, index)``."""
    if index == 0:
        return model
    rng = np.random.default_rng([int(seed), int(index), 7])
    N = model.n_floors
    fk = 1.0 + rel * rng.uniform(-1.0, 1.0, N)
    fd = 1.0 + rel * rng.uniform(-1.0, 1.0, N)
    data = model.to_dict()
    for j, fl in enumerate(data["floors"]):
        fl["story_stiffness"] = float(fl["story_stiffness"] * fk[j])
        fl["story_damping"] = float(fl["story_damping"] * fd[j])
    data["name"] = f"{model.name}~perturbed{index}"
    return dataclasses.replace(model_from_dict(data), extra=dict(model.extra))


def closed_loop_hinf(model: BuildingModel, p: np.ndarray, K: Controller) -> float:
    """True ``||T1||inf`` of the continuous closed loop (inf when unstable)."""
    cl = closed_loop(standard_plant(build_plant(model), np.asarray(p, float)), K)
    if not is_stable(cl.A):
        return math.inf
    return float(hinf_norm(cl.A, *cl.hinf)[0])
