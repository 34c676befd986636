"""The controller node's parameter changes (a mixin of :class:`active_controller.node.ActiveControllerNode`).

A change is checked here (the table's ranges, the safety rows read-only while armed, a new design against the model
and ``p`` in force: :func:`~active_controller.validation.design_change_refusal`) and applied whole or not at all.
The expensive part (a new controller's validation and discretisation, the supervision's derivation; 0.1-1 s of CPU)
is prepared beside the hot path (:mod:`active_controller.off_hot_path`), then swapped in under the node's lock
(reference swaps only, between two samples):

* controller in its own process: the ``set_parameters`` callback keeps answering the samples waiting on the sensor
  subscription until the preparation is done, and the answer says whether the switch was made;
* composed with the plant (:mod:`hybrid_testbed.control_host`; the samples are answered on the plant's hot-path
  thread, under the lock this node then shares, beside the executor): nothing on the executor waits.  The answer
  is "accepted, switching once prepared"; a timer (every :data:`SWITCH_POLL_S`, only while a switch is prepared)
  runs :func:`poll_switch` on the executor: it installs the switch once ready, or refuses it and sets the pushed
  parameters back to the running ones.  ``controller/status`` reports the outcome as data (``switch`` =
  ``preparing``/``switched``/``refused``, ``switch_design_id``, ``switch_reason``; published at once when it is
  known), and ``design_id`` is the running design's once it runs.  While a switch is prepared further changes are
  refused (retry once it is done).
"""

from __future__ import annotations

import contextlib
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from hybrid_common.controller_params import MATRICES, SHAPES, controller_from_flat, design_fingerprint
from hybrid_common.model import ModelError
from hybrid_common.params import check, find
from rcl_interfaces.msg import SetParametersResult

from active_controller.core import PreparedController
from active_controller.off_hot_path import (
    PendingSwitch,
    SwitchJob,
    SwitchResult,
    switch_result,
    wait_beside_hot_path,
)
from active_controller.parameters import CONTROLLER_PARAMETERS, RATE_MIN_SAMPLES, RATE_TOLERANCE
from active_controller.passive_emulation import PassiveEmulator
from active_controller.supervision import TRUTH_KEYS, Supervision
from active_controller.validation import Validation, design_change_refusal
from hybrid_common import contract

if TYPE_CHECKING:
    from active_controller.node import ActiveControllerNode

#: The parameters that define the running discrete controller: ``K`` (matrices and shapes) and how it is sampled
#: (``sample_rate``, ``discretisation``); a change re-validates the controller and switches to it bumplessly.
DISCRETE_CONTROLLER_PARAMS = set(MATRICES) | set(SHAPES) | {"sample_rate", "discretisation"}
#: How often (s) the executor looks for a composed controller's prepared switch (only while one is prepared: a timer,
#: as the EventsExecutor the nodes spin on has no guard conditions); the switch lands within this of being ready.
SWITCH_POLL_S = 0.01


def flat(node: ActiveControllerNode, changes: dict[str, Any] | None = None) -> dict[str, list[float]]:
    """The controller matrices (row-major flattened doubles): ``changes`` over the node's parameters."""
    changes = changes or {}
    return {k: list(changes.get(k, node.get_parameter(k).value) or []) for k in MATRICES}


def shapes(node: ActiveControllerNode, changes: dict[str, Any] | None = None) -> dict[str, list[int]]:
    """The controller matrices' ``[rows, cols]``: ``changes`` over the node's parameters."""
    changes = changes or {}
    return {k: list(changes.get(f"{k}_shape", node.get_parameter(f"{k}_shape").value) or [])
            for k in MATRICES}


