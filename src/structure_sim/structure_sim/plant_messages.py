"""The plant side's monitoring messages and its command input (``docs/topic_contract.md``), once for the sim and
the bridge."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import AccelStamped
from hybrid_common.cdr import (
    CdrError,
    FloatValues,
    JointStateDecoder,
    StatusEntry,
    decode_joint_state,
    encode_diagnostic_array,
)
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hybrid_common import contract

#: Shortest interval between two warnings from one call site of the plant nodes (rclpy's ``throttle_duration_sec``,
#: which throttles per call site), s: a fault that repeats every sample is logged once a second, counted always.
WARN_INTERVAL_S = 1.0

#: ``handler((sec, nanosec), names, effort)`` of a command (:class:`CommandInput`).
CommandHandler = Callable[[tuple[int, int], Sequence[str], FloatValues], None]

#: ``header.frame_id`` of every plant-side message.
FRAME_ID = contract.FRAME_ID


def ground_message(sec: int, nanosec: int, ground_acceleration: float) -> AccelStamped:
    """``structure/ground_acceleration``: ``accel.linear.x`` = ``a_g`` (model units, m/s^2 for SI)."""
    g = AccelStamped()
    g.header.stamp.sec, g.header.stamp.nanosec = sec, nanosec
    g.header.frame_id = FRAME_ID
    g.accel.linear.x = float(ground_acceleration)
    return g


def response_message(sec: int, nanosec: int, floor_names: Sequence[str], q: np.ndarray, qdot: np.ndarray,
                     abs_acc: np.ndarray) -> JointState:
    """``structure/response``: floor displacement and velocity relative to the ground (m, m/s) and absolute
    floor acceleration (m/s^2), one entry per floor."""
    r = JointState()
    r.header.stamp.sec, r.header.stamp.nanosec = sec, nanosec
    r.header.frame_id = FRAME_ID
    r.name = list(floor_names)
    r.position, r.velocity, r.effort = q.tolist(), qdot.tolist(), abs_acc.tolist()
    return r


def realtime_status(sec: int, nanosec: int, node: str, figures: dict[str, Any], previous: tuple[int, int],
                    safe_hold_episodes: int, tick_overruns: int | None,
                    samples_late: int | None = None) -> tuple[bytes, tuple[int, int]]:
    """A plant's ``structure/realtime_status`` (:func:`realtime_status_message`) from its ``figures`` so far and
    ``previous`` (samples, commands on time) of its last status: the interval since then added; the message and the
    new ``previous``.  ``tick_overruns`` and ``samples_late``: the free-running sim's clock (``None``: not a sim's,
    sent as ``""``)."""
    n0, on0 = previous
    out = {**figures, "safe_hold_episodes": safe_hold_episodes, "interval_samples": figures["samples"] - n0,
           "interval_on_time": figures["commands_on_time"] - on0, "tick_overruns": tick_overruns,
           "samples_late": samples_late}
    return (realtime_status_message(sec, nanosec, node, out),
            (int(figures["samples"]), int(figures["commands_on_time"])))


def realtime_status_message(sec: int, nanosec: int, node: str, figures: dict[str, Any]) -> bytes:
    """``structure/realtime_status`` (a serialized ``DiagnosticArray``, published as it is: no message conversion
    on the thread that answers the samples): one ``DiagnosticStatus`` named ``node`` with the key/values of
    ``contract.REALTIME_STATUS_KEYS`` from ``figures`` (text: integers as such, ``on_time_fraction`` with every
    digit of the float, ``""`` for ``None``; behind the bridge also ``contract.CONTROL_REALTIME_KEYS``, host-late and
    DAQ-late); level OK when every sample of the interval was on time, else WARN;
    the message says the on-time percentage so far."""
    def text(v: Any) -> str:  # noqa: ANN401 - int, float or None
        return "" if v is None else repr(float(v)) if isinstance(v, float) else str(int(v))

    ok = figures["interval_on_time"] == figures["interval_samples"]
    keys = contract.REALTIME_STATUS_KEYS + tuple(k for k in contract.CONTROL_REALTIME_KEYS if k in figures)
    status = StatusEntry(ord(DiagnosticStatus.OK if ok else DiagnosticStatus.WARN), node,
                         f"on time {100.0 * figures['on_time_fraction']:.3f} % of {figures['samples']} samples", "",
                         [(k, text(figures[k])) for k in keys])
    return encode_diagnostic_array(sec, nanosec, FRAME_ID, [status])


class CommandInput:
    """The plant side's ``actuators/command`` input, once for the sim and the bridge.

    Every command goes to ``handler((sec, nanosec), names, effort)``.  It comes in one of three ways:

    * serialized CDR (``serialized``): a fast path when the names are the model's in model order, else the
      general decode; an undecodable message is handed on as ``((-1, 0), [], [])``, a malformed command;
    * message objects;
    * composed: through :meth:`on_serialized`, called in-process by the controller.  No subscription is made
      then, so nothing outside the process can command the actuators.
    """

    def __init__(self, node: Node, actuator_names: Sequence[str], handler: CommandHandler, qos: Any,
                 serialized: bool = True, composed: bool = False, run_id: str = "") -> None:
        self.handler = handler
        self.names = list(actuator_names)
        self.node = node
        # a run id: only this run's commands (header.frame_id = the run id, contract.command_frame_id); without one,
        # any frame id
        self.run_id = run_id
        self.frame_id = contract.command_frame_id(run_id)
        self.foreign = 0  # commands of another run (ignored)
        self._decoder = JointStateDecoder(self.frame_id, self.names, "effort")
        self.subscription = None
        if composed:
            self.topic = f"{contract.COMMAND} (in-process)"
            return
        callback = self.on_serialized if serialized else self.on_message
        self.subscription = node.create_subscription(JointState, contract.COMMAND, callback, qos, raw=serialized)
        self.topic = self.subscription.topic_name

    def on_serialized(self, data: bytes) -> None:
        """One serialized ``actuators/command``."""
        fast = self._decoder.fast(data)
        if fast is not None:
            self.handler((fast[0], fast[1]), self.names, fast[2])
            return
        try:
            d = decode_joint_state(data)
        except CdrError:
            self.handler((-1, 0), [], [])
            return
        if self._own(d.frame_id):
            self.handler((d.sec, d.nanosec), d.names, d.effort)

    def on_message(self, msg: JointState) -> None:
        """One ``actuators/command`` message object."""
        if self._own(msg.header.frame_id):
            self.handler((msg.header.stamp.sec, msg.header.stamp.nanosec), list(msg.name), list(msg.effort))

    def _own(self, frame_id: str) -> bool:
        """Whether a command with ``frame_id`` belongs to this run (always, without a run id); another run's is
        counted and logged (once a second), never applied."""
        if not self.run_id or frame_id == self.frame_id:
            return True
        self.foreign += 1
        self.node.get_logger().warning(
            f"{self.topic}: command of another run ignored (frame_id {frame_id!r}, this run {self.run_id!r}; "
            f"{self.foreign} ignored): two testbeds in one domain and namespace?",
            throttle_duration_sec=WARN_INTERVAL_S)
        return False

    def publisher_count(self) -> int | None:
        """Publishers matched on the subscription (``None`` when composed: there is none)."""
        return None if self.subscription is None else self.subscription.get_publisher_count()


def start_missing(node: Node, pub_sensors: Any, wait_for: int, start_gate: str) -> str:
    """What the run still waits for before it starts ('' = nothing): ``wait_for`` subscribers on ``pub_sensors``
    (``structure/sensors``), among them one of the node ``start_gate`` in ``node``'s namespace (if given: a
    subscriber of another node, such as a recorder started by hand, is not the go).  Command publishers are not
    counted (any node's would do, another run's too): a lock-step plant's start is the handshake of
    :class:`StartHandshake`, which waits for this run's answer to sample 0."""
    n_sub = pub_sensors.get_subscription_count()
    if n_sub < wait_for:
        return f"{n_sub} of {wait_for} subscriber(s) on {pub_sensors.topic_name}"
    if start_gate:
        ns = node.get_namespace()
        if not any(i.node_name == start_gate and i.node_namespace == ns
                   for i in node.get_subscriptions_info_by_topic(pub_sensors.topic_name)):
            return f"no subscription of the start gate {start_gate} on {pub_sensors.topic_name}"
    return ""


