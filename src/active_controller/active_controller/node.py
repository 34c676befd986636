"""ROS 2 node ``active_controller``: runs the discretised design controller on every sensor sample.

Thin translation layer over :mod:`active_controller.core` (all numerics there) and
:class:`hybrid_common.actuation.ActuatorMap` (floor forces -> saturated story forces / tendon tensions).
Topics, units and QoS follow docs/topic_contract.md; names are the RELATIVE names of
:mod:`hybrid_common.contract` (they resolve in the node's namespace, so ``__ns`` and remaps work):

* subscribes ``structure/sensors`` (``sensor_msgs/JointState``: ``name`` = measured signal names,
  ``position`` = values in m, m/s or normalised units);
* publishes, first and for every sample, ``actuators/command`` (``effort`` = saturated story forces, N; stamp =
  the sensor stamp); then, every n-th sample (``monitor_rate``; default every sample), the monitoring topics
  ``actuators/tendon_tension`` (tendon models only, tensions in N) and ``controller/floor_forces`` (the design's
  ``u``, N, before device mapping); ``controller/status`` (``DiagnosticArray``, ``count.<kind>`` for every fault
  kind of :data:`active_controller.core.FAULT_REASONS`) at ``contract.STATUS_RATE_HZ``;
* writes ``summary_file`` (JSON, :data:`active_controller.accounting.SUMMARY_KEYS`) at exit.

Composed with the plant interface in one process (``composed=True``, :mod:`hybrid_testbed.control_host`), samples
come in through :meth:`ActiveControllerNode.on_local_sample`, commands go back through ``local_plant`` (the same
serialized messages, no DDS) and ``actuators/command`` is published at the monitoring rate.

Parameters: the table :data:`active_controller.parameters.CONTROLLER_PARAMETERS` (names, units, ranges,
descriptions; read-only rows are refused at runtime by rclpy, dynamic rows validated in the on-set callback),
plus the model-derived ``p.<device>`` and ``Ac``/``Bc``/``Cc``/``Dc`` (row-major flattened doubles) with
``Ac_shape``... (``[rows, cols]``).  A new controller (set the eight matrix parameters together with
``set_parameters_atomically``), rate or discretisation is validated (continuous and sampled closed loop with the
model at the design's ``p``) and either rejected with the reason, keeping the old one, or switched to bumplessly
at the next sample; the preparation runs beside the hot path (:mod:`active_controller.off_hot_path`).
"""

from __future__ import annotations

import array
import math
import random
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hybrid_common.actuation import ActuationError, ActuatorMap
from hybrid_common.arming import SAFE_HOLD, ArmGate, ramp_samples
from hybrid_common.atomic_files import write_json_atomically
from hybrid_common.cdr import (
    CdrError,
    JointStateDecoder,
    JointStateTemplate,
    StatusEntry,
    decode_joint_state,
    encode_diagnostic_array,
)
from hybrid_common.controller_params import (
    MATRICES,
    controller_from_flat,
    controller_to_flat,
    design_fingerprint,
)
from hybrid_common.deferred_log import FLUSH_PERIOD_S, DeferredLog
from hybrid_common.design_io import load_design
from hybrid_common.errors import StartupError
from hybrid_common.lifecycle import START_NAMES, ManagedNode
from hybrid_common.model import ModelError, load_model
from hybrid_common.params import declare_table, run_id_value
from hybrid_common.ros_runtime import (
    clock_now_ns,
    node_argument_parser,
    parse_node_command_line,
    refuse_undeclared_parameters,
    run_node,
)
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from sensor_msgs.msg import JointState

from active_controller import node_parameters, node_reports
from active_controller.accounting import Accounting
from active_controller.core import (
    EVENT_REPEAT,
    RUNNING,
    ControlCore,
    StepResult,
)
from active_controller.node_parameters import stale_timeout_s
from active_controller.off_hot_path import (
    PendingSwitch,
    Preparer,
)
from active_controller.parameters import CONTROLLER_PARAMETERS, RATE_MIN_SAMPLES, RATE_TOLERANCE
from active_controller.passive_emulation import PassiveEmulator
from active_controller.plausibility import story_force_capacity
from active_controller.supervision import (
    SUPERVISION_KEYS,
    derive_supervision,
    limits_text,
)
from active_controller.validation import (
    PlantContext,
    actuator_and_delay,
    describe_actuator,
)
from hybrid_common import contract

