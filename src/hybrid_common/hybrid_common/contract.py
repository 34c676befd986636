"""The topic contract as constants: names, message types, QoS and rates (``docs/topic_contract.md``).

Topic names are **relative** (no leading ``/``): they resolve in the node's namespace, so
``--ros-args -r __ns:=/lab1`` or a remap moves a whole testbed.  In the default namespace they are the absolute
names of the document (``structure/sensors`` -> ``/structure/sensors``).  Message types are given as ROS
type strings (``pkg/msg/Type``) so this module imports no ROS package; :func:`message_class` resolves one.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

#: Sensor samples, plant -> controller (``sensor_msgs/JointState``, one per sample).
SENSORS = "structure/sensors"
#: Ground acceleration ``a_g``, plant -> anyone (``geometry_msgs/AccelStamped``).
GROUND_ACCELERATION = "structure/ground_acceleration"
#: True response for evaluation, plant -> anyone (``sensor_msgs/JointState``).
RESPONSE = "structure/response"
#: Actuator commands, controller -> plant (``sensor_msgs/JointState``, one per sensor sample).
COMMAND = "actuators/command"
#: Commanded tendon tensions, controller -> monitoring.
TENDON_TENSION = "actuators/tendon_tension"
#: The design's floor forces ``u``, controller -> monitoring.
FLOOR_FORCES = "controller/floor_forces"
#: What the controller would command while it is not armed (lifecycle inactive: shadow; and during the disarm
#: ramp), controller -> monitoring (``sensor_msgs/JointState``: ``effort`` = the law's saturated story forces, N,
#: stamp = the sensor sample's; ``actuators/command`` meanwhile carries them times the arming factor, zero in
#: shadow; ``hybrid_common.arming``).
SHADOW_COMMAND = "controller/shadow_command"
#: ``passive_emulation``: the emulated passive story forces, controller -> monitoring (``sensor_msgs/JointState``:
#: ``name`` = the actuator names, ``effort`` = ``-k_i drift_i - c_i drift_rate_i`` per story actuator, N, as
#: commanded: times the arming factor; included in ``actuators/command``).
PASSIVE_FORCES = "controller/passive_forces"
#: Controller status (``diagnostic_msgs/DiagnosticArray``, ``STATUS_RATE_HZ``, and at once after a switch's outcome);
#: the controller's summary file counts what it sent (``status_published``).
CONTROLLER_STATUS = "controller/status"
#: The plant's real-time figures so far (``diagnostic_msgs/DiagnosticArray``, ``REALTIME_STATUS_RATE_HZ`` of sample
#: time and once more when the record ends; keys :data:`REALTIME_STATUS_KEYS`), plant -> monitoring; the plant
#: interface's summary file counts what it sent (``realtime_status_published``).
REALTIME_STATUS = "structure/realtime_status"
#: Latched id of the design in force, design node -> anyone.
DESIGN_ID = "hybrid_design/design_id"
#: Latched result of the design node's last push (``std_msgs/String`` holding JSON, see ``PUSH_STATUS_KEYS``).
PUSH_STATUS = "hybrid_design/push_status"
#: Latched phase of the bridge's pre-test checks (``pretest``), bridge -> launcher (``std_msgs/String`` holding JSON,
#: see ``PRETEST_STATUS_KEYS``): the launcher arms only once it says the checks and the tare passed.
PRETEST_STATUS = "testbed_bridge/pretest"
#: Simulation time (global by ROS convention: ``/clock`` is not namespaced).
CLOCK = "/clock"

#: Node names (the design node pushes to these, relative to its own namespace).
NODE_SIM = "structure_sim"
NODE_BRIDGE = "testbed_bridge"
NODE_CONTROLLER = "active_controller"
NODE_DESIGN = "hybrid_design"
NODE_RECORDER = "hybrid_record"
NODE_LIVE = "hybrid_live"

#: Runs that cannot cross: every node of a testbed run gets the run's id as its ``run_id`` parameter
#: (:data:`hybrid_common.params.RUN_ID_PARAM`; ``hybrid-testbed`` makes one per run, :func:`new_run_id`).  It is in
#: the controller's status (key ``run_id``), the design node's push status (``"run_id"``), the plant's and the
#: controller's summary files, the recorder's MCAP metadata and summary; and in every ``actuators/command``:
#: ``header.frame_id`` = :func:`command_frame_id` (the run id; ``ground`` without one).  A plant with a run id
#: takes only the commands of its own run: another run's are counted (``commands.foreign_run`` of its summary) and
#: ignored.
RUN_ID_KEY = "run_id"
#: ``header.frame_id`` of a command of a run without an id (and of every plant-side message).
FRAME_ID = "ground"
#: Allowed characters of a run id (it goes into a frame id and file names): letters, digits, ``-``, ``_``, ``.``.
RUN_ID_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")
#: Longest run id.
RUN_ID_MAX = 64


def command_frame_id(run_id: str) -> str:
    """``header.frame_id`` of the commands of run ``run_id``: the run id itself, ``ground`` when it is empty."""
    return run_id or FRAME_ID


def check_run_id(run_id: str) -> str:
    """``run_id`` if valid (at most :data:`RUN_ID_MAX` characters of :data:`RUN_ID_CHARS`, or empty), else raise
    ``ValueError`` naming the field and the allowed range."""
    bad = sorted(set(run_id) - RUN_ID_CHARS)
    if len(run_id) > RUN_ID_MAX or bad:
        raise ValueError(f"run_id: must be at most {RUN_ID_MAX} characters from letters, digits, '-', '_', '.', "
                         f"got {run_id!r}")
    return run_id


def new_run_id() -> str:
    """A fresh run id: UTC time to the second, then 8 random hex digits (``20261224T221500Z-3fa2c91b``)."""
    import secrets
    import time
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + "-" + secrets.token_hex(4)


#: QoS of every contract topic: reliable, keep-last, volatile.  A keep-last writer overwrites samples a reliable
#: reader has not acknowledged once this many are newer, so the depth is the slack a slow subscriber (a recorder
#: behind a lock-step burst) has before it loses messages: 100 samples (it was 10, and hybrid-record lost commands).
QOS_DEPTH = 100
#: Status topics' rate (Hz).
STATUS_RATE_HZ = 1.0
#: Rate (Hz, of sample time: every ``round(sample_rate / REALTIME_STATUS_RATE_HZ)``-th sample) of
#: ``REALTIME_STATUS``.
REALTIME_STATUS_RATE_HZ = 10.0

#: Decimated monitoring (``monitor_rate``: every m-th sample) is staggered: topic T goes out at the samples
#: ``k % m == MONITOR_PHASE[T] % m``, so a sample carries at most one monitoring publication (each costs more than
#: the control law) and the next sample is not delayed by a burst.  With ``m = 1`` every topic goes every sample.
MONITOR_PHASE = {SENSORS: 0, GROUND_ACCELERATION: 1, RESPONSE: 2, COMMAND: 3, FLOOR_FORCES: 4, TENDON_TENSION: 5,
                 SHADOW_COMMAND: 6, PASSIVE_FORCES: 7, REALTIME_STATUS: 8}


def monitor_every(monitor_rate_hz: float, sample_rate_hz: float) -> int:
    """The decimation ``m`` of the monitoring topics: every m-th sample, ``m = round(sample_rate / monitor_rate)``
    (>= 1; a ``monitor_rate`` of 0 Hz or less: every sample)."""
    if monitor_rate_hz <= 0:
        return 1
    return max(1, round(float(sample_rate_hz) / float(monitor_rate_hz)))


def stamp_parts(t: float) -> tuple[int, int]:
    """A header stamp ``(sec, nanosec)`` for ``t`` seconds, rounded to the nearest nanosecond."""
    ns = round(t * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000


def monitor_due(k: int, every: int, topic: str) -> bool:
    """Whether monitoring topic ``topic`` is published at sample ``k`` when decimated to every ``every``-th sample
    (:data:`MONITOR_PHASE`)."""
    return every <= 1 or k % every == MONITOR_PHASE[topic] % every


@dataclass(frozen=True)
class Topic:
    """One row of the contract table."""

    name: str
    type: str  # ROS type string, e.g. ``sensor_msgs/msg/JointState``
    publisher: str  # plant, controller, design
    rate: str  # human-readable rate


TOPICS: tuple[Topic, ...] = (
    Topic(SENSORS, "sensor_msgs/msg/JointState", "plant", "sample rate"),
    Topic(GROUND_ACCELERATION, "geometry_msgs/msg/AccelStamped", "plant", "monitor_rate (default every sample)"),
    Topic(RESPONSE, "sensor_msgs/msg/JointState", "plant", "monitor_rate (default every sample)"),
    Topic(COMMAND, "sensor_msgs/msg/JointState", "controller", "one per sensor sample"),
    Topic(TENDON_TENSION, "sensor_msgs/msg/JointState", "controller", "monitor_rate (default every sample)"),
    Topic(FLOOR_FORCES, "sensor_msgs/msg/JointState", "controller", "monitor_rate (default every sample)"),
    Topic(SHADOW_COMMAND, "sensor_msgs/msg/JointState", "controller",
          "one per sensor sample while not armed (monitor_rate when composed or decimated)"),
    Topic(PASSIVE_FORCES, "sensor_msgs/msg/JointState", "controller",
          "passive_emulation only: monitor_rate (default every sample)"),
    Topic(CONTROLLER_STATUS, "diagnostic_msgs/msg/DiagnosticArray", "controller", "1 Hz"),
    Topic(REALTIME_STATUS, "diagnostic_msgs/msg/DiagnosticArray", "plant",
          "10 Hz of sample time, and once when the record ends (structure_sim)"),
    Topic(DESIGN_ID, "std_msgs/msg/String", "design", "latched"),
    Topic(PUSH_STATUS, "std_msgs/msg/String", "design", "latched, after every push"),
    Topic(PRETEST_STATUS, "std_msgs/msg/String", "plant", "latched, at every phase change (pretest only)"),
)

#: The JSON of ``PUSH_STATUS``: ``{"design_id": str, "complete": bool, "targets": {"p": T, "K": T}, "run_id": str}``
#: (``run_id``: :data:`RUN_ID_KEY`, the design node's run) with
#: ``T = {"node": absolute node name, "state": "accepted" | "rejected" | "unavailable" | "skipped",
#: "reason": str}``; ``complete`` is true once every target that is not skipped has answered.
PUSH_STATUS_KEYS = ("design_id", "complete", "targets", "run_id")

#: The JSON of ``PRETEST_STATUS``: ``{"phase": P, "checks": [{name, value, limit, ok, reason}], "tare": {channel:
#: offset}, "refused": str}`` with ``P`` one of :data:`PRETEST_PHASES`: ``check`` (at rest, zero force), ``tare``
#: (the checks passed; offsets being measured), ``passed`` (checks and tare passed: the frames go to the
#: controller, which may be armed now), ``refused`` (a check failed: ``refused`` says which and why; the bridge ends
#: the run without a force).
PRETEST_STATUS_KEYS = ("phase", "checks", "tare", "refused")
PRETEST_PHASES = ("check", "tare", "passed", "refused")

#: The plant summary file (``summary_file`` parameter of ``structure_sim`` and ``testbed_bridge``,
#: ``--summary-file`` of ``fake-daq``): JSON written atomically (temp file + rename) when the record ends or the
#: node exits, with at least ``{"node": str, "samples": int, "lockstep_timeouts": int, "commands": {"accepted":
#: int, "malformed": int, "clipped": int}, "watchdog": {"episodes": int, "samples_zero_force": int}}`` (the
#: bridge: no ``samples``/``lockstep_timeouts`` of its own, those are the DAQ's; the fake DAQ: no
#: ``commands.malformed``/``clipped``, those are the bridge's).  The launcher reads the run's facts from it.  The sim's
#: and the bridge's also give ``realtime_status_published``, the :data:`REALTIME_STATUS` messages they sent (the
#: launcher checks a recording against it).
PLANT_SUMMARY_KEYS = ("node", "samples", "lockstep_timeouts", "commands", "watchdog")

#: The plant's own full-rate record (``record_file`` parameter of ``structure_sim``, ``--record-file`` of
#: ``fake-daq``): an ``.npz`` written when the record ends or the node exits, one row per sample ``k`` taken:
#: ``t`` (n,) sample time (s); ``q``, ``qdot`` (n, N) floor displacement/velocity relative to the ground;
#: ``accel_abs`` (n, N) absolute floor acceleration (over ``[t_k, t_k+1)`` with the force applied there);
#: ``a_g`` (n,) ground acceleration; ``force`` (n, n_act) the story force actually applied over
#: ``[t_k, t_k+1)`` (N, after clipping and the watchdog); ``command_index`` (n,) int, the index of the sensor
#: sample whose command produced that force (-1: none, zero force).  Model units throughout.  With an evaluation
#: model ``force`` is the command sent to its actuators (their dead band, limits, dynamics and delay act after it).
PLANT_RECORD_FIELDS = ("t", "q", "qdot", "accel_abs", "a_g", "force", "command_index")

#: Which evaluation model the plant ran (docs/evaluation_model.md), when it ran one: an extra field of the plant's
#: record ``.npz`` (a JSON string) and a key of the plant summary file, both holding
#: ``structure_sim.evaluation_plant.EvaluationPlant.describe()`` (``evaluation_model`` name, the resolved
#: ``building`` report, actuator and table orders, the delay).  Absent when the plant is the design model.
PLANT_EVALUATION_KEY = "evaluation_model"
#: The ``structure_sim`` record ``.npz`` also holds the run id (key :data:`RUN_ID_KEY`, a string) when it has one.

#: Real-time accounting, counted on the plant side (where the force is applied), in the plant summary file as
#: ``"realtime": {...}`` with these keys.  A command answering sample ``k`` is *on time* when it is applied
#: before sample ``k+1`` is taken, *late* when it is applied later, *missing* when it never is;
#: ``max_command_age_samples`` is the largest ``k - command_index`` over the run; ``safe_hold_episodes`` counts
#: the watchdog episodes (no fresh command within the timeout -> zero force).
REALTIME_KEYS = ("samples", "commands_on_time", "commands_late", "commands_missing", "on_time_fraction",
                 "max_command_age_samples", "safe_hold_episodes", "plant_real_time_factor", "plant_cpu_percent")

#: The key/values of ``REALTIME_STATUS`` (one ``DiagnosticStatus`` named after the plant node, values as text,
#: ``""`` for none; ``header.stamp`` = the stamp of the last sample counted): the counts of :data:`REALTIME_KEYS` over
#: the samples taken so far (``samples``, ``commands_on_time``, ``commands_late``, ``commands_missing``,
#: ``on_time_fraction``, ``max_command_age_samples``, ``safe_hold_episodes``), as the plant summary's ``realtime``
#: gives them at the end, plus ``command_age_samples`` (``k - command_index`` of the last sample: 0 when its own
#: command was applied in time), ``interval_samples`` and ``interval_on_time`` (the samples since the previous
#: status and how many of them had their command on time), ``tick_overruns`` (free-running sample periods lost to
#: a stall) and ``samples_late`` (free-running samples taken more than a period after they were due; both so far,
#: the summary's at the end).  Level OK when every sample of the interval was on time, else WARN.
REALTIME_STATUS_KEYS = ("samples", "commands_on_time", "commands_late", "commands_missing", "on_time_fraction",
                        "max_command_age_samples", "safe_hold_episodes", "command_age_samples", "interval_samples",
                        "interval_on_time", "tick_overruns", "samples_late")

#: The control PC's own record (``record_file`` parameter of ``testbed_bridge``; ``hybrid-testbed`` writes it as
#: ``<out>/logs/testbed_bridge.record.npz``): an ``.npz`` written when the bridge exits, one row per sensor frame the
#: bridge used: ``sample`` (n,) int, the DAQ's sample index (its sequence number, unwrapped); ``seq`` (n,) int, the
#: frame's sequence number; ``stamp`` (n,) the frame's DAQ timestamp (s, DAQ clock); ``t_arrival`` (n,) when it reached
#: the socket (s, the control PC's monotonic clock; the kernel's arrival stamp where it gives one); ``raw`` (n,
#: channels) the frame's raw channel values (DAQ units); ``values`` (n, len(value_names)) the physical values after the
#: tare (model units, the channel map's contract order; the check and tare rows, before the tare is known, untared);
#: ``force`` (n, n_act) the story forces of the command sent answering the frame (N; NaN: none sent); ``t_sent`` (n,)
#: when that command left (s, monotonic; NaN: none); ``answers`` (n,) int, the sample it answers (-1: none); ``mode``
#: (n,) int, :data:`CONTROL_MODES` index; ``command`` (n, n_act) the controller's story forces that answer was made
#: of, before the arming gate's factor (N; zero for the bridge's own zero-force answers; NaN: none sent): ``force`` is
#: ``command`` times the gate's factor (1 armed, the ramp while disarming, 0 in shadow).  Beside them: ``value_names``,
#: ``actuator_names``, ``tare_names`` and ``tare`` (the offsets subtracted, model units), ``sample_rate`` (Hz).
CONTROL_RECORD_FIELDS = ("sample", "seq", "stamp", "t_arrival", "raw", "values", "force", "t_sent", "answers",
                         "mode", "command")
#: The bridge's mode per row of the control record (``mode`` = index, docs/daq_protocol.md): ``check`` (pre-test
#: checks at rest, zero force sent), ``tare`` (sensor offsets measured at rest, zero force sent), then the run phase
#: (the frame handed to the controller): ``armed`` (the controller's command sent), ``safe_hold`` (the bridge's
#: command watchdog holds zero force), ``shadow`` (not armed: the controller runs in shadow, zero force sent),
#: ``disarming`` (the disarm ramp: the command times the ramp's factor sent).
CONTROL_MODES = ("check", "tare", "armed", "safe_hold", "shadow", "disarming")
#: The modes of the run phase (a frame handed to the controller, whatever force went back).
CONTROL_RUN_MODES = ("armed", "safe_hold", "shadow", "disarming")
#: Real-time accounting of the control PC (``realtime`` of the bridge's summary file, from its record), beside
#: ``REALTIME_KEYS``: ``host_late`` frames whose answer left more than a period after the frame arrived (the
#: control PC was late), ``daq_late`` frames that arrived more than a period after the DAQ's nominal schedule
#: (the DAQ or the network was late).
CONTROL_REALTIME_KEYS = ("host_late", "daq_late")

#: name -> ROS type string, for every contract topic.
TOPIC_TYPES: dict[str, str] = {t.name: t.type for t in TOPICS}


def message_class(type_name: str) -> Any:
    """The Python message class of a ROS type string (``sensor_msgs/msg/JointState``)."""
    pkg, kind, cls = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)


def qos() -> Any:
    """The contract's QoS profile (reliable, keep-last ``QOS_DEPTH``, volatile)."""
    from rclpy.qos import QoSProfile
    return QoSProfile(depth=QOS_DEPTH)


