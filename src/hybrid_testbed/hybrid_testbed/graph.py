"""The launcher's own ROS side: the observer node (the run's start gate and its progress), graph readiness, and
spinning that turns a stop signal into :class:`Interrupted` at a safe point.

Topic names are the contract's relative names (:mod:`hybrid_common.contract`), so the observer created in the
testbed's namespace sees that testbed's topics only; graph queries use :func:`hybrid_common.contract.resolve`.
"""

from __future__ import annotations

import json
import select
import sys
import termios
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.errors import Interrupted
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from hybrid_common import contract

from .children import ChildFailed

#: Reader history of the observer, deeper than the writers' (``contract.QOS_DEPTH``): the middleware buffers if
#: Python falls behind.
OBSERVER_DEPTH = 2000

#: The launcher's own node (the observer).
OBSERVER_NAME = "hybrid_testbed_recorder"

#: The launcher's arming service (``std_srvs/Trigger``, on the observer node: ``/<ns>/hybrid_testbed_recorder/arm``)
#: for ``arm: manual``.
ARM_SERVICE = "~/arm"

_STOP_SIGNAL: list[int] = []  # set by request_stop while the nodes run


def request_stop(signum: int, _frame: Any) -> None:
    """Signal handler while the nodes run: only a flag.  A KeyboardInterrupt raised asynchronously could land inside
    an rclpy (pybind11) call and come out as an unrelated error; the loops raise it themselves (:func:`spin_once`)."""
    _STOP_SIGNAL.append(signum)


def clear_stop() -> None:
    """Forget earlier stop requests (start of a run)."""
    _STOP_SIGNAL.clear()


def check_stop() -> None:
    """Raise :class:`Interrupted` if a stop signal arrived."""
    if _STOP_SIGNAL:
        raise Interrupted(_STOP_SIGNAL[0])


def spin_once(executor: Any, timeout: float) -> None:
    """One executor step of at most ``timeout`` s, then :func:`check_stop`."""
    executor.spin_once(timeout_sec=timeout)
    check_stop()


def spin_for(executor: Any, seconds: float) -> None:
    """Spin for ``seconds`` s (wall)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        spin_once(executor, min(0.05, max(0.0, end - time.monotonic())))


class Observer(Node):
    """The launcher's node in the testbed's namespace: follows the run's progress on ``structure/response``, keeps
    the design's ``u`` from ``controller/floor_forces`` (monitoring, for the saved run) and the design node's latched
    ``hybrid_design/push_status``; its ``structure/sensors`` subscription is the start gate (the plant waits for
    it).  The results come from the plant's own record, not from here."""

    def __init__(self, namespace: str = "") -> None:
        super().__init__(OBSERVER_NAME, namespace="/" + namespace.strip("/"))
        self.namespace = namespace.strip("/")
        self.qos = QoSProfile(depth=OBSERVER_DEPTH)
        self.response: set[int] = set()  # stamps (ns) of the responses received
        self.floor_forces: dict[int, list[float]] = {}
        self.input_names: list[str] = []
        self.first_stamp_ns: int | None = None
        self.last_stamp_ns = 0
        self.push_status: dict[str, Any] | None = None
        self.subs = [
            self.create_subscription(JointState, contract.RESPONSE, self._on_response, self.qos),
            self.create_subscription(JointState, contract.FLOOR_FORCES, self._on_u, self.qos),
        ]
        self.create_subscription(String, contract.PUSH_STATUS, self._on_push_status, contract.latched_qos())
        #: the controller's last switch from its status (``switch``, ``switch_design_id``, ``switch_reason``): a
        #: composed controller answers a push "accepted, switching" and installs it once prepared
        self.controller_switch: dict[str, str] = {}
        self.create_subscription(DiagnosticArray, contract.CONTROLLER_STATUS, self._on_controller_status,
                                 contract.qos())
        self.pretest: dict[str, Any] | None = None  # the bridge's latched pre-test phase (DAQ mode)
        self.create_subscription(String, contract.PRETEST_STATUS, self._on_pretest, contract.latched_qos())
        self.gate: Subscription | None = None
        self.arm_requested = False
        #: the launcher waits for the operator (``arm: manual``, after the pre-test checks): ``~/arm`` is refused
        #: before
        self.arm_open = False
        self.create_service(Trigger, ARM_SERVICE, self._on_arm)

    def _on_arm(self, _request: Any, response: Any) -> Any:
        """``~/arm``: the operator's go (``arm: manual``); the launcher arms the nodes from its loop.  Refused until
        the launcher waits for it (in DAQ mode: until the pre-test checks and the tare passed)."""
        if not self.arm_open:
            response.success = False
            response.message = ("not ready to arm: the pre-test checks and the tare have not passed"
                                if self.pretest is not None else "not ready to arm: the nodes are starting")
            return response
        already = self.arm_requested
        self.arm_requested = True
        response.success = True
        response.message = "already requested" if already else "arming: activating the controller and the plant"
        return response

    @staticmethod
    def _ns(msg: Any) -> int:
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def _on_response(self, msg: Any) -> None:
        k = self._ns(msg)
        self.response.add(k)
        if self.first_stamp_ns is None or k < self.first_stamp_ns:
            self.first_stamp_ns = k
        self.last_stamp_ns = max(self.last_stamp_ns, k)

    def _on_u(self, msg: Any) -> None:
        self.floor_forces[self._ns(msg)] = list(msg.effort)
        self.input_names = list(msg.name)

    def _on_sensors(self, _msg: Any) -> None:
        pass

    def _on_push_status(self, msg: Any) -> None:
        self.push_status = parse_push_status(msg.data)

    def _on_controller_status(self, msg: Any) -> None:
        for st in msg.status[:1]:
            values = {kv.key: kv.value for kv in st.values}
            self.controller_switch = {k: values.get(k, "") for k in ("switch", "switch_design_id", "switch_reason")}

    def _on_pretest(self, msg: Any) -> None:
        status = parse_json_status(msg.data, contract.PRETEST_STATUS_KEYS)
        if status is not None and status["phase"] in contract.PRETEST_PHASES:
            self.pretest = status

    def sim_time(self) -> float:
        """Simulated seconds covered by the responses received so far."""
        return (self.last_stamp_ns - (self.first_stamp_ns or 0)) * 1e-9 if self.response else 0.0

    def open_gate(self) -> None:
        """Subscribe ``structure/sensors``: the plant starts once it sees every expected subscriber."""
        if self.gate is None:
            self.gate = self.create_subscription(JointState, contract.SENSORS, self._on_sensors, self.qos)

    def matched(self) -> bool:
        """Every observer subscription has a publisher."""
        return all(s.get_publisher_count() > 0 for s in self.subs)

    def topic(self, name: str) -> str:
        """The absolute name of a contract topic in this testbed's namespace."""
        return contract.resolve(self.namespace, name)


