"""The controller's sensor supervision from its parameters: plausibility limits and sensor-truth settings (ROS-free).

Both depend on the loop that runs (the model at the design's ``p`` with the running ``K`` at its sample period), so
they are derived again with every new controller, ``p`` or setting -- off the hot path, by
:func:`derive_supervision`, and swapped in with the controller (:mod:`active_controller.node`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hybrid_common.plant import Controller

from active_controller.plausibility import Limits, derive_limits
from active_controller.sensor_truth import TruthSettings, truth_settings
from active_controller.validation import PlantContext

#: The parameters of the plausibility limits.
PLAUSIBILITY_KEYS = ("plausibility", "plausibility_pga", "plausibility_margin", "position_limit", "velocity_limit",
                     "position_rate_limit", "velocity_rate_limit")
#: The parameters of the sensor-truth detectors (a change restarts them).
TRUTH_KEYS = ("sensor_checks", "stuck_time", "frozen_time", "consistency_window", "consistency_tolerance")
SUPERVISION_KEYS = PLAUSIBILITY_KEYS + TRUTH_KEYS


@dataclass(frozen=True)
class Supervision:
    """``limits`` the plausibility limits in force (None: plausibility off), ``truth`` the sensor-truth settings
    (None: off), ``derived`` the limits by the rule (the thresholds of the sensor checks also with plausibility
    off)."""

    limits: Limits | None
    truth: TruthSettings | None
    derived: Limits


def derive_supervision(plant: PlantContext, K: Controller, period: float, settings: Mapping[str, Any]) -> Supervision:
    """The supervision for the loop of ``plant`` with ``K`` at sample ``period`` (s) and ``settings`` (values of
    :data:`SUPERVISION_KEYS`).  Raises ``ValueError`` naming the parameter."""
    model = plant.model
    derived = derive_limits(model, plant.p, settings["plausibility_pga"], settings["position_limit"],
                            settings["velocity_limit"], settings["position_rate_limit"],
                            settings["velocity_rate_limit"], controller=K, margin=settings["plausibility_margin"],
                            sp=plant.sp)
    truth = None
    if settings["sensor_checks"]:
        truth = truth_settings(model.sensor_names, [s.quantity for s in model.sensors],
                               [s.floor for s in model.sensors], derived.value, model.sensor_noise,
                               settings["stuck_time"], settings["frozen_time"], settings["consistency_window"],
                               settings["consistency_tolerance"], period)
    return Supervision(derived if settings["plausibility"] else None, truth, derived)


def limits_text(limits: Limits | None) -> str:
    """The limits in one line (the start-up log and a change's note)."""
    if limits is None:
        return "plausibility checks off"
    return ("plausibility limits " + ", ".join(f"{n} {v:.4g} ({r:.4g}/s)" for n, v, r in
                                               zip(limits.names, limits.value, limits.rate)) + f" [{limits.rule}]")


def limits_report(limits: Limits | None, truth: TruthSettings | None) -> dict[str, Any]:
    """The supervision in force for the summary file (``plausibility``) and the status: per signal ``value`` and
    ``rate`` limits (model units), the rule, and the sensor checks."""
    out: dict[str, Any] = {"rule": None, "value": None, "rate": None}
    if limits is not None:
        out = {"rule": limits.rule, "value": dict(zip(limits.names, map(float, limits.value))),
               "rate": dict(zip(limits.names, map(float, limits.rate)))}
    out["sensor_checks"] = truth.describe() if truth is not None else "off"
    return out
