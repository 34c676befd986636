"""Facts of a run, read from what the children publish or write (never from their logs).

* the design node's latched push status (``hybrid_common.contract.PUSH_STATUS``, JSON ``PUSH_STATUS_KEYS``):
  :func:`push_outcome`;
* the plant summary files (``summary_file`` of ``structure_sim`` / ``testbed_bridge``, ``--summary-file`` of
  ``fake-daq``; JSON with ``PLANT_SUMMARY_KEYS`` and ``realtime``: ``REALTIME_KEYS``): :func:`sim_facts`,
  :func:`bridge_facts`, :func:`realtime_facts`, :func:`evaluation_facts`;
* the controller summary file (``summary_file`` of ``active_controller``: ``latency_us {p50, p99, max}``,
  ``cpu_percent``): :func:`controller_facts`.

All ROS-free; a missing or malformed file gives no facts (the caller says so), never an exception.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from hybrid_common import contract

#: Push states of a target that end a push without success.
PUSH_FAILED = ("rejected", "unavailable")


def read_json(path: str | Path) -> dict[str, Any] | None:
    """The JSON object in ``path``, or None when the file is missing, unreadable or not a JSON object."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def push_outcome(status: dict[str, Any] | None, design_id: str, push_p: bool = True) -> tuple[str, bool]:
    """(error, done) of the design node's start-up push of ``design_id`` from its push status.

    ``done``: K (and, with ``push_p``, p) accepted; ``error``: a target rejected or unavailable, or -- once the
    status is complete -- a needed target skipped.  A status of another design (an older push) is neither."""
    if not status or str(status.get("design_id")) != design_id:
        return "", False
    targets = status.get("targets") or {}
    needed = ("p", "K") if push_p else ("K",)
    for what in ("p", "K"):
        t = targets.get(what) or {}
        state, node, reason = str(t.get("state", "")), str(t.get("node", "")), str(t.get("reason", ""))
        failed = state in PUSH_FAILED or (bool(status.get("complete")) and what in needed and state != "accepted")
        if what in needed and failed:
            return (f"push of design {design_id} ({what}) to {node or '?'}: {state or 'no answer'}"
                    + (f" ({reason})" if reason else "")), False
    done = bool(status.get("complete")) and all((targets.get(w) or {}).get("state") == "accepted" for w in needed)
    return "", done


def _int(d: dict[str, Any] | None, *keys: str) -> int | None:
    """``d[k0][k1]...`` as an int, or None when absent or not a number."""
    v: Any = d
    for k in keys:
        if not isinstance(v, dict) or k not in v:
            return None
        v = v[k]
    try:
        return int(v)
    except (TypeError, ValueError):
        return None


def _drop_none(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if v is not None}


def sim_facts(summary: dict[str, Any] | None) -> dict[str, Any]:
    """The run's counters from the sim's summary file: ``sim_samples``, ``lockstep_timeouts``,
    ``commands_accepted`` / ``_malformed`` / ``_clipped``, ``watchdog_episodes``, ``watchdog_zero_force_samples``."""
    return _drop_none({
        "sim_samples": _int(summary, "samples"), "lockstep_timeouts": _int(summary, "lockstep_timeouts"),
        "commands_accepted": _int(summary, "commands", "accepted"),
        "commands_malformed": _int(summary, "commands", "malformed"),
        "commands_clipped": _int(summary, "commands", "clipped"),
        "watchdog_episodes": _int(summary, "watchdog", "episodes"),
        "watchdog_zero_force_samples": _int(summary, "watchdog", "samples_zero_force")})


def bridge_facts(daq: dict[str, Any] | None, bridge: dict[str, Any] | None) -> dict[str, Any]:
    """The facts of :func:`sim_facts` for the bridge plant: samples, lock-step timeouts and the watchdog from the
    fake DAQ (where the force is applied), the command counters from the bridge."""
    out = sim_facts(daq)
    for key in ("commands_accepted", "commands_malformed", "commands_clipped"):
        out.pop(key, None)
    out.update(_drop_none({"commands_accepted": _int(bridge, "commands", "accepted"),
                           "commands_malformed": _int(bridge, "commands", "malformed"),
                           "commands_clipped": _int(bridge, "commands", "clipped")}))
    return out


