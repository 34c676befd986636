"""``testbed_bridge`` ROS 2 node: a real (or fake) testbed DAQ behind the plant-side topic contract.

On the ROS side it offers exactly what ``structure_sim`` offers (``docs/topic_contract.md``: same names, types,
QoS, units, signs and stamps); on the DAQ side it speaks the UDP protocol of
:mod:`structure_sim.daq_codec` (``docs/daq_protocol.md``):

* each new, intact sensor frame **from the DAQ's address** (``daq_host`` : ``daq_source_port``, default the
  ``daq_port``) -> ``structure/sensors``, ``structure/ground_acceleration`` and, when the channel map carries the
  true response, ``structure/response`` (``/clock`` first in ``clock: sim`` mode); lost, duplicated, late
  (reordered), replayed, corrupt, wrongly sized or foreign datagrams are counted and never published; a jump in
  the sequence numbers needs ``resync_frames`` consecutive in-order frames (:class:`~.daq_receiver.Receiver`);
* each ``actuators/command`` -> one actuator frame: the command is validated like the simulator does
  (:class:`structure_sim.plant_loop.PlantLoop`: malformed -> counted, **zero** force sent; story forces clipped
  to the model's actuator limits, counted), scaled by the channel map, with ``ref_seq``/timestamp of the sensor
  frame whose stamp it carries; a command answering no sensor frame of the watchdog's window is *stale*:
  counted, not forwarded;
* command watchdog (:class:`~.watchdog.CommandWatchdog`, on the DAQ's sample clock = delivered sensor frames):
  when the last forwarded command is older than ``command_timeout``, one "no command" frame (``ref_seq`` =
  ``NO_REF``, zero force) goes out at once (counted, logged once per episode);
* no sensor frame for ``stale_periods`` sample periods -> warning, counted, nothing published until the DAQ
  delivers again (the controller then goes safe by its own staleness rule);
* once ``wait_for_subscribers`` subscribers are on ``structure/sensors``, one of them the ``start_gate`` node if
  one is named, a keep-alive frame (``NO_REF``, **zero** force, never a repeated one) goes out every
  ``keepalive_period`` s when nothing else went out meanwhile; the fake DAQ starts its record on the first.
  With ``lockstep``, the start handshake (:class:`~.plant_messages.StartHandshake`): the first sensor sample is
  published again every ``start_repeat_period`` s until this run's answer to it is forwarded (later answers to
  its copies are counted, not forwarded) or the DAQ sends its next frame;
* with ``pretest``, once it is ready: the check and tare phases at rest (:mod:`.daq_session`, :mod:`.pretest`),
  every frame answered with zero force and none handed to the controller; a failed check ends the run before
  any force is commanded; then the frames go to the controller tared.  The run ends after ``run_s`` or when the
  DAQ is silent for ``end_gap_s`` (with or without ``pretest``; lock-step: silent while it owes the next frame,
  i.e. from the answer to its newest frame on, so a controller slower than ``end_gap_s`` does not end the run, and
  never during the start handshake): one "no command" frame, the final ``structure/realtime_status`` (the whole
  record's figures, the summary's ``realtime``), then the node asks to exit;
* ``record_file``: the control PC's own record (:class:`~.control_record.ControlRecord`, one row per frame used),
  written at exit, and its real-time accounting (``realtime``: host-late, DAQ-late) in the summary;
* at exit: ``testbed_bridge summary: {...}`` on stdout and, with ``summary_file``, the same JSON written
  atomically (``hybrid_common.contract.PLANT_SUMMARY_KEYS``).

Parameters: the table :data:`structure_sim.parameters.BRIDGE_PARAMETERS` (name, default, unit, range,
description; ``docs/parameters.md``).  Topics are the relative names of :mod:`hybrid_common.contract`.

The UDP socket is non-blocking and read by one reader thread as frames arrive (it waits at most ``poll_period``,
then checks staleness); a lock serialises it with the executor's callbacks.  Composed with the controller
(:mod:`hybrid_testbed.control_host`), the reader thread runs the whole hot path: frame -> controller -> actuator frame.
"""

from __future__ import annotations

import json
import math
import select
import socket
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from hybrid_common.arming import ramp_samples
from hybrid_common.atomic_files import write_json_atomically
from hybrid_common.cdr import JointStateTemplate
from hybrid_common.constants import DEFAULT_SAMPLE_RATE_HZ
from hybrid_common.deferred_log import FLUSH_PERIOD_S, DeferredLog
from hybrid_common.design_io import resolve_model
from hybrid_common.errors import StartupError
from hybrid_common.hot_path_thread import mark_hot_path_thread
from hybrid_common.lifecycle import START_NAMES, ManagedNode
from hybrid_common.model import BuildingModel, ModelError
from hybrid_common.params import check, declare_table, find, run_id_value
from hybrid_common.ros_runtime import (
    clock_now_ns,
    node_argument_parser,
    parse_node_command_line,
    refuse_undeclared_parameters,
    run_node,
)
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hybrid_common import contract

