"""What an evaluation is asked for (ROS-free): :class:`EvalConfig` (records, scales, sampling, robustness draws),
the designs (:class:`DesignSpec`) and :class:`EvaluationError`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybrid_common.constants import DEFAULT_SAMPLE_RATE_HZ
from hybrid_common.evaluation_model import load_evaluation_model
from hybrid_common.model import BuildingModel, ModelError
from hybrid_common.plant import Controller
from structure_sim.ground_motion import GroundMotionError, record_names, record_path

DEFAULT_RECORDS = ("el_centro", "northridge", "loma_prieta", "san_fernando")
DEFAULT_SCALES = (0.5, 1.0, 1.5)


class EvaluationError(ValueError):
    """Invalid evaluation input; the message names the field and the allowed range."""


@dataclass(frozen=True)
class EvalConfig:
    """Settings shared by all cases.

    ``sample_rate`` (Hz) of the sampled loop; ``time_scale`` multiplies the record time axes (default 1 for SI
    models, 10 for normalised ones, the example of docs/topic_contract.md: it moves El Centro's dominant
    content into the normalised building's modal band); ``duration`` (s after time scaling, 0 = whole record);
    ``tail`` (s) of free vibration after the record; ``method`` ``zoh``/``tustin`` controller discretisation;
    ``saturation`` applies the device limits; ``perturbations`` robustness draws of relative size
    ``perturbation_size`` from ``seed``; ``evaluation_model`` (a built-in name or file, docs/evaluation_model.md;
    '' = none) runs every case on its plant too, for its building and ``evaluation_draws`` more draws of its
    ``building.random`` (the sensor generator seeded by ``seed``).
    """

    records: tuple[str, ...] = DEFAULT_RECORDS
    scales: tuple[float, ...] = DEFAULT_SCALES
    sample_rate: float = DEFAULT_SAMPLE_RATE_HZ
    time_scale: float | None = None
    duration: float = 0.0
    tail: float = 0.0
    method: str = "zoh"
    saturation: bool = True
    component: str = "hor1"
    perturbations: int = 0
    perturbation_size: float = 0.10
    seed: int = 0
    evaluation_model: str = ""
    evaluation_draws: int = 0

    def resolved_time_scale(self, model: BuildingModel) -> float:
        if self.time_scale is not None:
            return float(self.time_scale)
        return 10.0 if model.units == "normalised" else 1.0

    def validate(self) -> EvalConfig:
        if not self.records:
            raise EvaluationError("records: need at least one record")
        for r in self.records:
            try:
                record_path(r)  # resolves the aliases; raises for an unknown name
            except GroundMotionError:
                raise EvaluationError(f"records: unknown record {r!r}; allowed: {record_names()}") from None
        if not self.scales:
            raise EvaluationError("scales: need at least one scale factor")
        for s in self.scales:
            if not (math.isfinite(s) and 0 < s <= 100):
                raise EvaluationError(f"scales: every scale factor must be in (0, 100], got {s!r}")
        if not (math.isfinite(self.sample_rate) and 0 < self.sample_rate <= 1e5):
            raise EvaluationError(f"sample_rate: must be in (0, 1e5] Hz, got {self.sample_rate!r}")
        if self.time_scale is not None and not (math.isfinite(self.time_scale) and self.time_scale > 0):
            raise EvaluationError(f"time_scale: must be a finite number > 0, got {self.time_scale!r}")
        if not (math.isfinite(self.duration) and self.duration >= 0):
            raise EvaluationError(f"duration: must be >= 0 s (0 = whole record), got {self.duration!r}")
        if not (math.isfinite(self.tail) and self.tail >= 0):
            raise EvaluationError(f"tail: must be >= 0 s, got {self.tail!r}")
        if self.method not in ("zoh", "tustin"):
            raise EvaluationError(f"method: must be 'zoh' or 'tustin', got {self.method!r}")
        if isinstance(self.perturbations, bool) or not 0 <= int(self.perturbations) <= 10000:
            raise EvaluationError(f"perturbations: must be an integer in [0, 10000], got {self.perturbations!r}")
        if not (math.isfinite(self.perturbation_size) and 0 < self.perturbation_size < 1):
            raise EvaluationError(f"perturbation_size: must be in (0, 1), got {self.perturbation_size!r}")
        if isinstance(self.evaluation_draws, bool) or not 0 <= int(self.evaluation_draws) <= 10000:
            raise EvaluationError(f"evaluation_draws: must be an integer in [0, 10000], got {self.evaluation_draws!r}")
        if self.evaluation_draws and not self.evaluation_model:
            raise EvaluationError("evaluation_draws: needs an evaluation model (--evaluation-model)")
        if self.evaluation_model:
            try:
                ev = load_evaluation_model(self.evaluation_model)
            except ModelError as exc:
                raise EvaluationError(f"evaluation_model: {exc}") from None
            if self.evaluation_draws and not ev.building.cov:
                raise EvaluationError(f"evaluation_draws: evaluation model {ev.name!r} has no random building "
                                      "(building.random.cov) to draw from")
        return self


@dataclass(frozen=True)
class DesignSpec:
    """A design to evaluate: ``p`` (device order) and continuous controller ``K``."""

    name: str
    p: np.ndarray
    controller: Controller
    note: str = ""


def zero_controller(model: BuildingModel) -> Controller:
    return Controller.zero(len(model.control_floors), len(model.sensors))