def on_set_parameters(node: ActiveControllerNode, params: list) -> SetParametersResult:
    """The node's on-set-parameters callback: the answer of :func:`apply_changes`, logged; never raises."""
    if node._restoring:  # a refused switch's parameters set back to the running ones (poll_switch)
        return SetParametersResult(successful=True)
    changes = {p.name: p.value for p in params}
    if node._pending is not None:
        reason = (f"rejected: the switch to design {node._pending.design_id} is being prepared; retry once "
                  "controller/status reports switch = switched or refused")
        node.get_logger().warning(f"parameters {sorted(changes)}: {reason}")
        return SetParametersResult(successful=False, reason=reason)
    try:
        ok, reason = apply_changes(node, changes)
    except Exception as exc:  # noqa: BLE001 - any failure is a rejection, never a crash
        ok, reason = False, f"rejected: {exc}"
        count_rejected(node, any(k in DISCRETE_CONTROLLER_PARAMS for k in changes))
    with contextlib.suppress(Exception):  # logging must never take the node down
        text = f"parameters {sorted(changes)}: {reason}"
        if ok:
            node.get_logger().info(text)
        else:
            node.get_logger().warning(text)
    return SetParametersResult(successful=ok, reason=reason)


def count_rejected(node: ActiveControllerNode, counted: bool = True) -> None:
    """One more ``count.rejected_K`` (if ``counted``)."""
    if counted:
        with node.lock:
            node.core.counts["rejected_K"] += 1


def apply_changes(node: ActiveControllerNode, changes: dict[str, Any]) -> tuple[bool, str]:
    """Apply ``changes`` (validated here) or none of them: ``(accepted, what was done or why not)``.

    The safety rows (``Param.safety``) are refused while armed; a new design is checked by
    :func:`~active_controller.validation.design_change_refusal` first.  The expensive part (a new controller's
    validation and discretisation, the supervision's derivation) is prepared beside the hot path, without the lock
    the plant's thread answers samples under; the switch then takes the lock for reference swaps only.  In its own
    process the node waits for it answering the samples (:func:`active_controller.off_hot_path.wait_beside_hot_path`);
    composed it does not wait: accepted means "switching", :func:`poll_switch` installs or refuses it."""
    for name in list(changes):
        spec = find(CONTROLLER_PARAMETERS, name)
        if spec is None:
            continue
        value, reason = check(spec, changes[name])
        if reason:
            count_rejected(node, name in DISCRETE_CONTROLLER_PARAMS)
            return False, f"rejected: {reason}"
        changes[name] = value
    locked = sorted(n for n in changes if (row := find(CONTROLLER_PARAMETERS, n)) is not None and row.safety)
    if locked and node.gate.passing:
        return False, (f"rejected: {', '.join(locked)}: read only while armed (safety settings of the running "
                       "test); disarm first")
    core = node.core
    rate_new = float(changes.get("sample_rate", 1.0 / core.T))
    stale_setting = float(changes.get("stale_timeout", node._stale_setting))
    stale = stale_timeout_s(stale_setting, rate_new)
    p_new = None
    emulator: PassiveEmulator | None = None
    if any(k.startswith("p.") for k in changes):
        current = {n: float(node.get_parameter(f"p.{n}").value) for n in node.model.device_names}
        unknown = [k for k in changes if k.startswith("p.") and k[2:] not in current]
        if unknown:
            return False, f"rejected: unknown device parameter(s) {unknown}; allowed: p.<{node.model.device_names}>"
        current.update({k[2:]: float(v) for k, v in changes.items() if k.startswith("p.")})
        try:
            p_new = node.model.p_from_dict(current)
            # passive_emulation: the emulated devices are the new p's (an added mass is refused here)
            emulator = None if node.emulator is None else node.emulator.rebuilt(node.model, p_new)
        except (ModelError, ValueError) as exc:
            return False, f"rejected: {exc}"
    if "sample_rate" in changes:
        disagree = core.rate_disagreement(rate_new, RATE_TOLERANCE, RATE_MIN_SAMPLES)
        if disagree is not None:
            count_rejected(node)
            return False, f"rejected: {disagree}"
    new_controller = any(k in DISCRETE_CONTROLLER_PARAMS for k in changes) or p_new is not None
    K = core.K
    if new_controller:
        try:
            K = controller_from_flat(flat(node, changes), shapes(node, changes))
        except ValueError as exc:
            count_rejected(node)
            return False, f"rejected: {exc}"
    if new_controller or "design_id" in changes or "design_fingerprint" in changes:
        why = design_refusal(node, K, core.plant.p if p_new is None else p_new, changes)
        if why:
            count_rejected(node, new_controller)
            return False, f"rejected: {why}"
    settings = {k: changes.get(k, v) for k, v in node._supervision.items()}
    if not (new_controller or settings != node._supervision):  # cheap changes only: taken now
        notes: list[str] = []
        with node.lock:
            commit(node, changes, None, None, settings, rate_new, stale, notes, emulator)
        node._stale_setting = stale_setting
        return True, "; ".join(notes) or "accepted"
    job = SwitchJob(node.model, core.plant, core.K, K if new_controller else None, p_new, node._actuator,
                    node._delay, 1.0 / rate_new, str(changes.get("discretisation", core.method)),
                    core.require_stable_controller, core.anti_windup, settings, node.actuators.max_story_force)
    assert node._preparer is not None  # made at configure
    switch = PendingSwitch(node._preparer.submit(job), changes, settings, rate_new, stale, stale_setting,
                           emulator, str(changes.get("design_id", core.design_id)),
                           [node.get_parameter(n) for n in changes if node.has_parameter(n)], time.monotonic(),
                           node._samples)
    if node._sensor_sub is None:  # composed: nothing on the executor waits for it (the plant's thread samples)
        node._pending = switch
        node._switch_state = ("preparing", switch.design_id, "")
        node._switch_timer = node.create_timer(SWITCH_POLL_S, lambda: poll_switch(node))
        return True, (f"accepted, switching once prepared (design {switch.design_id}): controller/status "
                      "reports switch = switched or refused")
    try:
        result: SwitchResult | BaseException = wait_beside_hot_path(switch.future, node._sensor_sub)
    except (ValueError, RuntimeError) as exc:
        result = exc
    ok, reason = install(node, switch, result)
    node._publish_status()  # at once: the outcome as data (switch, switch_design_id), not only this answer
    return ok, reason