from .control_record import ControlRealtimeCounter, ControlRecord, control_realtime
from .daq_channels import ChannelMapError, load_channel_map
from .daq_codec import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, SEQ_MOD, encode, load_key, new_link_id
from .daq_network import enable_receive_timestamps, is_loopback, receive
from .daq_receiver import Receiver
from .daq_session import DaqSession
from .parameters import BRIDGE_PARAMETERS
from .plant_loop import PlantLoop
from .plant_messages import (
    WARN_INTERVAL_S,
    CommandInput,
    StartHandshake,
    ground_message,
    response_message,
    start_missing,
)
from .plant_record import ignore_stop_signals
from .pretest import MODE_CHECK, MODE_TARE, TareLimits
from .realtime_publisher import RealtimeStatusPublisher
from .watchdog import CommandWatchdog


class TestbedBridgeNode(ManagedNode):
    """The bridge (see module docstring).  A lifecycle node (:class:`hybrid_common.lifecycle.ManagedNode`):
    configure loads the model and checks the channel map against it, binds the socket and starts the reader;
    the commands' forces reach the DAQ only while it is active (armed; inactive: zero force); deactivated, they
    ramp to zero over ``disarm_ramp_s``.  The gate is the session's (:attr:`DaqSession.gate`), stepped per run-phase
    sensor frame with the DAQ's sample index: with ``pretest`` the checks and the tare come first, zero force."""

    def __init__(self, composed: bool = False) -> None:
        """``composed``: the controller runs in this process (:mod:`hybrid_testbed.control_host`): each sensor frame
        goes to :attr:`local_controller` on the reader thread, its command comes back through
        :meth:`on_local_command` before the next frame is read, and no ``actuators/command`` subscription is made
        (commands from other processes cannot reach the DAQ); ``structure/sensors`` is published at the monitoring
        rate for observers."""
        super().__init__("testbed_bridge")
        refuse_undeclared_parameters(self)
        #: the reader thread's log lines, written by the executor (rclpy's logger costs a period's slack per call)
        self.hot_log = DeferredLog(self.get_logger())
        self.create_timer(FLUSH_PERIOD_S, self.hot_log.flush)
        self.composed = composed
        #: the in-process controller's sample input (serialized ``structure/sensors``), set by the host
        self.local_controller: Callable[[bytes], None] | None = None
        self.exit_requested = False
        self._waiter: threading.Thread | None = None  # the reader thread, from configure on (with ``sock``)
        self.lock = threading.RLock()  # re-entered when composed: frame -> controller -> command -> DAQ
        self.start_lifecycle(autostart=False if composed else None)

    def configure_node(self) -> None:
        """Lifecycle configure: the model, the channel map checked against it, the socket, the topics, the
        reader thread."""
        composed = self.composed
        self.param_values = param_values = declare_table(
            self, [r for r in BRIDGE_PARAMETERS if r.name not in START_NAMES])
        self.model = self._load_model()
        rate = param_values["sample_rate"] or DEFAULT_SAMPLE_RATE_HZ
        self.dt = 1.0 / rate
        allow_remote = param_values["allow_remote"]
        self.daq_addr = (param_values["daq_host"], param_values["daq_port"])
        listen = (param_values["listen_host"], param_values["listen_port"])
        for what, (host, _port) in (("daq", self.daq_addr), ("listen", listen)):
            if not allow_remote and not is_loopback(host):
                raise StartupError(f"{what}_host: {host!r} is not a loopback address; set allow_remote:=true "
                                   "to talk to a DAQ on the network")
        self.cmap = load_channel_map(param_values["channel_map"], self.model,
                                     with_response=param_values["response_channels"])
        self.stale_timeout = param_values["stale_periods"] * self.dt
        self.clock_mode = param_values["clock"]
        self.lockstep = param_values["lockstep"]
        if self.lockstep:
            self.clock_mode = "sim"
            if composed:
                raise StartupError("lockstep: a composed bridge runs free on the DAQ's clock (lockstep:=false)")
            if param_values["pretest"]:  # the checks measure a free-running DAQ: its rate, its round trip at rest
                raise StartupError("pretest: the pre-test checks need a free-running DAQ (a lock-step DAQ steps on "
                                   "the answers: it has no frame rate of its own to check); pretest:=false or "
                                   "lockstep:=false")
        self.wait_for = param_values["wait_for_subscribers"]
        self.start_gate = str(param_values["start_gate"])
        self.keepalive_period = param_values["keepalive_period"]
        # lock-step: the first sample again until this run's answer; bounded by the DAQ (its next frame)
        self.handshake = StartHandshake(param_values["start_repeat_period"], math.inf)
        self._last_sensors: Any = None  # the last structure/sensors message published (bytes or JointState)
        poll_period = param_values["poll_period"]

        # command validation, clipping and the held force: exactly the simulator's (no integration used)
        self.loop = PlantLoop(self.model, self.dt, np.zeros(1), record=False)
        try:
            self.watchdog = CommandWatchdog(self.dt, param_values["command_timeout"])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.received_seq: int | None = None  # newest sensor frame's seq when the last command was forwarded
        self._newest_seq: int | None = None
        self._episodes_logged = 0
        self.summary_file = param_values["summary_file"]
        self.daq_source = self._daq_source(self.daq_addr[0], param_values["daq_source_port"] or self.daq_addr[1])
        key_file = param_values["daq_key_file"]
        try:
            self.key = load_key(key_file, "daq_key_file") if key_file else None
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.link = new_link_id()  # this bridge's link id, in every actuator frame (docs/daq_protocol.md)
        self.rx = Receiver(SENSOR_FRAME, self.cmap.n_sensor, resync_frames=param_values["resync_frames"],
                           key=self.key)
        self.sock = socket.socket(socket.AF_INET6 if ":" in listen[0] else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(listen)
        except OSError as exc:
            self.sock.close()
            raise StartupError(f"listen_host/listen_port {listen}: cannot bind: {exc}") from None
        self.sock.setblocking(False)
        self.stamped = enable_receive_timestamps(self.sock)  # arrival times from the kernel (the record's t_arrival)
        self.listen_addr = self.sock.getsockname()[:2]

        qos = contract.qos()
        self.pub_sensors = self.create_publisher(JointState, contract.SENSORS, qos)
        self.pub_ground = self.create_publisher(AccelStamped, contract.GROUND_ACCELERATION, qos)
        self.pub_response = (self.create_publisher(JointState, contract.RESPONSE, qos)
                             if self.cmap.has_response else None)
        self.pub_clock = self.create_publisher(Clock, contract.CLOCK, qos) if self.clock_mode == "sim" else None
        self.serialized_io = param_values["serialized_io"]
        self.sensor_names = list(self.model.sensor_names)
        self.actuator_names = [a.name for a in self.model.actuators]
        # raw CDR in and out (hybrid_common.cdr, benchmarks/bench_cdr.py); composed, the commands come in-process
        self._sensor_template = JointStateTemplate("ground", self.sensor_names, "position")
        self.run_id = run_id_value(param_values)
        self.commands_in = CommandInput(self, self.actuator_names, self._forward, qos, self.serialized_io, composed,
                                        self.run_id)
        self.monitor_every = contract.monitor_every(param_values["monitor_rate"], 1.0 / self.dt)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.floor_names = [f"floor_{i}" for i in range(1, self.model.n_floors + 1)]
        self.session = self._make_session(param_values)
        # with pretest: its phase, latched for the launcher (it arms only once the checks and the tare passed)
        self.pub_pretest = (self.create_publisher(String, contract.PRETEST_STATUS, contract.latched_qos())
                            if self.session.pretest else None)
        self._pretest_phase = ""
        # the control PC's real-time figures so far, from its own record (structure/realtime_status)
        self.pub_realtime = self.create_publisher(DiagnosticArray, contract.REALTIME_STATUS,
                                                  contract.history_qos())  # a late recorder gets the first ones
        self.realtime_every = contract.monitor_every(contract.REALTIME_STATUS_RATE_HZ, 1.0 / self.dt)
        #: counts and publishes the statuses the reader thread asks for, beside it (the summary's
        #: ``realtime_status_published``: its ``published``)
        self.realtime = RealtimeStatusPublisher(ControlRealtimeCounter(self.dt), self.get_fully_qualified_name(),
                                                self.pub_realtime.publish)
        self._last_stamp = (0, 0)  # header stamp of the last sensor message published
        self.counts = {"published": 0, "stale": 0, "actuator_frames": 0, "keepalives": 0, "watchdog_frames": 0,
                       "send_errors": 0, "internal_errors": 0, "foreign": 0}
        self.stale = False
        self.ready = False
        self.command_publishers_at_start: int | None = None
        self.last_frame: float | None = None
        self.last_daq_t = 0.0
        self.tx_seq = 0
        self._last_sent = -math.inf
        self._answered_at: float | None = None  # lock-step: when the answer to the newest frame went out (monotonic)
        self._zero = np.zeros(len(self.actuator_names))
        self._recent: OrderedDict[tuple[int, int], tuple[int, float]] = OrderedDict()
        self._seen_faults = 0
        self.poll_period = poll_period
        self.create_timer(self.keepalive_period, self._keepalive)
        self._repeat_timer = (self.create_timer(self.handshake.period, self._repeat_start_sample)
                              if self.lockstep else None)
        # a sensor frame is handled when it arrives: a reader thread blocks on the socket (at most poll_period, then
        # the stale check runs) and drains it.  One lock serialises it with the executor's callbacks (commands,
        # keep-alives, parameters), so the bridge's state is never touched by two at once.
        self._closing = threading.Event()
        self._waiter = threading.Thread(target=self._wait_for_frames, name="bridge_udp_waiter", daemon=True)
        self._waiter.start()
        self.get_logger().info(
            f"model {self.model.name} ({self.model.units}); sensor frames of {self.cmap.n_sensor} channels on "
            f"udp {self.listen_addr[0]}:{self.listen_addr[1]}, actuator frames of {self.cmap.n_actuator} channels "
            f"to {self.daq_addr[0]}:{self.daq_addr[1]}; {rate:g} Hz, stale after {self.stale_timeout:g} s; clock "
            f"{self.clock_mode}; response {'from the DAQ' if self.cmap.has_response else 'not provided'}; "
            f"sensor frames accepted from {self.daq_source[0]}:{self.daq_source[1]} only; link id {self.link:#010x}"
            f"{', authenticated (HMAC-SHA256)' if self.key is not None else ''}; "
            f"{self.watchdog.describe()}")

    def on_local_command(self, data: bytes) -> None:
        """Composed: the in-process controller's serialized ``actuators/command`` (answers the frame being read)."""
        self.commands_in.on_serialized(data)

    # -- lifecycle: arming ------------------------------------------------------------------------
    def arm(self) -> None:
        """Lifecycle activate: the commands' forces go to the DAQ from the next run-phase sensor frame (with
        ``pretest``: once the checks and the tare passed; never when a check refused the run)."""
        with self.lock:
            self.session.gate.arm()

    def disarm(self) -> None:
        """Lifecycle deactivate: the forces sent ramp to zero over ``disarm_ramp_s``."""
        with self.lock:
            self.session.gate.disarm()

    # -- parameters ------------------------------------------------------------------------------
    def _make_session(self, pv: dict[str, Any]) -> DaqSession:
        """The run's phases (``pretest``, ``run_s``, ``end_gap_s``) and the control PC's record (``record_file``)."""
        self.record_file = pv["record_file"]
        record = (ControlRecord(self.cmap.n_sensor, self.cmap.value_names, self.actuator_names, 1.0 / self.dt)
                  if self.record_file else None)
        limits = TareLimits(pv["tare_limit_position"], pv["tare_limit_velocity"], pv["tare_limit_acceleration"])
        return DaqSession(self.cmap, self.dt, pretest=pv["pretest"], check_s=pv["check_s"], tare_s=pv["tare_s"],
                          run_s=pv["run_s"], end_gap_s=pv["end_gap_s"], limits=limits, record=record,
                          ramp_n=ramp_samples(pv["disarm_ramp_s"], 1.0 / self.dt))

    def _load_model(self) -> BuildingModel:
        model, _, _, warning = resolve_model(self.param_values["model"], self.param_values["design_file"])
        if warning:
            self.get_logger().warning(warning)
        return model

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Only the table's dynamic rows (``monitor_rate``) change at runtime, validated by ``params.check``."""
        values: dict[str, Any] = {}
        for prm in params:
            if prm.name == "use_sim_time":
                continue
            row = find(BRIDGE_PARAMETERS, prm.name)
            if row is None or not row.dynamic:
                return SetParametersResult(successful=False, reason=f"{prm.name}: read only at start")
            value, reason = check(row, prm.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            values[prm.name] = value
        if "monitor_rate" in values:
            self.monitor_every = contract.monitor_every(values["monitor_rate"], 1.0 / self.dt)
            self.get_logger().info(f"monitor_rate {values['monitor_rate']:g} Hz: response and ground acceleration "
                                   f"every {self.monitor_every} sample(s)")
        return SetParametersResult(successful=True)


    @staticmethod
    def _daq_source(host: str, port: int) -> tuple[str, int]:
        """The DAQ's sending address, resolved to the numeric form ``recvfrom`` reports."""
        try:
            info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except OSError as exc:
            raise StartupError(f"daq_host: cannot resolve {host!r}: {exc}") from None
        return str(info[0][4][0]), int(port)


    # -- DAQ -> ROS ------------------------------------------------------------------------------
    def _wait_for_frames(self) -> None:
        """Reader thread: when the socket is readable, or every ``poll_period`` s, drain it and check staleness
        (:meth:`_poll`, under the lock)."""
        why = mark_hot_path_thread()  # the launcher gives it a priority above the process's other threads
        if why:
            self.get_logger().info(f"the reader thread is not marked as the hot path ({why})")
        while not self._closing.is_set():
            try:
                select.select([self.sock], [], [], self.poll_period)
            except (OSError, ValueError):  # the socket was closed
                return
            if not self._closing.is_set():
                self._poll()

    def _poll(self) -> None:
        with self.lock:
            self._poll_locked()

    def _poll_locked(self) -> None:
        try:
            for _ in range(1000):
                try:
                    data, source, t_arrival = receive(self.sock, self.stamped)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP port unreachable from an earlier send
                    continue
                if (source[0], source[1]) != self.daq_source:
                    self.counts["foreign"] += 1
                    self.hot_log.warning(
                        f"datagrams from {source[0]}:{source[1]} dropped (not the DAQ "
                        f"{self.daq_source[0]}:{self.daq_source[1]}; {self.counts['foreign']} "
                        "foreign)",
                        throttle_duration_sec=WARN_INTERVAL_S)
                    continue
                frame = self.rx.feed(data)
                if frame is None:
                    continue
                self._newest_seq = frame.seq  # before publishing: a composed controller answers within it
                self._answered_at = None
                self._publish(frame.seq, frame.timestamp, frame.values, t_arrival)
                if not self.session.done:  # after the end (frames of a DAQ streaming on while the node exits): no
                    self._watch(frame.seq)  # episode, so the summary keeps the final status's figures
            faults = self.rx.counters.dropped
            if faults != self._seen_faults:
                self._seen_faults = faults
                self.hot_log.warning(
                    f"DAQ datagrams not used: {json.dumps(self.rx.counters.as_dict())} "
                    f"(last: {self.rx.last_error or 'duplicate/late'})",
                    throttle_duration_sec=WARN_INTERVAL_S)
            now = time.monotonic()
            if (self.last_frame is not None and not self.stale and not self.handshake.active
                    and now - self.last_frame > self.stale_timeout):  # the handshake: the DAQ awaits the answer
                self.stale = True
                self.counts["stale"] += 1
                self.hot_log.warning(
                    f"DAQ stale: no sensor frame for {now - self.last_frame:.3f} s (> {self.stale_timeout:g} s); "
                    f"not publishing until the DAQ delivers ({self.counts['stale']} stale episodes)")
            if not self.lockstep:
                self.session.poll(now, self.rx.counters)
            elif self._answered_at is not None and not self.handshake.active:  # the DAQ owes the next frame
                self.session.poll(now, self.rx.counters, quiet_since=self._answered_at)
            self._publish_pretest()
            if self.session.done and not self.exit_requested:  # the run is over: zero force, then exit
                self.session.disarm()
                self._send(None, zero=True)
                self._publish_realtime(*self._last_stamp, final=True)
                self.exit_requested = True
                self.hot_log.info(f"run ended ({self.session.end_reason})"
                                  + (f": {self.session.refused}" if self.session.refused else ""))
        except Exception as exc:  # noqa: BLE001 - never die on a datagram
            self.counts["internal_errors"] += 1
            self.hot_log.warning(f"sensor frame handling failed: {exc!r}",
                                 throttle_duration_sec=WARN_INTERVAL_S)

    def _publish(self, seq: int, daq_t: float, values: tuple[float, ...], t_arrival: float) -> None:
        """One new sensor frame (``t_arrival``: when it reached the socket, monotonic s)."""
        raw = np.asarray(values, dtype=float)
        phys = self.cmap.physical(raw)
        mode = self.session.on_frame(seq, daq_t, raw, phys, t_arrival, self.watchdog.active,
                                     self.rx.counters, self.rx.last_error)
        if mode is None or mode in (MODE_CHECK, MODE_TARE):
            self._hold_zero(seq, daq_t, mode)
            self._publish_pretest()
            return
        if self.pub_pretest is not None and self._pretest_phase != "passed":
            self._publish_pretest()  # the first run-phase frame: the checks and the tare passed
        sample = self.cmap.sample_from_physical(phys - self.session.tare)
        if self.clock_mode == "sim":
            sec, nsec = contract.stamp_parts(daq_t)
        else:
            ns = clock_now_ns(self.get_clock())
            sec, nsec = ns // 1_000_000_000, ns % 1_000_000_000
        if self.lockstep:
            if self.handshake.stamp is None:
                self.handshake.begin((sec, nsec), time.monotonic())
            elif self.handshake.active:  # the DAQ moved on without the answer (its own start timeout)
                self._end_handshake("the DAQ sent its next frame first")
        self._recent[(sec, nsec)] = (seq, daq_t)
        self._last_stamp = (sec, nsec)
        while len(self._recent) > self.watchdog.window_samples + 1:
            self._recent.popitem(last=False)
        self.last_daq_t = daq_t
        if self.stale:
            self.stale = False
            self.hot_log.info("DAQ delivering again: publishing resumed")
        self.last_frame = time.monotonic()
        if self.pub_clock is not None:
            c = Clock()
            c.clock.sec, c.clock.nanosec = sec, nsec
            self.pub_clock.publish(c)
        k, every = self.counts["published"], self.monitor_every
        if self.local_controller is not None:  # composed: the command is back (and sent) when this returns
            data = self._sensor_template.encode(sec, nsec, sample.y)
            self.local_controller(data)
            if contract.monitor_due(k, every, contract.SENSORS):
                self.pub_sensors.publish(data)
        elif self.serialized_io:
            self._last_sensors = self._sensor_template.encode(sec, nsec, sample.y)
            self.pub_sensors.publish(self._last_sensors)
        else:
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            msg.header.frame_id = "ground"
            msg.name = self.sensor_names
            msg.position = sample.y.tolist()
            self._last_sensors = msg
            self.pub_sensors.publish(msg)
        self.counts["published"] += 1
        if contract.monitor_due(k, every, contract.GROUND_ACCELERATION):
            self.pub_ground.publish(ground_message(sec, nsec, sample.ground))
        if (self.pub_response is not None and contract.monitor_due(k, every, contract.RESPONSE)
                and sample.q is not None and sample.qdot is not None and sample.abs_acc is not None):
            self.pub_response.publish(response_message(sec, nsec, self.floor_names, sample.q, sample.qdot,
                                                       sample.abs_acc))
        if contract.monitor_due(k, self.realtime_every, contract.REALTIME_STATUS):
            self._publish_realtime(sec, nsec)

    def _publish_realtime(self, sec: int, nsec: int, final: bool = False) -> None:
        """``structure/realtime_status`` from the control PC's record (:class:`ControlRealtimeCounter`: the rows
        decided so far, about a second behind the newest frame; ``final``: all, the summary's figures), asked for
        here and counted beside the hot path (:mod:`.realtime_publisher`)."""
        if self.session.record is not None:
            self.realtime.request(self.session.record, sec, nsec, self.watchdog.counters.episodes, final)

    def _publish_pretest(self) -> None:
        """With ``pretest``: the session's phase on ``PRETEST_STATUS`` when it changed (latched)."""
        if self.pub_pretest is None or self.session.pretest_phase == self._pretest_phase:
            return
        status = self.session.pretest_status()
        self._pretest_phase = status["phase"]
        msg = String()
        msg.data = json.dumps(status)
        self.pub_pretest.publish(msg)
        self.hot_log.info(f"pre-test: {status['phase']}" + (f" ({status['refused']})" if status["refused"]
                                                                  else ""))

    def _hold_zero(self, seq: int, daq_t: float, mode: int | None) -> None:
        """A frame no controller sees: in the check and tare phases it is answered with zero force (the DAQ's
        watchdog and the round-trip check see an answer); before the start and after the end nothing goes out."""
        self.last_daq_t = daq_t
        self.last_frame = time.monotonic()
        self.stale = False
        if mode is not None:
            self.received_seq = seq
            self._send((seq, daq_t), zero=True)

    def _watch(self, seq: int) -> None:
        """The command watchdog, once per delivered sensor frame (the DAQ's sample clock): when no command was
        forwarded for more than the timeout, one "no command" frame (zero force, ``ref_seq`` NO_REF) goes out at
        once, and every keep-alive carries zero force anyway."""
        self._newest_seq = seq
        since = None if self.received_seq is None else (seq - self.received_seq) % SEQ_MOD
        was_active = self.watchdog.active
        if self.watchdog.factor(since) < 1.0 and not was_active:
            self._send(None, zero=True)
            self.counts["watchdog_frames"] += 1
            self._episodes_logged = self.watchdog.counters.episodes
            self.hot_log.warning(
                f"command watchdog: no new command for more than "
                f"{self.watchdog.timeout_samples} sensor frames: zero force sent to the DAQ "
                f"until commands resume ({self.watchdog.counters.episodes} episodes)",
                throttle_duration_sec=WARN_INTERVAL_S)

    def _repeat_start_sample(self) -> None:
        """Lock-step start handshake tick: the first sensor sample once more (the very message: same index,
        values and stamp; counted, ``start_handshake.repeats``)."""
        with self.lock:
            if self.handshake.active and self.handshake.due(time.monotonic()) == "repeat" and not self.exit_requested:
                self.pub_sensors.publish(self._last_sensors)

    def _end_handshake(self, why: str) -> None:
        """The start handshake is over (``why``): no more repeats."""
        self.handshake.active = False
        if self._repeat_timer is not None:
            self._repeat_timer.cancel()
        self.hot_log.info(f"lock-step start handshake over: {why} ({self.handshake.repeats} repeats of the "
                               "first sample)")

    # -- ROS -> DAQ ------------------------------------------------------------------------------
    def _forward(self, stamp: tuple[int, int], cmd_names: Any, cmd_efforts: Any) -> None:
        with self.lock:
            self._forward_locked(stamp, cmd_names, cmd_efforts)

    def _forward_locked(self, stamp: tuple[int, int], cmd_names: Any, cmd_efforts: Any) -> None:
        c = self.loop.counters
        hs = self.handshake
        if stamp == hs.stamp and hs.answered and self.loop.validate(list(cmd_names), list(cmd_efforts)) is None:
            hs.extra(stamp)  # an answer to a copy of the first sample, which was answered once: counted, not sent
            return
        ref = self._recent.get(stamp)
        age = None if ref is None or self._newest_seq is None else (self._newest_seq - ref[0]) % SEQ_MOD
        fresh = age is not None and self.watchdog.accepts(age)
        try:
            # the in-process command's names (the input's list) and efforts (an array view) as they are: no copies
            names = cmd_names if type(cmd_names) is list else list(cmd_names)
            efforts = cmd_efforts if type(cmd_efforts) is np.ndarray else list(cmd_efforts)
            reason = self.loop.set_command(names, efforts) if fresh else self.loop.validate(names, efforts)
            if reason is not None and not fresh:
                self.loop.set_command(names, efforts)  # counts it malformed, holds zero
        except Exception as exc:  # noqa: BLE001 - a command never takes the bridge down
            c.malformed += 1
            self.loop.story_forces = np.zeros(len(self.actuator_names))
            reason = f"cannot read the command: {exc!r}"
        if reason is not None:  # malformed: zero force goes out
            self.hot_log.warning(
                f"{self.commands_in.topic} ignored (zero force sent, {c.malformed} "
                f"malformed): {reason}",
                throttle_duration_sec=WARN_INTERVAL_S)
            self._send(ref, zero=True)
            return
        if not fresh:  # well formed, but it answers no recent sensor frame: not forwarded
            c.stale += 1
            self.hot_log.warning(
                f"{self.commands_in.topic} not forwarded ({c.stale} stale): it answers "
                + ("no recent sensor frame" if age is None else f"a sensor frame {age} frames old"),
                throttle_duration_sec=WARN_INTERVAL_S)
            return
        self.received_seq = self._newest_seq
        self._send(ref)
        if hs.answer(stamp):
            self._end_handshake("this run's answer forwarded")

    def _send(self, ref: tuple[int, float] | None, keepalive: bool = False, zero: bool = False) -> None:
        """One actuator frame: the held story forces answering ``ref`` (``(seq, daq_t)``), or zero force."""
        ref_seq, t = ref if ref is not None else (NO_REF, self.last_daq_t)
        factor = self.session.factor  # the arming gate's, at the newest run-phase frame
        forces = self._zero if zero or keepalive or factor == 0.0 else (
            self.loop.story_forces if factor == 1.0 else self.loop.story_forces * factor)
        data = encode(ACTUATOR_FRAME, self.tx_seq, t, self.cmap.actuators_to_raw(forces), ref_seq, link=self.link,
                      key=self.key)
        self.tx_seq = (self.tx_seq + 1) % SEQ_MOD
        self._last_sent = time.monotonic()
        try:
            self.sock.sendto(data, self.daq_addr)
        except OSError as exc:
            self.counts["send_errors"] += 1
            self.hot_log.warning(
                f"cannot send the actuator frame to {self.daq_addr}: {exc}",
                throttle_duration_sec=WARN_INTERVAL_S)
            return
        self.counts["keepalives" if keepalive else "actuator_frames"] += 1
        if ref is not None and ref_seq == self._newest_seq:
            self._answered_at = self._last_sent
        if ref is not None:
            self.session.on_sent(ref_seq, forces, self._last_sent,
                                 self._zero if zero or keepalive else self.loop.story_forces)

    def _keepalive(self) -> None:
        with self.lock:
            self._keepalive_locked()

    def _keepalive_locked(self) -> None:
        if not self.ready:
            if start_missing(self, self.pub_sensors, self.wait_for, self.start_gate):
                return
            self.ready = True
            self.session.start(time.monotonic(), self.rx.counters)
            self._publish_pretest()
            self.command_publishers_at_start = self.commands_in.publisher_count()  # a fact, not a condition
            self.get_logger().info(f"subscribers matched ({self.command_publishers_at_start} publisher(s) on "
                                   f"{self.commands_in.topic}): keep-alive actuator frames to the DAQ started"
                                   + ("; check phase" if self.session.pretest else ""))
        if time.monotonic() - self._last_sent >= self.keepalive_period * 0.9:
            self._send(None, keepalive=True)

    def summary(self) -> dict[str, Any]:
        """The bridge's summary (``hybrid_common.contract.PLANT_SUMMARY_KEYS`` without ``samples`` and
        ``lockstep_timeouts``, which are the DAQ's)."""
        return {"node": self.get_fully_qualified_name(), contract.RUN_ID_KEY: self.run_id,
                "link": {"id": self.link, "daq": self.rx.link, "authenticated": self.key is not None},
                "sensor_frames": {**self.rx.counters.as_dict(), "foreign": self.counts["foreign"]},
                "commands": {**self.loop.counters.as_dict(), "foreign_run": self.commands_in.foreign},
                "watchdog": {**self.watchdog.counters.as_dict(), "timeout_samples": self.watchdog.timeout_samples},
                "start_handshake": {**self.handshake.as_dict(), "lockstep": self.lockstep,
                                    "command_publishers_at_start": self.command_publishers_at_start},
                **self.counts, **self.session.summary(), "record_file": self.record_file,
                "realtime_status_published": self.realtime.published,
                **({"realtime": control_realtime(self.session.record.arrays(), self.dt,
                                                 self.watchdog.counters.episodes)}
                   if self.session.record is not None else {})}

    def close(self) -> None:
        """Stop the reader thread, publish the real-time statuses it asked for and close the socket (nothing to do
        before configure)."""
        if self._waiter is not None:
            self._closing.set()
            self._waiter.join(timeout=1.0)
        realtime = getattr(self, "realtime", None)  # made in configure (absent when it failed before)
        if realtime is not None:
            realtime.close()
        self.hot_log.flush()
        sock = getattr(self, "sock", None)  # bound in configure
        if sock is not None:
            sock.close()


def close_at_exit(node: TestbedBridgeNode) -> None:
    ignore_stop_signals()
    if not node.configured:
        node.close()
        return
    node.realtime.flush()  # the statuses asked for (the run's last among them) published: counted in the summary
    with node.lock:  # the reader thread adds no row while the record is written
        if node.session.record is not None:
            try:
                node.session.record.save(node.record_file, node.session.tare_offsets)
            except OSError as exc:
                print(f"testbed_bridge: cannot write {node.record_file}: {exc}", file=sys.stderr)
        summary = node.summary()
    print("testbed_bridge summary: " + json.dumps(summary), flush=True)
    if node.summary_file:
        try:
            write_json_atomically(node.summary_file, summary, sort_keys=True)
        except OSError as exc:
            print(f"testbed_bridge: cannot write {node.summary_file}: {exc}", file=sys.stderr)
    if node.exit_requested:  # the run ended by itself: its final realtime status acknowledged by every reader first
        node.pub_realtime.wait_for_all_acked(Duration(seconds=1.0))
    node.close()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``testbed-bridge``; exit code 0 on SIGINT/SIGTERM, 2 on invalid parameters (``--help``: the
    parameter table)."""
    parse_node_command_line(node_argument_parser("testbed-bridge", __doc__.splitlines()[0], BRIDGE_PARAMETERS), args)
    return run_node(TestbedBridgeNode, "testbed_bridge", args,
                    startup_errors=(StartupError, ModelError, ChannelMapError, ValueError, OSError),
                    done=lambda node: node.exit_requested, linger_s=0.3, on_close=close_at_exit,
                    events_executor=lambda node: node.use_events_executor)

if __name__ == "__main__":
    sys.exit(main())