def wait_operator(executor: Any, observer: Observer, log: Callable[[str], None], check: Callable[[], None],
                  running: Callable[[], bool]) -> bool:
    """``arm: manual``: spin (running ``check()`` between steps) until the operator arms (True): a line on stdin
    when it is a TTY (the prompt goes to stderr; what was typed before it is discarded), or a call of the observer's
    :data:`ARM_SERVICE`; False when ``running()`` turns false first (the plant ended the run unarmed)."""
    tty = sys.stdin is not None and sys.stdin.isatty()
    service = observer.resolve_service_name(ARM_SERVICE, only_expand=True)
    if tty:  # an Enter pressed before the prompt is no go: discard what was typed meanwhile
        termios.tcflush(sys.stdin.fileno(), termios.TCIFLUSH)
    observer.arm_open = True
    log("waiting for the operator to arm: " + ("press Enter here, or " if tty else "")
        + f"ros2 service call {service} std_srvs/srv/Trigger")
    while not observer.arm_requested:
        if not running():
            observer.arm_open = False
            log("the run ended before the operator armed: nothing was armed")
            return False
        spin_once(executor, 0.05)
        check()
        if tty and select.select([sys.stdin], [], [], 0.0)[0]:
            sys.stdin.readline()
            observer.arm_requested = True
    log("operator armed")
    return True


def wait_pretest(executor: Any, observer: Observer, log: Callable[[str], None], check: Callable[[], None],
                 running: Callable[[], bool], limit_s: float) -> bool:
    """DAQ mode: spin (running ``check()`` between steps) until the bridge's latched pre-test status
    (``contract.PRETEST_STATUS``) says the checks and the tare passed (True) or refused the run (False: the bridge
    then ends the run without a force, its summary names the failed check), or ``running()`` turns false (the
    control host exited: False); :class:`~.children.ChildFailed` after ``limit_s`` wall s without an outcome."""
    end = time.monotonic() + limit_s
    while running():
        spin_once(executor, 0.05)
        check()
        status = observer.pretest or {}
        if status.get("phase") == "passed":
            log("pre-test checks and tare passed: " + ", ".join(
                f"{c['name']} {c['value']:.3g} <= {c['limit']:g}" for c in status["checks"]
                if c.get("value") is not None))
            return True
        if status.get("phase") == "refused":
            log(f"arming refused: {status['refused']}")
            return False
        if time.monotonic() > end:
            raise ChildFailed(f"pre-test: no outcome after {limit_s:g} wall s")
    return False