def poll_switch(node: ActiveControllerNode) -> None:
    """Composed: a timer on the executor (between two samples of the plant's tick) takes the prepared switch
    once it is ready and installs it; refused, the parameters pushed with it are restored."""
    switch = node._pending
    if switch is None or not switch.future.done():
        return
    if node._switch_timer is not None:
        node.destroy_timer(node._switch_timer)
        node._switch_timer = None
    node._pending = None
    try:
        result: SwitchResult | BaseException = switch_result(switch.future)
    except Exception as exc:  # noqa: BLE001 - a failed preparation is a refusal, never a crash
        result = exc
    try:
        ok, reason = install(node, switch, result)
    except Exception as exc:  # noqa: BLE001 - idem
        ok, reason = False, f"rejected: {exc}"
        node._switch_state = ("refused", switch.design_id, reason)
    if not ok:  # the parameters hold the refused values since the push was answered: the running ones back
        node._restoring = True
        try:
            node.set_parameters(switch.previous)
        finally:
            node._restoring = False
    with contextlib.suppress(Exception):  # logging must never take the node down
        text = f"switch to design {switch.design_id} ({sorted(switch.changes)}): {reason}"
        (node.get_logger().info if ok else node.get_logger().warning)(text)
    node._publish_status()  # at once: the launcher and observers see the outcome without waiting a period