#: Composed: the hot path's own CPU time is measured on this fraction of the samples, drawn at random (an unbiased
#: estimate whatever the monitoring decimation; ``cpu_percent`` of the summary): one measurement reads the thread's
#: CPU clock four times, a system call each, 5-10 us on a loaded VM (``benchmarks/bench_hot_path_cpu.py``).
CPU_SAMPLED_FRACTION = 0.125

class ActiveControllerNode(ManagedNode):
    """The controller node (see module docstring)."""

    def __init__(self, composed: bool = False) -> None:
        """``composed``: hosted in the plant's process (:mod:`hybrid_testbed.control_host`): samples come in through
        :meth:`on_local_sample` and commands go out through :attr:`local_plant` (no ``structure/sensors``
        subscription; ``actuators/command`` is still published, at the monitoring rate, for observers)."""
        super().__init__(contract.NODE_CONTROLLER)
        self.composed = composed
        #: the hot path's log lines, written by the executor (rclpy's logger costs a period's slack per call)
        self.hot_log = DeferredLog(self.get_logger())
        self.create_timer(FLUSH_PERIOD_S, self.hot_log.flush)
        #: the in-process plant's command input (serialized ``actuators/command``), set by the host
        self.local_plant: Callable[[bytes], None] | None = None
        #: serialises the executor's callbacks with the hot path when that runs on the plant's reader thread
        self.lock = threading.RLock()
        self._last_cmd_data: bytes | None = None
        self._plant_cpu_s = 0.0
        self._handoff_t = 0.0
        self._cpu_own_s = 0.0  # composed: CPU time (s) of the hot path on the plant's thread, the plant's share out,
        self._cpu_timed = 0  # over this many samples (drawn: CPU_SAMPLED_FRACTION) of
        self._cpu_samples = 0  # these
        self._cpu_pick = random.Random(0x15).random
        self._timing = False  # the sample being answered is one of the timed ones
        self._preparer: Preparer | None = None
        self._pending: PendingSwitch | None = None  # composed: the switch being prepared (answered already)
        self._switch_timer: Timer | None = None
        self._restoring = False
        #: the last switch: (``off_hot_path.SWITCH_STATES`` entry, its design id, the refusal's reason)
        self._switch_state = ("none", "", "")
        self._switch_stats = (0.0, 0)  # the last switch: wall time (s) from push to outcome, samples answered meanwhile
        refuse_undeclared_parameters(self)
        self.start_lifecycle(autostart=False if composed else None)

    def configure_node(self) -> None:
        """Lifecycle configure: load the design (and the ``model`` override), check it against the model,
        discretise and validate ``K``, declare the model-derived parameters and create the topics and timers."""
        composed = self.composed
        first = declare_table(self, [r for r in CONTROLLER_PARAMETERS if r.name in ("design_file", "model")])
        design_file, model_name = first["design_file"], first["model"]
        if not design_file:
            raise StartupError("parameter design_file: path of a design file is required")
        try:
            design = load_design(design_file)
            model = design.model
            if model_name:
                model = load_model(model_name)
                if model.sensor_names != design.inputs or model.input_names != design.outputs:
                    raise StartupError(f"model {model_name!r}: sensors {model.sensor_names} / inputs "
                                       f"{model.input_names} differ from the design's {design.inputs} / "
                                       f"{design.outputs}")
            p = model.p_from_dict(design.data.get("p", {}))
            self.actuators = ActuatorMap(model)
        except (OSError, ModelError, ActuationError, KeyError) as exc:
            raise StartupError(f"design_file {design_file!r}: {exc}") from exc
        self.model = model
        self.acct = Accounting()
        self._n_reports = 0
        self._samples = 0
        values = declare_table(self, [r for r in CONTROLLER_PARAMETERS if r.name not in first
                                      and r.name not in START_NAMES],
                               overrides={"design_id": design.design_id})
        rate = float(values["sample_rate"])
        # the passive parameters the controller is validated against (pushed with K by the design node)
        for name, value in model.p_to_dict(p).items():
            self.declare_parameter(f"p.{name}", float(value))
        try:
            p = model.p_from_dict({n: float(self.get_parameter(f"p.{n}").value) for n in model.device_names})
        except (ModelError, TypeError, ValueError) as exc:
            raise StartupError(f"parameter p.*: {exc}") from exc
        flat, shapes = controller_to_flat(design.controller)
        for k in MATRICES:
            self._declare_typed(k, Parameter.Type.DOUBLE_ARRAY, flat[k])
            self._declare_typed(f"{k}_shape", Parameter.Type.INTEGER_ARRAY, shapes[k])
        stale = stale_timeout_s(values["stale_timeout"], rate)
        try:  # the actuator model and delay every K is validated with
            self._actuator, self._delay = actuator_and_delay(
                values["actuator_tau"], values["actuator_omega_n"], values["actuator_zeta"], values["transport_delay"],
                values["evaluation_model"])
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        if self._actuator.order or self._delay:
            self.get_logger().info(f"K validated with {describe_actuator(self._actuator)} and a "
                                   f"{self._delay * 1e3:.3g} ms transport delay")
        cap = story_force_capacity(model, p, self.actuators.max_story_force)
        self._inv_capacity = np.divide(1.0, cap, out=np.zeros_like(cap), where=cap > 0)
        self._supervision = {k: values[k] for k in SUPERVISION_KEYS}
        try:
            K = controller_from_flat(node_parameters.flat(self), node_parameters.shapes(self))
            validation_plant = PlantContext(model, p, self._actuator, self._delay)
            sup = derive_supervision(validation_plant, K, 1.0 / rate, self._supervision)
            self.core = ControlCore(validation_plant, K, 1.0 / rate, values["discretisation"], stale,
                                    values["design_id"], self.actuators.command,
                                    require_stable_controller=values["require_stable_controller"],
                                    limits=sup.limits, feedback=self._feedback,
                                    anti_windup=values["anti_windup"] == "conditioning",
                                    fault_reset_samples=values["fault_reset_samples"],
                                    future_stamp_periods=values["future_stamp_periods"])
            self.core.set_truth(sup.truth)
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        self.fingerprint = design_fingerprint(model.name, model.p_to_dict(p), K)  # of the design in force
        if values["design_fingerprint"] not in ("", self.fingerprint):
            raise StartupError(f"design_fingerprint {values['design_fingerprint']!r}: the design in force (model "
                               f"{model.name}, its p and K) has {self.fingerprint}")
        self.set_parameters([Parameter("design_fingerprint", Parameter.Type.STRING, self.fingerprint)])
        if self._preparer is None:  # the worker process of controller switches (started now: imports take ~1 s)
            self._preparer = Preparer()
            if self._preparer.fallback_reason:
                self.get_logger().warning(self._preparer.fallback_reason)
        self._stale_setting = float(values["stale_timeout"])  # 0 = 5 sample periods, follows sample_rate
        self.summary_file = values["summary_file"]
        self.run_id = run_id_value(values)
        frame_id = contract.command_frame_id(self.run_id)  # the commands carry the run id (docs/topic_contract.md)
        self.monitor_rate = float(values["monitor_rate"])
        self._monitor_every = contract.monitor_every(self.monitor_rate, rate)
        self._monitor_count = 0
        # preallocated messages: the hot path fills their stamp and effort buffers (no per-sample allocation)
        self._msg_cmd, self._cmd_effort = _message(self.actuators.names, frame_id)
        self._msg_u, self._u_effort = _message(model.input_names)
        self._msg_tension, self._tension_effort = _message(self.actuators.tendon_names)
        self.add_on_set_parameters_callback(lambda params: node_parameters.on_set_parameters(self, params))

        qos = contract.qos()
        self.pub_cmd = self.create_publisher(JointState, contract.COMMAND, qos)
        self.pub_tension = self.create_publisher(JointState, contract.TENDON_TENSION, qos)
        self.pub_u = self.create_publisher(JointState, contract.FLOOR_FORCES, qos)
        self.pub_status = self.create_publisher(DiagnosticArray, contract.CONTROLLER_STATUS, contract.history_qos())
        self.pub_shadow = self.create_publisher(JointState, contract.SHADOW_COMMAND, qos)
        self.emulator: PassiveEmulator | None = None
        self._passive = np.zeros(len(self.actuators.names))
        if values["passive_emulation"]:
            try:
                self.emulator = PassiveEmulator(model, p, values["passive_force_limit"] or math.inf)
            except ValueError as exc:
                raise StartupError(f"passive_emulation: {exc}") from None
            self.pub_passive = self.create_publisher(JointState, contract.PASSIVE_FORCES, qos)
            self._msg_passive, self._passive_effort = _message(self.actuators.names, frame_id)
        self.gate = ArmGate(ramp_samples(values["disarm_ramp_s"], rate))
        self.serialized_io = bool(values["serialized_io"])
        if self.serialized_io or composed:  # raw CDR in and out: no message conversion (benchmarks/bench_cdr.py)
            self._sensor_decoder = JointStateDecoder("ground", model.sensor_names)
            self._cmd_template = JointStateTemplate(frame_id, self.actuators.names, "effort")
        self._sensor_sub: Any = None  # composed: none (the hot path is on the plant's thread)
        if not composed:  # composed, samples arrive in-process (on_local_sample)
            callback = self._on_sensors_raw if self.serialized_io else self._on_sensors
            self._sensor_sub = self.create_subscription(JointState, contract.SENSORS, callback, qos,
                                                        raw=self.serialized_io)
        self._stale_timer: Timer | None = None
        self._make_stale_timer()
        #: ``controller/status`` messages published (the summary's ``status_published``: the launcher checks a
        #: recording against it)
        self.status_published = 0
        self.create_timer(1.0 / contract.STATUS_RATE_HZ, self._publish_status)
        self._last_period_warning = -math.inf
        self._last_fault_log = -math.inf
        self.counts_internal = 0
        v = self.core.validation
        assert v.discrete is not None  # an accepted controller has its discretisation
        self.get_logger().info(
            f"design {self.core.design_id!r} from {design_file}: model {model.name}, "
            f"{v.discrete.n_states} controller states, {self.core.method} at {rate:g} Hz; {v.reason}; "
            f"{self._limits_text()}")

    # --- lifecycle: arming ------------------------------------------------------------------

    def arm(self) -> None:
        """Lifecycle activate: the law's commands go to the plant from the next sample."""
        with self.lock:
            self.gate.arm()

    def disarm(self) -> None:
        """Lifecycle deactivate: the commands ramp to zero over ``disarm_ramp_s``, then shadow."""
        with self.lock:
            self.gate.disarm()

    def mode(self) -> str:
        """``armed``, ``disarming``, ``shadow`` or ``safe_hold`` (the safety supervisor holds zero force)."""
        return self.gate.mode if self.core.state == RUNNING else SAFE_HOLD

    # --- plausibility and saturation feedback --------------------------------------------------

    def _limits_text(self) -> str:
        truth = self.core.truth
        return (limits_text(self.core.plausibility.limits if self.core.plausibility is not None else None)
                + "; sensor checks: " + (truth.settings.describe() if truth is not None else "off"))

    def _feedback(self, cmd: Any) -> tuple[np.ndarray, float]:
        """Applied floor forces (control floors, N) of a saturated command, and its overload ratio."""
        overload = float(np.maximum.reduce(np.abs(cmd.requested) * self._inv_capacity)) if len(cmd.requested) else 0.0
        return self.actuators.Tc @ cmd.achieved, overload

    # --- parameters -----------------------------------------------------------------------

    def _declare_typed(self, name: str, typ: Any, default: list) -> None:
        param = self.declare_parameter(name, typ)
        if param.value is None:  # no override given: the design's value
            self.set_parameters([Parameter(name, typ, list(default))])

    # --- timers ---------------------------------------------------------------------------

    def _make_stale_timer(self) -> None:
        if self._stale_timer is not None:
            self.destroy_timer(self._stale_timer)
        self._stale_timer = self.create_timer(max(self.core.stale_timeout / 2.0, 0.005), self._check_stale)

    def _now(self) -> float:
        return clock_now_ns(self.get_clock()) * 1e-9

    def _check_stale(self) -> None:
        with self.lock:
            self._check_stale_locked()

    def _check_stale_locked(self) -> None:
        was = self.core.state
        if self.core.check_stale(self._now()):
            if was == RUNNING:
                self.hot_log.warning(f"safe_hold: {self.core.hold_reason}; commanding zero force")
            if self.core.last_valid_now is not None:
                r = self.core.zero_command()
                now = self.get_clock().now().to_msg()
                if self.local_plant is None:  # over the topic: a plant that still has samples holds zero force
                    self._publish_command(r, now.sec, now.nanosec)
                else:  # composed, the plant is the one whose samples stopped: its own watchdog zeroes the force
                    # (a zero command answering no sample would only be counted there as stale); observers see it
                    self._last_cmd_data = self._cmd_template.encode(now.sec, now.nanosec, r.actuators.achieved)
                self._publish_monitoring(r)

    def _publish_status(self) -> None:
        """``controller/status``: the core's state read under :attr:`lock`, the latency figures and the publication
        outside it (composed, the hot path waits for the lock), serialized here (:func:`encode_diagnostic_array`:
        the thread that answers the samples waits for whatever holds the interpreter, and rclpy's conversion of a
        message object of 60-70 key/values took 0.3-0.7 ms)."""
        with self.lock:
            values = self._status_values()
        recent = self.acct.recent_us()
        if recent is not None:  # own latency: sensor callback entry to command publication, last samples
            values.update({f"latency_us.{k}": (f"{v:.1f}" if k != "samples" else str(int(v)))
                           for k, v in recent.items()})
        values.update({"samples": str(self._samples), "commands": str(self.acct.commands),
                       "monitor_every": str(self._monitor_every)})
        running = values["state"] == RUNNING
        status = StatusEntry(ord(DiagnosticStatus.OK if running else DiagnosticStatus.WARN), "active_controller",
                             values["state"] if running else f"{values['state']}: {values['hold_reason']}",
                             values["design_id"], list(values.items()))
        ns = self.get_clock().now().nanoseconds
        self.pub_status.publish(encode_diagnostic_array(ns // 1_000_000_000, ns % 1_000_000_000, "", [status]))
        self.status_published += 1

    def _status_values(self) -> dict[str, str]:
        """The core's state as the status topic's key/values (called under :attr:`lock`;
        :func:`active_controller.node_reports.status_values`)."""
        return node_reports.status_values(self)

    # --- samples --------------------------------------------------------------------------

    def _on_sensors(self, msg: JointState) -> None:
        """The hot path on message objects: one sample in, its command out first."""
        t_arrival = time.perf_counter()
        self._answer(t_arrival, msg.header.stamp.sec, msg.header.stamp.nanosec, msg.name, msg.position)

    def on_local_sample(self, data: bytes) -> None:
        """Composed: one serialized ``structure/sensors`` sample from the in-process plant (its thread holds
        :attr:`lock`); the command goes back through :attr:`local_plant` before this returns.  The CPU time spent
        here, less the plant's own handling of the command, is the controller's (``cpu_percent``), measured on a random
        :data:`CPU_SAMPLED_FRACTION` of the samples (:attr:`cpu_own_s`)."""
        if not self.configured:  # unconfigured: no law to answer with (the plant's watchdog holds zero force)
            return
        self._cpu_samples += 1
        self._timing = self._cpu_pick() < CPU_SAMPLED_FRACTION
        if not self._timing:
            self._on_sensors_raw(data)
            return
        t0 = time.thread_time()
        self._plant_cpu_s = 0.0
        self._on_sensors_raw(data)
        self._cpu_own_s += time.thread_time() - t0 - self._plant_cpu_s
        self._cpu_timed += 1

    @property
    def cpu_own_s(self) -> float:
        """Composed: the hot path's own CPU time so far (s), estimated from the timed samples
        (:data:`CPU_SAMPLED_FRACTION`; 0 before the first)."""
        return self._cpu_own_s * self._cpu_samples / self._cpu_timed if self._cpu_timed else 0.0

    def _on_sensors_raw(self, data: bytes) -> None:
        """The hot path with ``serialized_io``: the sample decoded from CDR (the fast path when the plant sends
        the model's names in model order; any other layout through the general decode, which the core then
        judges; an undecodable message is a malformed sample)."""
        t_arrival = time.perf_counter()
        fast = self._sensor_decoder.fast(data)
        if fast is not None:
            self._answer(t_arrival, fast[0], fast[1], self.model.sensor_names, fast[2])
            return
        try:
            d = decode_joint_state(data)
        except CdrError:
            self._answer(t_arrival, 0, 0, [], [])
            return
        self._answer(t_arrival, d.sec, d.nanosec, d.names, d.position)

    def _answer(self, t_arrival: float, sec: int, nanosec: int, names: Any, values: Any) -> None:
        """Compute and publish the command answering one sample, then monitoring (decimated) and logging."""
        try:
            r = self.core.on_sample(names, values, sec + nanosec * 1e-9, self._now(), defer_advance=True)
        except Exception as exc:  # noqa: BLE001 - never die on a message
            self.counts_internal += 1
            self.core.last_reason = f"internal error: {exc}"
            self.hot_log.error(f"sensor sample handling failed ({exc}); commanding zero force")
            r = self.core.zero_command()
        factor = self.gate.step()  # 1 armed, 0 in shadow, the ramp while disarming
        if self.emulator is not None:  # the emulated passive story forces of a valid sample (else none)
            self._passive = self._emulated(r, names, values)
        try:
            try:
                self._publish_command(r, sec, nanosec, factor, self._passive if self.emulator is not None else None)
            finally:
                self.core.complete()  # the state update, now that the command is out
            if EVENT_REPEAT in r.events:  # the last sample again (start handshake): its command again, nothing more
                return
            # own latency: callback entry -> command published (composed: -> handed to the in-process plant)
            done = self._handoff_t if self.local_plant is not None else time.perf_counter()
            self.acct.record(done - t_arrival)
            self._after_command(r, factor)
        except Exception as exc:  # noqa: BLE001 - never die on a message
            self.counts_internal += 1
            self.core.last_reason = f"internal error while publishing: {exc}"

    def _after_command(self, r: StepResult, factor: float = 1.0) -> None:
        """Accounting, decimated monitoring (and, not armed, the shadow command) and logging once the command is
        out."""
        if self._samples == 0:
            self.acct.start_window()
        self._samples += 1
        k, every = self._monitor_count, self._monitor_every
        if factor != 1.0 and contract.monitor_due(k, every, contract.SHADOW_COMMAND):
            self._cmd_effort[0][:] = r.actuators.achieved  # what the law would command (saturated story forces)
            self._msg_cmd.effort = self._cmd_effort[1]
            self.pub_shadow.publish(self._msg_cmd)
        self._publish_monitoring(r, k, every, factor)
        if self.emulator is not None and contract.monitor_due(k, every, contract.PASSIVE_FORCES):
            self._passive_effort[0][:] = self._passive * factor  # as commanded
            self._msg_passive.header.stamp = self._msg_cmd.header.stamp
            self._msg_passive.effort = self._passive_effort[1]
            self.pub_passive.publish(self._msg_passive)
        self._monitor_count += 1
        self._report(r)

    def _emulated(self, r: StepResult, names: Any, values: Any) -> np.ndarray:
        """``passive_emulation``: the emulated story forces (N, per actuator) from a valid sample's values (zero for a
        faulty one: its measurement is not trusted)."""
        if not r.ok or self.emulator is None:
            return np.zeros(len(self.actuators.names))
        if names is self.model.sensor_names or list(names) == self.model.sensor_names:
            y = np.asarray(values, dtype=float)
        else:
            by_name = dict(zip(names, values))
            y = np.array([float(by_name[n]) for n in self.model.sensor_names])
        return self.emulator.story_forces(y)

    def _report(self, r: StepResult) -> None:
        self._n_reports += 1
        if r.ok and not r.events and self._n_reports % 100:  # the hot path: nothing to log
            return
        now = self._now()
        if not r.ok and now - self._last_fault_log > 1.0:
            self._last_fault_log = now
            self.hot_log.warning(f"faulty sensor sample ({r.reason}); zero force commanded")
        for e in r.events:
            self.hot_log.info(e)
        warn = self.core.period_mismatch(RATE_TOLERANCE, RATE_MIN_SAMPLES)
        if warn is not None and now - self._last_period_warning > 5.0:
            self._last_period_warning = now
            self.hot_log.warning(warn)

    def _publish_command(self, r: StepResult, sec: int, nanosec: int, factor: float = 1.0,
                         passive: np.ndarray | None = None) -> None:
        """``actuators/command`` (saturated story forces, N, plus the emulated ``passive`` ones, times the arming
        ``factor``) with the sensor stamp: pre-serialized CDR with ``serialized_io``, else the preallocated
        message."""
        forces = r.actuators.achieved if passive is None else r.actuators.achieved + passive
        forces = forces if factor == 1.0 else forces * factor
        m = self._msg_cmd
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec  # the stamp monitoring topics carry too
        if self.local_plant is not None:  # composed: handed to the plant in-process (published at monitor rate)
            data = self._cmd_template.encode(sec, nanosec, forces)
            self._last_cmd_data = data
            self._handoff_t = time.perf_counter()
            if self._timing:  # the plant's share of a timed sample's CPU time
                t0 = time.thread_time()
                self.local_plant(data)
                self._plant_cpu_s = time.thread_time() - t0
            else:
                self.local_plant(data)
        elif self.serialized_io:
            self.pub_cmd.publish(self._cmd_template.encode(sec, nanosec, forces))
        else:
            self._cmd_effort[0][:] = forces
            m.effort = self._cmd_effort[1]
            self.pub_cmd.publish(m)
        self.acct.commands += 1

    def _publish_monitoring(self, r: StepResult, k: int = 0, every: int = 1, factor: float = 1.0) -> None:
        """``controller/floor_forces`` (the design's u, N, times the arming factor: what is commanded) and, for
        tendons, ``actuators/tendon_tension`` (N);
        composed, also the command just handed to the plant on ``actuators/command``; at sample ``k`` of a
        decimation to every ``every``-th sample, each topic at its phase (``contract.monitor_due``)."""
        due = contract.monitor_due
        if (self.local_plant is not None and self._last_cmd_data is not None
                and due(k, every, contract.COMMAND)):
            self.pub_cmd.publish(self._last_cmd_data)
        stamp = self._msg_cmd.header.stamp
        if self._msg_tension.name and due(k, every, contract.TENDON_TENSION):  # (tendon_names builds a list)
            self._tension_effort[0][:] = r.actuators.tensions[self.actuators.is_tendon].ravel()
            t = self._msg_tension
            t.header.stamp = stamp
            t.effort = self._tension_effort[1]
            self.pub_tension.publish(t)
        if not due(k, every, contract.FLOOR_FORCES):
            return
        self._u_effort[0][:] = r.u if factor == 1.0 else r.u * factor
        f = self._msg_u
        f.header.stamp = stamp
        f.effort = self._u_effort[1]
        self.pub_u.publish(f)

    # --- summary ----------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        """The run's facts for the summary file (:func:`active_controller.node_reports.summary`)."""
        return node_reports.summary(self)

    def destroy_node(self) -> None:
        """Stop the preparing worker process, write the hot path's last log lines, then destroy the node."""
        if self._preparer is not None:
            self._preparer.shutdown()
        self.hot_log.flush()
        super().destroy_node()

    def write_summary(self) -> None:
        """Write the summary file (if ``summary_file`` is set); a failure is logged, never raised."""
        if not self.configured or not self.summary_file:
            return
        try:
            write_json_atomically(self.summary_file, self.summary())
        except (OSError, TypeError, ValueError) as exc:
            print(f"active_controller: cannot write summary_file {self.summary_file!r}: {exc}", file=sys.stderr)


def _message(names: list[str], frame_id: str = contract.FRAME_ID) -> tuple[JointState, tuple[np.ndarray, array.array]]:
    """A JointState with ``names`` and ``frame_id`` (``ground``; commands: the run's,
    ``contract.command_frame_id``), and its effort buffer (numpy view, array.array)."""
    m = JointState()
    m.header.frame_id = frame_id
    m.name = list(names)
    buf = array.array("d", bytes(8 * len(names)))
    return m, (np.frombuffer(buf, dtype=float), buf)



def main(args: list[str] | None = None) -> int:
    """Entry point ``active-controller``: exit 0 on SIGINT/SIGTERM, 2 when the node cannot start (``--help``: the
    parameter table)."""
    parse_node_command_line(node_argument_parser("active-controller", __doc__.splitlines()[0], CONTROLLER_PARAMETERS),
                            args)
    return run_node(ActiveControllerNode, "active_controller: cannot start", args, startup_errors=(StartupError,),
                    on_close=lambda node: node.write_summary(),
                    events_executor=lambda node: node.use_events_executor)


if __name__ == "__main__":
    sys.exit(main())