def parse_json_status(text: str, keys: tuple[str, ...]) -> dict[str, Any] | None:
    """The JSON object of a latched status message, or None when it is not a JSON object with ``keys``."""
    try:
        status = json.loads(text)
    except ValueError:
        return None
    if not isinstance(status, dict) or any(k not in status for k in keys):
        return None
    return status


def parse_push_status(text: str) -> dict[str, Any] | None:
    """The JSON of a ``PUSH_STATUS`` message, or None when it is not a JSON object with ``PUSH_STATUS_KEYS``."""
    return parse_json_status(text, contract.PUSH_STATUS_KEYS)


def _node_set(infos: Any, namespace: str) -> set[str]:
    ns = "/" + namespace.strip("/")
    return {i.node_name for i in infos if i.node_namespace == ns}


def graph_ready(node: Observer, plant_node: str = contract.NODE_SIM,
                record_topics: tuple[str, ...] = (), composed: bool = False, live: bool = False) -> tuple[bool, str]:
    """Every endpoint of the run is in the graph (publishers/subscriptions by node name, in the observer's
    namespace); returns (ok, missing).  ``plant_node``: ``structure_sim`` or ``testbed_bridge``; ``record_topics``:
    contract topics ``hybrid_record`` must subscribe, each with a publisher in the graph; ``composed``: plant and
    controller in one process, whose hot path is a call (no ``actuators/command`` subscription at the plant, no
    ``structure/sensors`` one at the controller); ``live``: ``hybrid_live`` subscribes ``structure/response``."""
    def pubs(topic: str) -> set[str]:
        return _node_set(node.get_publishers_info_by_topic(node.topic(topic)), node.namespace)

    def subs(topic: str) -> set[str]:
        return _node_set(node.get_subscriptions_info_by_topic(node.topic(topic)), node.namespace)

    P, C = plant_node, contract.NODE_CONTROLLER
    need = [
        (P in pubs(contract.SENSORS), f"{P} publisher {node.topic(contract.SENSORS)}"),
        (P in pubs(contract.RESPONSE), f"{P} publisher {node.topic(contract.RESPONSE)}"),
        (P in pubs(contract.GROUND_ACCELERATION), f"{P} publisher {node.topic(contract.GROUND_ACCELERATION)}"),
        (composed or P in subs(contract.COMMAND), f"{P} subscription {node.topic(contract.COMMAND)}"),
        (composed or C in subs(contract.SENSORS), f"{C} subscription {node.topic(contract.SENSORS)}"),
        (C in pubs(contract.COMMAND), f"{C} publisher {node.topic(contract.COMMAND)}"),
        (C in pubs(contract.FLOOR_FORCES), f"{C} publisher {node.topic(contract.FLOOR_FORCES)}"),
        (node.matched(), "recorder subscriptions matched"),
    ]
    for topic in record_topics:
        need.append((contract.NODE_RECORDER in subs(topic) and bool(pubs(topic)),
                     f"{contract.NODE_RECORDER} subscription {node.topic(topic)} matched"))
    if live:
        need.append((contract.NODE_LIVE in subs(contract.RESPONSE),
                     f"{contract.NODE_LIVE} subscription {node.topic(contract.RESPONSE)}"))
    missing = [what for ok, what in need if not ok]
    return not missing, ", ".join(missing)


#: The node names of one testbed (the launcher's observer among them); two of one name in a namespace are two
#: testbeds (``hybrid_record`` is not one: a recorder started by hand beside a run is allowed).
TESTBED_NODES = (contract.NODE_SIM, contract.NODE_BRIDGE, contract.NODE_CONTROLLER, contract.NODE_DESIGN,
                 OBSERVER_NAME)


def other_testbed(node: Observer, own: dict[str, int]) -> list[str]:
    """The testbed nodes in the observer's namespace beyond this launcher's own (``own``: name -> how many of it
    this launcher started, the observer counts itself): the fully qualified names of another testbed's nodes, or
    ``[]``."""
    ns = "/" + node.namespace if node.namespace else "/"
    seen: dict[str, int] = {}
    for name, namespace in node.get_node_names_and_namespaces():
        if namespace == ns and name in TESTBED_NODES:
            seen[name] = seen.get(name, 0) + 1
    return sorted(contract.resolve(node.namespace, n) for n, k in seen.items() if k > own.get(n, 0))