def install(node: ActiveControllerNode, switch: PendingSwitch,
            result: SwitchResult | BaseException) -> tuple[bool, str]:
    """Install a prepared switch (the lock held for reference swaps only) or refuse it: ``(accepted, what was
    done or why not)``; the outcome is what ``controller/status`` reports (``switch``, and ``switch_prepare_s`` /
    ``switch_samples``: the wall time from the push to now and the samples answered meanwhile)."""
    node._switch_stats = (time.monotonic() - switch.t_submit, node._samples - switch.samples_at_submit)
    if isinstance(result, BaseException):
        reason = f"rejected: {result}"
        node._switch_state = ("refused", switch.design_id, reason)
        return False, reason
    ready, sup, inv_capacity = result
    if isinstance(ready, Validation):
        count_rejected(node)
        reason = f"rejected: {ready.reason}"
        node._switch_state = ("refused", switch.design_id, reason)
        return False, reason
    notes = []
    if ready is not None:
        notes.append(f"accepted, switching bumplessly at the next sample: {ready.validation.reason}")
    with node.lock:  # the switch: reference swaps between two samples
        if inv_capacity is not None:
            node._inv_capacity = inv_capacity
        commit(node, switch.changes, ready, sup, switch.settings, switch.rate, switch.stale, notes,
               switch.emulator)
    node._stale_setting = switch.stale_setting
    reason = "; ".join(notes) or "accepted"
    node._switch_state = ("switched", switch.design_id, "")  # core.design_id: from the next sample on
    return True, reason


def commit(node: ActiveControllerNode, changes: dict[str, Any], prepared: PreparedController | None,
           sup: Supervision | None, settings: dict[str, Any], rate_new: float, stale: float, notes: list[str],
           emulator: PassiveEmulator | None = None) -> None:
    """Install what :func:`apply_changes` prepared and the cheap changes (under :attr:`lock`)."""
    core = node.core
    if prepared is not None:
        core.install(prepared, changes.get("design_id"))
        node.fingerprint = design_fingerprint(node.model.name, node.model.p_to_dict(prepared.plant.p), prepared.K)
        if emulator is not None:
            node.emulator = emulator
            stories = ", ".join(f"story_{i + 1}" for i in emulator.stories) or "none"
            notes.append(f"passive emulation rebuilt for p ({stories})")
    if sup is not None:
        restart = any(settings[k] != node._supervision[k] for k in TRUTH_KEYS)
        core.set_limits(sup.limits)
        core.set_truth(sup.truth, restart=restart)
        node._supervision = settings
        notes.append(node._limits_text())
    if "anti_windup" in changes:
        core.set_anti_windup(changes["anti_windup"] == "conditioning")
        notes.append(f"anti_windup {changes['anti_windup']}")
    if "monitor_rate" in changes or "sample_rate" in changes:
        node.monitor_rate = float(changes.get("monitor_rate", node.monitor_rate))
        node._monitor_every = contract.monitor_every(node.monitor_rate, rate_new)
        notes.append(f"monitoring every {node._monitor_every} sample(s)")
    for name, kind in (("future_stamp_periods", float), ("fault_reset_samples", int),
                       ("require_stable_controller", bool)):  # the core's own settings, taken as they are
        if name in changes:
            setattr(core, name, kind(changes[name]))
            notes.append(f"{name} {getattr(core, name):g}" if kind is float else f"{name} {getattr(core, name)}")
    if stale != core.stale_timeout:
        core.stale_timeout = stale
        node._make_stale_timer()
        notes.append(f"stale_timeout {core.stale_timeout:g} s")


def design_refusal(node: ActiveControllerNode, K: Any, p_new: np.ndarray, changes: dict[str, Any]) -> str | None:
    """Why the design of ``changes`` (``K`` at ``p_new``) may not replace the running one (None: it may)."""
    did, fp = changes.get("design_id"), changes.get("design_fingerprint")
    return design_change_refusal(node.model, K, p_new, node.core.K, node.core.plant.p, node.core.design_id,
                                 node.fingerprint, None if did is None else str(did),
                                 None if fp is None else str(fp))



def stale_timeout_s(setting: float, rate: float) -> float:
    """The stale timeout (s) for the ``stale_timeout`` setting (0 = 5 sample periods at ``rate`` Hz)."""
    return float(setting) if setting > 0 else 5.0 / rate
