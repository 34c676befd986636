"""``structure_sim`` ROS 2 node: the simulated plant of ``docs/topic_contract.md``.

Thin: it translates parameters and messages; numerics live in :mod:`structure_sim.simulation`,
:mod:`structure_sim.ground_motion`, :mod:`structure_sim.plant_loop` and :mod:`hybrid_common.actuation`.

Parameters: the table :data:`structure_sim.parameters.SIM_PARAMETERS` (name, default, unit, range,
description; ``docs/parameters.md``) plus ``p.<device>``, one double per passive device of the model (default 0
or the design's value), settable at runtime and checked against the device's box.  Topics are the relative
names of :mod:`hybrid_common.contract` (``structure/sensors`` etc., so a namespace or remap moves the node).

Safety and facts as data: a command is applied only if its stamp is one of the last ``max(64, timeout)``
samples' (else counted *stale*); the :class:`~structure_sim.watchdog.CommandWatchdog` ramps the force to zero
when no command was accepted for ``command_timeout`` (logged once per episode).  ``summary_file`` (plant summary
JSON with ``realtime``) and ``record_file`` (full-rate ``.npz``) are written atomically when the record ends and
at exit.  ``monitor_rate`` decimates ``structure/response`` and ``structure/ground_acceleration``.

Lock-step start: the run starts on its subscribers (command publishers are not counted) and sample 0 goes out
again every ``start_repeat_period`` until the first command of this run answering it
(:class:`~structure_sim.plant_messages.StartHandshake`), so the start does not depend on discovery order and no
other run's controller can start or step the plant.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from hybrid_common.arming import ArmGate, ramp_samples
from hybrid_common.atomic_files import write_json_atomically
from hybrid_common.cdr import JointStateTemplate
from hybrid_common.constants import DEFAULT_SAMPLE_RATE_HZ, G_STD
from hybrid_common.deferred_log import FLUSH_PERIOD_S, DeferredLog
from hybrid_common.design_io import resolve_model
from hybrid_common.errors import StartupError
from hybrid_common.evaluation_model import load_evaluation_model
from hybrid_common.lifecycle import START_NAMES, ManagedNode
from hybrid_common.model import BuildingModel, ModelError
from hybrid_common.params import check, declare_table, find, run_id_value
from hybrid_common.ros_runtime import (
    node_argument_parser,
    parse_node_command_line,
    refuse_undeclared_parameters,
    run_node,
)
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hybrid_common import contract

from .ground_motion import GroundMotionError, make_ground_motion
from .parameters import KT_DEFAULTS, SIM_PARAMETERS
from .plant_loop import PlantLoop
from .plant_messages import (
    WARN_INTERVAL_S,
    CommandInput,
    StartHandshake,
    ground_message,
    realtime_status,
    response_message,
    start_missing,
)
from .plant_record import RealtimeCounter, ignore_stop_signals, realtime_summary
from .sample_clock import FreeRunningClock, SampleClockThread

#: Free-running: the most samples one late tick takes at once to catch up with the wall clock.
MAX_CATCH_UP = 5


class StructureSimNode(ManagedNode):
    """Publishes ``structure/sensors``, ``structure/ground_acceleration``, ``structure/response`` (and
    ``/clock`` in sim-clock mode); subscribes ``actuators/command``.  A lifecycle node
    (:class:`hybrid_common.lifecycle.ManagedNode`): configured, the run starts (once its subscribers are there) and
    the commands are applied only while it is active (armed); deactivated, the applied force ramps to zero over
    ``disarm_ramp_s``."""

    def __init__(self, composed: bool = False) -> None:
        """``composed``: the controller runs in this process (:mod:`hybrid_testbed.control_host`): each sample goes
        to :attr:`local_controller` as it is taken and its command comes back through :meth:`on_local_command`
        within that call; no ``actuators/command`` subscription is made and ``structure/sensors`` is published at
        the monitoring rate for observers.  Free-running only (a lock-step plant steps on each command).  Composed,
        the sample clock runs on a thread of its own (:class:`~structure_sim.sample_clock.SampleClockThread`, named
        the hot path), each sample under :attr:`lock`, which the host makes the controller's too."""
        super().__init__("structure_sim")
        refuse_undeclared_parameters(self)
        self.composed = composed
        #: the sample path's log lines, written by the executor (rclpy's logger costs a period's slack per call)
        self.hot_log = DeferredLog(self.get_logger())
        self.create_timer(FLUSH_PERIOD_S, self.hot_log.flush)
        #: the plant's state is changed under it: composed, by the sample-clock thread and the executor's callbacks
        #: (parameters, arming; the controller's, which shares it); re-entered (sample -> controller -> command)
        self.lock = threading.RLock()
        self._clock_thread: SampleClockThread | None = None
        #: the in-process controller's sample input (serialized ``structure/sensors``), set by the host
        self.local_controller: Callable[[bytes], None] | None = None
        self.exit_requested = False
        self.start_lifecycle(autostart=False if composed else None)

    def configure_node(self) -> None:
        """Lifecycle configure: the model, the design's p, the ground motion and the plant loop; the topics; the
        start timer (the run starts once the subscribers are there, armed or not)."""
        composed = self.composed
        self.param_values = declare_table(self, [r for r in SIM_PARAMETERS if r.name not in START_NAMES])
        self.model, p0, source = self._load_model()
        self.prefix = "p."
        p_values = []
        for dev, v0 in zip(self.model.devices, p0):
            p_values.append(self._declare_device(dev, float(v0)))
        p = np.array(p_values)
        for dev, v in zip(self.model.devices, p):
            reason = self._check_device(dev.name, v)
            if reason:
                raise StartupError(reason)

        rate = self.param_values["sample_rate"] or DEFAULT_SAMPLE_RATE_HZ
        self.dt = 1.0 / rate
        seed = self.param_values["seed"]
        a_g = self._ground_motion(seed)
        try:
            evaluation_model = self.param_values["evaluation_model"]
            evaluation = load_evaluation_model(evaluation_model) if evaluation_model else None
            self.loop = PlantLoop(self.model, self.dt, a_g, p, seed=seed,
                                  command_timeout=self.param_values["command_timeout"],
                                  ramp_time=self.param_values["ramp_time"], evaluation=evaluation)
        except ModelError as exc:  # an invalid evaluation model, or one of another design model
            raise StartupError(f"evaluation_model: {exc}") from None
        except ValueError as exc:  # the watchdog's timeout below one sample period
            raise StartupError(str(exc)) from None
        self.gate = ArmGate(ramp_samples(self.param_values["disarm_ramp_s"], rate))
        ran = self.loop.record.evaluation
        if ran is not None:
            self.get_logger().info(f"plant: evaluation model {ran['evaluation_model']} "
                                   f"(building factors {ran['building']['factors']})")
        self.summary_file = self.param_values["summary_file"]
        self.record_file = self.param_values["record_file"]

        self.clock_mode = self.param_values["clock"]
        self.lockstep = self.param_values["lockstep"]
        self.lockstep_timeout = self.param_values["lockstep_timeout"]
        rtf = self.param_values["real_time_factor"]
        self.exit_on_end = self.param_values["exit_on_end"]
        self.wait_for = self.param_values["wait_for_subscribers"]
        self.start_gate = str(self.param_values["start_gate"])
        self.wait_timeout = self.param_values["wait_timeout"]
        if self.lockstep and composed:
            raise StartupError("lockstep: a composed plant runs free (lockstep:=false); the lock-step loop steps on "
                               "each command message")
        if self.lockstep and self.clock_mode != "sim":
            self.get_logger().info("lockstep: true implies clock: sim")
            self.clock_mode = "sim"

        qos = contract.qos()
        self.pub_sensors = self.create_publisher(JointState, contract.SENSORS, qos)
        self.pub_ground = self.create_publisher(AccelStamped, contract.GROUND_ACCELERATION, qos)
        self.pub_response = self.create_publisher(JointState, contract.RESPONSE, qos)
        self.pub_clock = self.create_publisher(Clock, contract.CLOCK, qos) if self.clock_mode == "sim" else None
        #: the real-time figures so far (structure/realtime_status every ``realtime_every`` samples)
        self.realtime = RealtimeCounter(self.loop.n_samples)
        self.realtime_every = contract.monitor_every(contract.REALTIME_STATUS_RATE_HZ, rate)
        self._realtime_prev = (0, 0)  # (samples, on time) at the previous status
        self.realtime_published = 0  # structure/realtime_status messages (the summary's realtime_status_published)
        self.serialized_io = self.param_values["serialized_io"]
        self.sensor_names = self.model.sensor_names
        # raw CDR in and out (hybrid_common.cdr, benchmarks/bench_cdr.py); composed, the commands come in-process
        self._sensor_template = JointStateTemplate("ground", self.sensor_names, "position")
        self.run_id = run_id_value(self.param_values)
        self.loop.record.run_id = self.run_id  # in the saved record too
        self.commands_in = CommandInput(self, self.loop.actuator_names, self._on_command, qos, self.serialized_io,
                                        composed, self.run_id)
        # after the hot path's endpoints (sensors out, commands in): discovery announces them first
        self.pub_realtime = self.create_publisher(DiagnosticArray, contract.REALTIME_STATUS,
                                                  contract.history_qos())  # a late recorder gets the first ones
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.monitor_every = contract.monitor_every(self.param_values["monitor_rate"], 1.0 / self.dt)
        self.floor_names = [f"floor_{i}" for i in range(1, self.model.n_floors + 1)]
        self.lockstep_timeouts = 0
        self._stamp_k: tuple[int, int] = (0, 0)
        self._stamp_to_k: OrderedDict[tuple[int, int], int] = OrderedDict()  # recent samples, for command ages
        self._recent_window = self.loop.watchdog.window_samples + 1
        self._episodes_logged = 0
        self._run_t0 = self._run_cpu0 = 0.0
        self._run_wall: float | None = None
        self._run_cpu: float | None = None
        self._waiting = False
        self._running = False
        self._wait_start = time.monotonic()
        #: lock-step: sample 0 again until this run's answer (StartHandshake; bounded by wait_timeout)
        self.handshake = StartHandshake(self.param_values["start_repeat_period"], self.wait_timeout)
        self._repeat_timer: Timer | None = None
        self._last_sensors: Any = None  # the last structure/sensors message sent (bytes or JointState)
        self.command_publishers_at_start: int | None = None
        self._start_timer = self.create_timer(0.05, self._try_start)
        period = self.dt if self.clock_mode == "wall" else self.dt / rtf
        self._period = period
        self._tick_timer: Timer | None = None
        self._timeout_timer: Timer | None = None
        #: free-running: sample k due at t0 + k period; its late and lost samples (samples_late, tick_overruns)
        self.clock = FreeRunningClock(period, MAX_CATCH_UP)
        self.clock_error = ""  # composed: why the sample clock ended the run early ('' if it did not)
        self.get_logger().info(
            f"model {self.model.name} ({self.model.units}, {self.model.n_floors} floors, p from {source}); "
            f"ground motion {self.ground_name}: {self.loop.n_samples} samples at {rate:g} Hz "
            f"(duration {(self.loop.n_samples - 1) * self.dt:g} s, PGA {np.abs(a_g).max():.4g}); clock "
            f"{self.clock_mode}{', lockstep' if self.lockstep else ''}; {self.loop.watchdog.describe()}")
        if composed:  # last: a failed configure leaves no thread; made now so the launcher finds it by its name
            self._clock_thread = SampleClockThread(self.clock, self.lock, self._tick_locked, self._clock_failed,
                                                   self._clock_unmarked)

    @property
    def tick_overruns(self) -> int:
        """Free-running sample periods lost to stalls (the clock moved on; :class:`FreeRunningClock`)."""
        return self.clock.lost

    @property
    def samples_late(self) -> int:
        """Free-running samples taken more than a period after they were due."""
        return self.clock.late

    def on_local_command(self, data: bytes) -> None:
        """Composed: the in-process controller's serialized ``actuators/command`` (answers the sample being taken)."""
        self.commands_in.on_serialized(data)

    # -- lifecycle: arming ------------------------------------------------------------------------
    def arm(self) -> None:
        """Lifecycle activate: commands are applied from the next sample."""
        with self.lock:
            self.gate.arm()

    def disarm(self) -> None:
        """Lifecycle deactivate: the applied force ramps to zero over ``disarm_ramp_s``."""
        with self.lock:
            self.gate.disarm()

    # -- parameters ------------------------------------------------------------------------------
    def _load_model(self) -> tuple[BuildingModel, np.ndarray, str]:
        model, p, source, warning = resolve_model(self.param_values["model"], self.param_values["design_file"])
        if warning:
            self.get_logger().warning(warning)
        return model, p, source

    def _declare_device(self, dev: Any, default: float) -> float:
        """Declare ``p.<device>`` (runtime-settable, a number in the device's box) and return its start value."""
        name = self.prefix + dev.name
        desc = ParameterDescriptor(description=f"Passive device {dev.name} ({dev.kind}), in the model's units; "
                                               f"box [{dev.lower:g}, {dev.upper:g}]. Settable at runtime.",
                                   dynamic_typing=True)
        value = self.declare_parameter(name, default, desc).value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise StartupError(f"{name}: expected a number in [{dev.lower:g}, {dev.upper:g}], got {value!r}")
        return float(value)

    def _check_device(self, device: str, value: float) -> str | None:
        dev = next(d for d in self.model.devices if d.name == device)
        scale = max(1.0, abs(dev.upper))
        if not math.isfinite(value) or value < dev.lower - 1e-9 * scale or value > dev.upper + 1e-9 * scale:
            return f"{self.prefix}{device} = {float(value)!r} is outside its box [{dev.lower}, {dev.upper}]"
        return None

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        p = self.loop.sim.p.copy()
        names = self.model.device_names
        dynamic: dict[str, Any] = {}
        for prm in params:
            row = find(SIM_PARAMETERS, prm.name)
            if row is not None and row.dynamic:
                value, reason = check(row, prm.value)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
                dynamic[prm.name] = value
                continue
            if not prm.name.startswith(self.prefix) or prm.name[len(self.prefix):] not in names:
                if prm.name == "use_sim_time":
                    continue
                return SetParametersResult(successful=False, reason=f"{prm.name}: read only at start")
            device = prm.name[len(self.prefix):]
            if prm.type_ not in (Parameter.Type.DOUBLE, Parameter.Type.INTEGER):
                return SetParametersResult(successful=False, reason=f"{prm.name}: expected a number")
            v = float(prm.value)
            reason = self._check_device(device, v)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            p[names.index(device)] = v
        if len(dynamic) < len([q for q in params if q.name != "use_sim_time"]):
            try:  # the new matrices computed beside the sample clock, swapped in between two samples
                prepared = self.loop.prepare_p(p)
            except ModelError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            with self.lock:
                self.loop.install_p(prepared)
                t = self.loop.t
            self.get_logger().info(f"passive devices changed at t = {t:g} s: {self.model.p_to_dict(p)}")
        with self.lock:
            for name, value in dynamic.items():
                self._apply_dynamic(name, value)
        return SetParametersResult(successful=True)

    def _apply_dynamic(self, name: str, value: Any) -> None:
        """Apply a validated dynamic row (``monitor_rate``)."""
        if name == "monitor_rate":
            self.monitor_every = contract.monitor_every(value, 1.0 / self.dt)
            self.get_logger().info(f"monitor_rate {value:g} Hz: structure/response and ground_acceleration "
                                   f"every {self.monitor_every} sample(s)")


    def _ground_motion(self, seed: int) -> np.ndarray:
        gf = self.model.ground_filter
        v = self.param_values
        kind = v["ground_motion"]
        pga, pga_g = v["pga"], v["pga_g"]
        if pga_g > 0:
            if self.model.units != "SI":
                raise StartupError("pga_g: only for SI models; give pga in the model's units instead")
            if pga > 0:
                raise StartupError("pga, pga_g: give one of them, not both")
            pga = pga_g * G_STD
        kw: dict[str, Any] = {
            "dt": self.dt, "duration": v["duration"], "pga": pga if pga > 0 else None,
            "time_scale": v["time_scale"], "component": v["component"],
            "seed": seed, "path": v["ground_motion_file"], "file_units": v["file_units"],
            "sine_amplitude": v["sine_amplitude"], "sine_frequency": v["sine_frequency"],
            "kt_omega_g": v["kt_omega_g"] or (gf.omega_g if gf else KT_DEFAULTS[0]),
            "kt_zeta_g": v["kt_zeta_g"] or (gf.zeta_g if gf else KT_DEFAULTS[1]),
            "kt_intensity": v["kt_intensity"] or (gf.intensity if gf else KT_DEFAULTS[2]),
            "excitation_band": (v["excitation_band_low"], v["excitation_band_high"]),
            "excitation_rms": v["excitation_rms"],
        }
        gm, a_k = make_ground_motion(kind, **kw)
        self.ground_name = gm.name
        return a_k

    # -- run control -----------------------------------------------------------------------------
    def _try_start(self) -> None:
        missing = start_missing(self, self.pub_sensors, self.wait_for, self.start_gate)
        waited = time.monotonic() - self._wait_start
        if missing and waited < self.wait_timeout:
            return
        if missing:
            self.get_logger().warning(f"starting after {waited:.1f} s with {missing}")
        self._start_timer.cancel()
        self.destroy_timer(self._start_timer)
        with self.lock:
            self._start_run()

    def _start_run(self) -> None:
        """Sample 0 out, then the run's clock: the lock-step handshake, the sample-clock thread (composed) or the
        tick timer (under :attr:`lock`)."""
        self._running = True
        self._run_t0, self._run_cpu0 = time.monotonic(), time.process_time()
        self.command_publishers_at_start = self.commands_in.publisher_count()  # a fact, not a condition
        self.get_logger().info(f"run started ({self.command_publishers_at_start} publisher(s) matched on "
                               f"{self.commands_in.topic})"
                               + (f"; lock-step: sample 0 every {self.handshake.period:g} s until this run's "
                                  "answer" if self.lockstep else ""))
        self._publish_sample()
        if self.lockstep:
            self._waiting = True
            self.handshake.begin(self._stamp_k, time.monotonic())
            self._repeat_timer = self.create_timer(self.handshake.period, self._repeat_start_sample)
        elif self._clock_thread is not None:
            self.clock.start(time.monotonic())
            self._clock_thread.go()
        else:
            self.clock.start(time.monotonic())
            self._tick_timer = self.create_timer(self._period, self._on_tick)

    def _now_stamp(self) -> tuple[int, int]:
        if self.clock_mode == "sim":
            return contract.stamp_parts(self.loop.t)
        ns = self.get_clock().now().nanoseconds
        return ns // 1_000_000_000, ns % 1_000_000_000

    def _publish_sample(self) -> None:
        _t, y, ag = self.loop.sample()
        self._stamp_k = self._now_stamp()
        self._stamp_to_k[self._stamp_k] = self.loop.k
        while len(self._stamp_to_k) > self._recent_window:
            self._stamp_to_k.popitem(last=False)
        sec, nsec = self._stamp_k
        if self.pub_clock is not None:
            c = Clock()
            c.clock.sec, c.clock.nanosec = sec, nsec
            self.pub_clock.publish(c)
        if self.local_controller is not None:  # composed: the command is back when this returns
            data = self._sensor_template.encode(sec, nsec, y)
            self.local_controller(data)
            if contract.monitor_due(self.loop.k, self.monitor_every, contract.SENSORS):
                self.pub_sensors.publish(data)
        elif self.serialized_io:
            self._last_sensors = self._sensor_template.encode(sec, nsec, y)
            self.pub_sensors.publish(self._last_sensors)
        else:
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            msg.header.frame_id = "ground"
            msg.name = self.sensor_names
            msg.position = y.tolist()
            self._last_sensors = msg
            self.pub_sensors.publish(msg)
        if contract.monitor_due(self.loop.k, self.monitor_every, contract.GROUND_ACCELERATION):
            self.pub_ground.publish(ground_message(sec, nsec, ag))

    def _advance(self) -> None:
        sec, nsec = self._stamp_k
        k = self.loop.k
        self.loop.arm_factor = self.gate.step(k)  # k: the sim's sample index (armed_at_sample, ...)
        _t, r = self.loop.advance()
        if contract.monitor_due(k, self.monitor_every, contract.RESPONSE):
            self.pub_response.publish(response_message(sec, nsec, self.floor_names, r.q, r.qdot, r.abs_acc))
        if contract.monitor_due(k, self.realtime_every, contract.REALTIME_STATUS):
            self._publish_realtime(sec, nsec)
        wd = self.loop.watchdog
        if wd.counters.episodes != self._episodes_logged:
            self._episodes_logged = wd.counters.episodes
            self.hot_log.warning(
                f"command watchdog: no new command for more than {wd.timeout_samples} samples at t = "
                f"{self.loop.t - self.dt:g} s: force {'ramped' if wd.ramp_time > 0 else 'set'} to zero "
                f"until commands resume ({wd.counters.episodes} episodes)",
                throttle_duration_sec=WARN_INTERVAL_S)
        if self.loop.done:
            self._finish()
            return
        self._publish_sample()

    def _on_tick(self) -> None:
        """Free-running in its own process: the executor's tick timer drives the sample clock (the wall clock, as
        a DAQ's — sample ``k`` is taken at ``t0 + k T``; :class:`~structure_sim.sample_clock.FreeRunningClock`: a
        late tick takes the samples due, up to ``MAX_CATCH_UP``, ``samples_late`` counted; a longer stall is
        counted in ``tick_overruns``)."""
        if self._running:
            self._tick_locked()

    def _tick_locked(self) -> bool:
        """The samples due now (under :attr:`lock` composed: the sample-clock thread's tick); False once the run
        is over."""
        behind = self.clock.tick(time.monotonic(), self._take_sample)
        if behind > 0:
            self.hot_log.warning(
                f"free-running clock: {behind} sample periods lost to a stall ({self.tick_overruns} in all)",
                throttle_duration_sec=WARN_INTERVAL_S)
        return self._running

    def _take_sample(self) -> bool:
        """One free-running sample: the held command applied over it and the next sample taken (False: the run is
        over, nothing taken)."""
        if self._running:
            self._advance()
        return self._running

    def _clock_failed(self, exc: BaseException) -> bool:
        """Composed: a sample of the clock thread raised (under :attr:`lock`).  The process is ending (the context
        shut down by a signal): the thread ends quietly.  Otherwise the run ends here, logged and recorded
        (``clock_error`` in the summary, ``complete`` false), the files written and the process asked to exit; the
        controller, without samples, goes to its safe hold.  Returns False: the thread ends."""
        if not self.context.ok():
            return False
        self.clock_error = repr(exc)
        self.get_logger().error(f"free-running clock: sample {self.loop.k} failed ({exc!r}); the run ends here")
        self._running = False
        self._run_wall = time.monotonic() - self._run_t0
        self._run_cpu = time.process_time() - self._run_cpu0
        self.write_files()
        self.exit_requested = True
        return False

    def _clock_unmarked(self, why: str) -> None:
        self.get_logger().info(f"the sample-clock thread is not marked as the hot path ({why})")

    def _repeat_start_sample(self) -> None:
        """Lock-step start handshake tick: sample 0 once more (the very message sent: same index, values and
        stamp; no ``/clock``, ground or monitoring message again), or, ``wait_timeout`` after the start without
        this run's answer, the run steps without it (counted as a lock-step timeout)."""
        if not self._running:
            return
        what = self.handshake.due(time.monotonic())
        if what == "repeat":
            self.pub_sensors.publish(self._last_sensors)
            return
        self._end_handshake()
        if what == "timeout":
            self.lockstep_timeouts += 1
            self.get_logger().warning(
                f"lockstep: no command of this run answered sample 0 within wait_timeout {self.wait_timeout:g} s "
                f"({self.handshake.repeats} repeats); stepping without it ({self.lockstep_timeouts} timeouts)")
            self._step_lockstep()

    def _end_handshake(self) -> None:
        """The start handshake is over: no more repeats; from now on the lock-step timeout applies."""
        if self._repeat_timer is not None:
            self._repeat_timer.cancel()
            self.destroy_timer(self._repeat_timer)
            self._repeat_timer = None
        if self._running and self._timeout_timer is None:
            self._timeout_timer = self.create_timer(self.lockstep_timeout, self._on_lockstep_timeout)

    def _on_lockstep_timeout(self) -> None:
        if self._running and self._waiting:
            self.lockstep_timeouts += 1
            self.get_logger().warning(
                f"lockstep: no command for t = {self.loop.t:g} s within {self.lockstep_timeout:g} s; "
                f"holding the last force (zero once the command watchdog times out; "
                f"{self.lockstep_timeouts} timeouts)",
                throttle_duration_sec=WARN_INTERVAL_S)
            self._step_lockstep()

    def _step_lockstep(self) -> None:
        self._advance()
        if self._running and self._timeout_timer is not None:
            self._timeout_timer.reset()

    def _on_command(self, stamp: tuple[int, int], names: Any, effort: Any) -> None:
        """One ``actuators/command`` (:class:`~.plant_messages.CommandInput`), while the run lasts."""
        if self._running:
            self._apply_command(stamp, names, effort)

    def _apply_command(self, stamp: tuple[int, int], names: Any, effort: Any) -> None:
        c = self.loop.counters
        malformed, stale = c.malformed, c.stale
        hs = self.handshake
        if stamp == hs.stamp and self.lockstep and hs.answered and self.loop.validate(names, effort) is None:
            hs.extra(stamp)  # an answer to a copy of sample 0, which was answered and applied once: counted, dropped
            return
        reason = self.loop.set_command(names, effort, self._stamp_to_k.get(stamp))
        if reason is not None:
            if c.malformed != malformed:
                self.hot_log.warning(
                    f"{self.commands_in.topic} ignored (force set to zero, {c.malformed} malformed): "
                    f"{reason}",
                    throttle_duration_sec=WARN_INTERVAL_S)
            elif c.stale != stale:
                self.hot_log.warning(
                    f"{self.commands_in.topic} not applied ({c.stale} stale): {reason}",
                    throttle_duration_sec=WARN_INTERVAL_S)
            return
        if self.lockstep and self._waiting and stamp == self._stamp_k:
            if hs.answer(stamp):  # the start handshake's answer: the run steps from now on
                self._end_handshake()
            self._step_lockstep()


    def _finish(self) -> None:
        self._running = False
        self._waiting = False
        for tm in (self._tick_timer, self._timeout_timer, self._repeat_timer):
            if tm is not None:
                tm.cancel()
        self._run_wall = time.monotonic() - self._run_t0
        self._run_cpu = time.process_time() - self._run_cpu0
        c = self.loop.counters
        w = self.loop.watchdog.counters
        self.get_logger().info(
            f"record finished: {self.loop.n_samples} samples, t_end = {self.loop.t:g} s; commands accepted "
            f"{c.accepted}, malformed {c.malformed}, clipped {c.clipped}, stale {c.stale}; watchdog episodes "
            f"{w.episodes} ({w.samples_zero_force} samples at zero force); lockstep timeouts {self.lockstep_timeouts}")
        self._publish_realtime(*self._stamp_k)  # the figures of the whole record: the summary's
        self.write_files()
        if self.exit_on_end:
            self.exit_requested = True

    def _publish_realtime(self, sec: int, nsec: int) -> None:
        """``structure/realtime_status``: the real-time figures of the samples applied so far (stamped with the last
        one's stamp, ``sec``/``nsec``); a few rows of numpy since the previous status."""
        rec = self.loop.record
        self.realtime.update(rec.command_index, rec.rows)
        msg, self._realtime_prev = realtime_status(sec, nsec, self.get_fully_qualified_name(), self.realtime.as_dict(),
                                                   self._realtime_prev, self.loop.watchdog.counters.episodes,
                                                   self.tick_overruns, self.samples_late)
        self.pub_realtime.publish(msg)
        self.realtime_published += 1

    # -- facts as data ---------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """The plant summary (``hybrid_common.contract.PLANT_SUMMARY_KEYS`` and more)."""
        started = self._run_t0 > 0
        wall = self._run_wall if self._run_wall is not None else (
            time.monotonic() - self._run_t0 if started else 0.0)
        cpu = self._run_cpu if self._run_cpu is not None else (
            time.process_time() - self._run_cpu0 if started else 0.0)
        plant_record = self.loop.record
        return {"node": self.get_fully_qualified_name(), contract.RUN_ID_KEY: self.run_id, "samples": plant_record.rows,
                "record_samples": self.loop.n_samples,
                "complete": self.loop.done, "lockstep_timeouts": self.lockstep_timeouts,
                "commands": {**self.loop.counters.as_dict(), "foreign_run": self.commands_in.foreign}, "watchdog": {
                    **self.loop.watchdog.counters.as_dict(), "timeout_samples": self.loop.watchdog.timeout_samples,
                    "ramp_time": self.loop.watchdog.ramp_time},
                "realtime": realtime_summary(plant_record.command_index[:plant_record.rows], self.dt, wall, cpu,
                                             self.loop.watchdog.counters.episodes),
                "record_file": self.record_file, "sample_rate": 1.0 / self.dt, "tick_overruns": self.tick_overruns,
                "samples_late": self.samples_late, "realtime_status_published": self.realtime_published,
                **({"clock_error": self.clock_error} if self.clock_error else {}),
                "start_handshake": {**self.handshake.as_dict(),
                                    "command_publishers_at_start": self.command_publishers_at_start},
                "arming": {"mode": self.gate.mode, "armed_at_sample": self.gate.events.armed_at_sample,
                           "disarmed_at_sample": self.gate.events.disarmed_at_sample},
                **({} if plant_record.evaluation is None else {contract.PLANT_EVALUATION_KEY: plant_record.evaluation})}

    def write_files(self) -> None:
        """The summary file and the record file (when configured); never raises (a failure is logged)."""
        try:
            if self.record_file:
                self.loop.record.save(self.record_file)
            if self.summary_file:
                write_json_atomically(self.summary_file, self.summary(), sort_keys=True)
        except (OSError, ValueError) as exc:
            self.get_logger().error(f"cannot write the summary/record file: {exc}")


    def close(self) -> None:
        """Composed: stop the sample-clock thread (it publishes no more: the executor and the node may then be torn
        down); nothing to do otherwise.  Call it not holding :attr:`lock`."""
        if self._clock_thread is not None and not self._clock_thread.stop():
            self.get_logger().warning("the sample-clock thread did not end within 2 s")
        self.hot_log.flush()


def close_at_exit(node: StructureSimNode) -> None:
    """At exit: no second signal may interrupt the teardown (a test or launcher stopping a node that is already
    ending), the sample-clock thread stopped (composed), then the summary and record files."""
    ignore_stop_signals()
    node.close()
    if node.configured:
        with node.lock:
            node.write_files()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``structure-sim``; returns the process exit code (0 on SIGINT/SIGTERM or normal end,
    2 on invalid parameters; ``--help``: the parameter table)."""
    parse_node_command_line(node_argument_parser("structure-sim", __doc__.splitlines()[0], SIM_PARAMETERS,
                                                 "plus p.<device> (double): each passive device of the model"), args)
    return run_node(StructureSimNode, "structure_sim", args,
                    startup_errors=(StartupError, ModelError, GroundMotionError, ValueError),
                    done=lambda node: node.exit_requested, linger_s=0.3, on_close=close_at_exit,
                    events_executor=lambda node: node.use_events_executor)

if __name__ == "__main__":
    sys.exit(main())