class StartHandshake:
    """The lock-step start (ROS-free bookkeeping, once for the sim and the bridge): sample 0 goes out, and again
    every ``period`` s (the same message: index, values, stamp) until the first command of this run answering it
    arrives -- whichever side of discovery finished last (the controller's subscription, or the plant's command
    subscription), sample 0 and its answer get through, and no other run's controller can start the plant (its
    commands never reach the handler, :class:`CommandInput`).  An answer to sample 0 after the first one (to one
    of its copies) is counted, ``extra_answers``, and dropped: sample 0 was answered once.  ``timeout`` s
    (wall) without an answer: :meth:`due` says so and the run steps without it (the caller counts a lock-step
    timeout).  ``repeats``: copies of sample 0 sent after the first; none is a sample of the run (not late, not
    missing: the record and the real-time figures have one row for sample 0)."""

    def __init__(self, period: float, timeout: float) -> None:
        self.period = float(period)
        self.timeout = float(timeout)
        self.active = False  # sent, not answered yet
        self.answered = False  # sample 0 was answered (the run stepped on the answer)
        self.stamp: tuple[int, int] | None = None  # sample 0's stamp
        self.repeats = 0
        self.extra_answers = 0
        self._t0 = 0.0

    def begin(self, stamp: tuple[int, int], now: float) -> None:
        """Sample 0 (stamp ``stamp``) went out at ``now`` (monotonic s)."""
        self.active, self.stamp, self._t0 = True, stamp, now

    def due(self, now: float) -> str:
        """At a repeat tick: ``'repeat'`` (send sample 0 again, counted), ``'timeout'`` (no answer within
        ``timeout``: the handshake ends unanswered) or ``''`` (nothing: not waiting)."""
        if not self.active:
            return ""
        if now - self._t0 >= self.timeout:
            self.active = False
            return "timeout"
        self.repeats += 1
        return "repeat"

    def extra(self, stamp: tuple[int, int]) -> bool:
        """Whether a well-formed command of this run with ``stamp`` answers a copy of sample 0 after sample 0 was
        answered (counted, ``extra_answers``: the caller drops it, sample 0's answer was applied once)."""
        if self.answered and stamp == self.stamp:
            self.extra_answers += 1
            return True
        return False

    def answer(self, stamp: tuple[int, int]) -> bool:
        """Whether an accepted command of this run with ``stamp`` is the answer to sample 0 that ends the
        handshake (the caller steps)."""
        if self.active and stamp == self.stamp:
            self.active, self.answered = False, True
            return True
        return False

    def as_dict(self) -> dict[str, Any]:
        """The summary's ``start_handshake``."""
        return {"repeat_period": self.period, "repeats": self.repeats, "answered": self.answered,
                "extra_answers": self.extra_answers}
