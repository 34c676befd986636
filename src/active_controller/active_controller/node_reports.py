"""What the controller node reports: its status topic's key/values and its summary file (ROS-free: attributes of a
configured :class:`active_controller.node.ActiveControllerNode` in, plain data out)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from active_controller.core import FAULT_REASONS, MALFORMED_REASONS
from active_controller.parameters import RATE_MIN_SAMPLES, RATE_TOLERANCE
from active_controller.plausibility import Limits
from active_controller.supervision import limits_report
from hybrid_common import contract

if TYPE_CHECKING:
    from active_controller.node import ActiveControllerNode


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def status_values(node: ActiveControllerNode) -> dict[str, str]:
    """The core's state as the status topic's key/values (called under :attr:`lock`)."""
    c = node.core
    values = {"state": c.state, "mode": node.mode(), "design_id": c.design_id,
              "design_fingerprint": node.fingerprint, contract.RUN_ID_KEY: node.run_id,
              "hold_reason": c.hold_reason,
              "sample_rate": f"{1.0 / c.T:g}", "discretisation": c.method,
              "measured_period": "" if c.measured_period is None else f"{c.measured_period:.6g}",
              "measured_rate": "" if not c.measured_period else f"{1.0 / c.measured_period:.6g}",
              "rate_warning": c.period_mismatch(RATE_TOLERANCE, RATE_MIN_SAMPLES) or "",
              "last_fault": c.last_reason, "internal_errors": str(node.counts_internal),
              "malformed": str(sum(c.counts[r] for r in MALFORMED_REASONS)),
              "faults": str(sum(c.counts[r] for r in FAULT_REASONS)),
              "plausibility": "on" if c.plausibility is not None else "off",
              "anti_windup": "conditioning" if c.anti_windup else "none",
              "sampled_cl_spectral_radius": f"{c.validation.info.get('sampled_cl_spectral_radius', 0):.9f}",
              "sensor_checks": c.truth.settings.describe() if c.truth is not None else "off",
              "switch_worker": node._preparer.state() if node._preparer is not None else "none",
              # the last controller switch (off_hot_path.SWITCH_STATES), its design id and a refusal's reason
              "switch": node._switch_state[0], "switch_design_id": node._switch_state[1],
              "switch_reason": node._switch_state[2], "switch_prepare_s": f"{node._switch_stats[0]:.4f}",
              "switch_samples": str(node._switch_stats[1])}
    values.update({f"count.{k}": str(v) for k, v in c.counts.items()})
    if c.plausibility is not None:  # the limits in force (model units): value and rate of change per signal
        values.update(_limit_texts(c.plausibility.limits))
    return values


_LIMIT_TEXTS: dict[int, tuple[Limits, dict[str, str]]] = {}


def _limit_texts(lim: Limits) -> dict[str, str]:
    """The status texts of the limits ``lim`` (kept for the limits object in force: they change only with a
    switch, and formatting them every second is interpreter time the samples wait for)."""
    hit = _LIMIT_TEXTS.get(id(lim))
    if hit is not None and hit[0] is lim:
        return hit[1]
    texts = {f"limit.{n}": f"{v:.6g}" for n, v in zip(lim.names, lim.value)}
    texts.update({f"rate_limit.{n}": f"{v:.6g}" for n, v in zip(lim.names, lim.rate)})
    _LIMIT_TEXTS.clear()
    _LIMIT_TEXTS[id(lim)] = (lim, texts)
    return texts


def summary(node: ActiveControllerNode) -> dict[str, Any]:
    """The run's facts for the summary file (keys ``accounting.SUMMARY_KEYS``)."""
    c = node.core
    cpu, window = node.acct.cpu()
    if node.composed and window:  # the process is the plant's too: the hot path's own CPU time
        cpu = 100.0 * node.cpu_own_s / window
    lat = node.acct.percentiles_us()
    return {"node": node.get_fully_qualified_name(), "design_id": c.design_id, contract.RUN_ID_KEY: node.run_id,
            "samples": node._samples,
            "commands": node.acct.commands, "valid": c.counts["valid"],
            "latency_us": {k: _finite_or_none(v) for k, v in lat.items()},
            "cpu_percent": _finite_or_none(cpu), "cpu_window_s": window,
            "faults": {k: c.counts[k] for k in FAULT_REASONS}, "stale_episodes": c.counts["stale"],
            "saturated_samples": c.counts["saturated"], "state_resets": c.counts["state_reset"],
            "rejected_K": c.counts["rejected_K"], "internal_errors": node.counts_internal,
            # the last sample again, answered with its command (the lock-step start handshake): not in samples
            "repeats_answered": c.counts["repeats_answered"],
            "sample_rate": 1.0 / c.T,
            "measured_rate": 1.0 / c.measured_period if c.measured_period else None,
            "monitor_rate": node.monitor_rate, "mode": node.mode(), "status_published": node.status_published,
            # the controller's own input count (from its first sample), not the plant's sample index: the
            # run's armed_at_sample / disarmed_at_sample are the plant interface's (its summary's ``arming``)
            "armed_at_input": node.gate.events.armed_at_sample,
            "disarmed_at_input": node.gate.events.disarmed_at_sample,
            "passive_emulation": None if node.emulator is None else node.emulator.summary(),
            "plausibility": limits_report(c.plausibility.limits if c.plausibility is not None else None,
                                          c.truth.settings if c.truth is not None else None)}