def daq_facts(bridge: dict[str, Any] | None) -> dict[str, Any]:
    """The facts of :func:`sim_facts` for DAQ mode, all from the bridge's summary (the DAQ writes none):
    ``sim_samples`` the run-phase frames of its record, the command counters, the bridge's watchdog."""
    return _drop_none({
        "sim_samples": _int(bridge, "realtime", "samples"), "lockstep_timeouts": 0,
        "commands_accepted": _int(bridge, "commands", "accepted"),
        "commands_malformed": _int(bridge, "commands", "malformed"),
        "commands_clipped": _int(bridge, "commands", "clipped"),
        "watchdog_episodes": _int(bridge, "watchdog", "episodes"),
        "watchdog_zero_force_samples": _int(bridge, "watchdog", "samples_zero_force")})


#: The pre-test keys of the bridge's summary that go to the testbed's ``--json`` summary as they are.
PRETEST_SUMMARY_KEYS = ("checks", "tare", "noise_floor", "refused", "end_reason")


def pretest_facts(bridge: dict[str, Any] | None) -> dict[str, Any]:
    """:data:`PRETEST_SUMMARY_KEYS` of the bridge's summary (absent: ``None``; ``checks`` ``[]``)."""
    b = bridge or {}
    out = {k: b.get(k) for k in PRETEST_SUMMARY_KEYS}
    out["checks"] = out["checks"] if isinstance(out["checks"], list) else []
    return out


def _finite(v: Any) -> float | int | None:
    """A finite number (an int stays an int), else None."""
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def evaluation_facts(summary: dict[str, Any] | None) -> dict[str, Any] | None:
    """What the plant summary says of the evaluation model that ran (``contract.PLANT_EVALUATION_KEY``: name,
    resolved building, actuator and table orders, delay); None for the design model or without a summary."""
    ran = (summary or {}).get(contract.PLANT_EVALUATION_KEY)
    return ran if isinstance(ran, dict) else None


def realtime_facts(summary: dict[str, Any] | None, keys: tuple[str, ...] = contract.REALTIME_KEYS) -> dict[str, Any]:
    """``keys`` (``REALTIME_KEYS``; the bridge's: also ``CONTROL_REALTIME_KEYS``) of the plant summary's
    ``realtime`` (absent keys: None)."""
    rt = (summary or {}).get("realtime")
    rt = rt if isinstance(rt, dict) else {}
    return {k: _finite(rt.get(k)) for k in keys}


def arming_facts(plant: dict[str, Any] | None, controller: dict[str, Any] | None) -> dict[str, Any]:
    """The run's arming: ``mode`` (the controller's at the end: shadow, armed, disarming, safe_hold) and, from the
    plant interface's summary (``arming`` of the sim's or the bridge's: the gate that passes the force),
    ``armed_at_sample`` / ``disarmed_at_sample``: the plant's sample index (the DAQ's in bridge and DAQ mode) of the
    first armed and the first disarmed command (``None``: never)."""
    gate = (plant or {}).get("arming")
    gate = gate if isinstance(gate, dict) else {}
    return {"mode": (controller or {}).get("mode"), "armed_at_sample": gate.get("armed_at_sample"),
            "disarmed_at_sample": gate.get("disarmed_at_sample")}


def controller_facts(summary: dict[str, Any] | None) -> dict[str, Any]:
    """``controller_latency_us {p50, p99, max}`` and ``controller_cpu_percent`` of the controller summary."""
    lat = (summary or {}).get("latency_us")
    lat = lat if isinstance(lat, dict) else {}
    return {"controller_latency_us": {k: _finite(lat.get(k)) for k in ("p50", "p99", "max")},
            "controller_cpu_percent": _finite((summary or {}).get("cpu_percent"))}