#: Topics whose writer keeps its history for a late-joining reader (transient local, keep-last ``QOS_DEPTH``): the
#: controller's status is published from its start (1 Hz), and the plant's real-time status from its first samples
#: (10 Hz of sample time: 200 Hz in a lock-step run at 20 x real time), before a recorder started with the run may
#: have matched them; a transient-local reader (``hybrid-record``) then gets the statuses it missed, so none is lost
#: to the record (seen: the first 2 real-time statuses of a lock-step run, ``before_start`` 2).
HISTORY_TOPICS = frozenset({CONTROLLER_STATUS, REALTIME_STATUS})


def history_qos() -> Any:
    """QoS of :data:`HISTORY_TOPICS` (reliable, keep-last ``QOS_DEPTH``, transient local).  A volatile reader
    (the default :func:`qos`) matches it too and gets only what is published after it matched."""
    from rclpy.qos import DurabilityPolicy, QoSProfile
    return QoSProfile(depth=QOS_DEPTH, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def latched_qos() -> Any:
    """QoS of latched topics (transient local, depth 1)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile
    return QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def resolve(namespace: str, name: str) -> str:
    """The absolute name of a relative contract name in ``namespace`` (``/lab1`` + ``structure/sensors``)."""
    if name.startswith("/"):
        return name
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"
