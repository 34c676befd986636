"""Managed (ROS 2 lifecycle) nodes of the suite and the client that drives them through the standard services.

:class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode`` (``~/change_state``, ``~/get_state``, ...: ``ros2
lifecycle set /active_controller activate`` works where the ROS CLI is installed) whose transitions mean
(:mod:`hybrid_common.arming`):

* **configure**: :meth:`ManagedNode.configure_node` loads the model and the design and checks them (the bridge
  also its channel map); a failure is logged with its reason and the node stays unconfigured (its read-only
  parameters cannot change without a restart, so a second configure reports the same reason);
* **inactive**: sensors stream, the controller runs its law in shadow, zero force;
* **activate** = :meth:`ManagedNode.arm`; **deactivate** = :meth:`ManagedNode.disarm` (ramped to zero);
* **cleanup** is refused (restart the node to load another design); shutdown is accepted.

With the parameter ``autostart`` (default true, :data:`hybrid_common.params.AUTOSTART`) a node configures and
arms itself in its constructor, as an unmanaged node would, and a configure failure is raised (exit 2).

:class:`LifecycleClient` is the manager's side: waits for a node's services and requests transitions by label.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from .errors import StartupError
from .params import AUTOSTART, EXECUTOR, declare_table

#: The rows a managed node declares before it is configured (:meth:`ManagedNode.start`); its configure declares
#: the rest of its table.
START_ROWS = (AUTOSTART, EXECUTOR)
START_NAMES = tuple(r.name for r in START_ROWS)
#: Transition labels of the standard state machine the suite uses.
CONFIGURE, ACTIVATE, DEACTIVATE, SHUTDOWN = "configure", "activate", "deactivate", "shutdown"
#: Primary state labels.
UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = "unconfigured", "inactive", "active", "finalized"


class ManagedNode(LifecycleNode):
    """A lifecycle node of the suite (see the module docstring).  Subclasses implement :meth:`configure_node`
    (and, with a force, :meth:`arm` and :meth:`disarm`), and call :meth:`start_lifecycle` at the end of their
    constructor."""

    #: the rows :meth:`start_lifecycle` declares (a subset of :data:`START_ROWS` with ``autostart``)
    start_rows: tuple[Any, ...] = START_ROWS

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.configured = False
        self.configure_error: BaseException | None = None
        self.use_events_executor = False  # from the ``executor`` row, in :meth:`start`

    # -- to implement ------------------------------------------------------------------------
    def configure_node(self) -> None:
        """Load and check everything; create publishers, subscriptions and timers.  Any exception fails the
        transition (logged; with ``autostart`` raised from the constructor: a :class:`StartupError` is exit 2)."""
        raise NotImplementedError

    def arm(self) -> None:
        """Let the force through from the next sample (a node without a force, the design node: nothing)."""

    def disarm(self) -> None:
        """Ramp the force to zero (``disarm_ramp_s``), then shadow (a node without a force: nothing)."""

    # -- state machine -----------------------------------------------------------------------
    def start_lifecycle(self, autostart: bool | None = None) -> None:
        """Declare :attr:`start_rows` (``use_events_executor`` from ``executor``); with ``autostart`` (``None``:
        the parameter's; a composed node gets ``False``, its host drives it) :meth:`configure_and_arm` now."""
        values = declare_table(self, self.start_rows)
        self.use_events_executor = values.get("executor") == "events"
        if not (values["autostart"] if autostart is None else autostart):
            self.get_logger().info("unconfigured: waiting for the transitions on ~/change_state")
            return
        self.configure_and_arm()

    def configure_and_arm(self, arm: bool = True) -> None:
        """Configure in-process (raising the configure error) and, with ``arm``, activate."""
        if not self.configured:
            self.trigger_configure()
        if not self.configured:
            raise self.configure_error or StartupError("configure failed")
        if arm:
            self.trigger_activate()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.configure_error is not None:
            self.get_logger().error(f"configure refused: {self.configure_error} (restart the node)")
            return TransitionCallbackReturn.FAILURE
        try:
            self.configure_node()
        except Exception as exc:  # noqa: BLE001 - any failure is a failed transition, never a dead node
            self.configure_error = exc
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.configured = True
        self.get_logger().info("configured: inactive (sensors stream, zero force)")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.arm()
        self.get_logger().info("activated: armed")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.disarm()
        self.get_logger().info("deactivated: disarming (force ramped to zero)")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().warning("cleanup refused: restart the node to load another design")
        return TransitionCallbackReturn.FAILURE

    def lifecycle_state(self) -> str:
        """The primary state's label (``unconfigured``, ``inactive``, ``active``, ``finalized``)."""
        return str(self._state_machine.current_state[1])


class LifecycleError(RuntimeError):
    """A lifecycle service did not appear or a transition failed."""


class LifecycleClient:
    """Drives one managed node through its standard services (``<node>/change_state``, ``<node>/get_state``).

    ``spin(timeout_s)`` is one executor step of the caller's (the launcher's turns a stop signal into an
    exception there); it must serve ``node``.
    """

    def __init__(self, node: Any, target: str, spin: Callable[[float], None]) -> None:
        """``target``: the managed node's absolute name (``/lab1/active_controller``)."""
        self.target = target
        self.spin = spin
        self._change = node.create_client(ChangeState, f"{target}/change_state")
        self._get = node.create_client(GetState, f"{target}/get_state")

    def wait(self, timeout_s: float) -> None:
        """Until both services are available; :class:`LifecycleError` after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while not (self._change.service_is_ready() and self._get.service_is_ready()):
            if time.monotonic() > end:
                raise LifecycleError(f"{self.target}: lifecycle services not available after {timeout_s:g} s")
            self.spin(0.05)

    def _call(self, client: Any, request: Any, timeout_s: float, what: str) -> Any:
        self.wait(timeout_s)
        future = client.call_async(request)
        end = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > end:
                raise LifecycleError(f"{self.target}: no answer to {what} within {timeout_s:g} s")
            self.spin(0.05)
        return future.result()

    def change(self, transition: str, timeout_s: float = 10.0) -> None:
        """Request ``transition`` (a label: ``configure``, ``activate``, ``deactivate``, ``shutdown``); raise
        :class:`LifecycleError` when it fails (the node's log says why)."""
        req = ChangeState.Request()
        req.transition.label = transition
        if not self._call(self._change, req, timeout_s, transition).success:
            raise LifecycleError(f"{self.target}: transition {transition!r} failed (in state "
                                 f"{self.state(timeout_s)!r}; the node's log has the reason)")

    def state(self, timeout_s: float = 10.0) -> str:
        """The node's primary state label."""
        return str(self._call(self._get, GetState.Request(), timeout_s, "get_state").current_state.label)
