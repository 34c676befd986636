"""``hybrid-control-host``: the plant interface and the active controller composed in one process.

A free-running testbed at 1 kHz leaves 1 ms per sample for sensor frame -> control law -> actuator frame.  Between
two rclpy processes the DDS round trip alone takes 0.55-0.9 ms here, so the hot path cannot cross a process
boundary.  ros2_control solves the same problem in the same way: its controller manager runs ``read()`` ->
controllers' ``update()`` -> ``write()`` in one real-time loop of one process, and topics carry only monitoring.

This host builds two ordinary nodes in one process, their callbacks on one executor:

* the plant interface: ``testbed_bridge`` (:class:`structure_sim.bridge.TestbedBridgeNode`, the DAQ's UDP frames)
  or ``structure_sim`` (:class:`structure_sim.node.StructureSimNode`, free-running);
* ``active_controller`` (:class:`active_controller.node.ActiveControllerNode`).

Each is built with ``composed=True`` and the two are linked (:func:`link`).  The hot path is then a function call:
the plant's sample, serialized as the ``structure/sensors`` CDR, goes to
:meth:`~active_controller.node.ActiveControllerNode.on_local_sample`.  The command comes back, as the
``actuators/command`` CDR, through the plant's ``on_local_command`` before the plant takes its next sample.  This
is rclcpp's intra-process hand-off, which rclpy lacks, at the level of the serialized message.  The hot path runs
off the executor's thread, on a thread of the plant's named the hot path (:mod:`hybrid_common.hot_path_thread`; the
launcher gives it a ``SCHED_FIFO`` priority one step above the process's other threads): the bridge's UDP reader
(a frame as it arrives) or the sim's sample clock (:class:`structure_sim.sample_clock.SampleClockThread`: each
sample at its absolute deadline ``t0 + k T``, late and lost samples counted as in a sim of its own).  It runs
under the plant's lock, which :func:`link` makes the controller's: the controller's executor callbacks (its
``set_parameters`` service on a design push, the status, the stale check) run beside the samples, never in the
middle of one, and take the lock only for what they read or swap.

Everything else stays as it is when the nodes run apart:

* node names, parameters and services, and the status and monitoring topics;
* the plant's full-rate record, the summary files and the command watchdogs;
* the controller's plausibility and stale checks.

``structure/sensors`` and ``actuators/command`` are published too, at the monitoring rate, for observers.  Nothing
from outside the process can command the plant.  Lock-step runs keep separate processes (a lock-step plant steps
on each command message).

Lifecycle (both nodes are lifecycle nodes, ``hybrid_common.lifecycle``): with ``--lifecycle auto`` (the default)
the host configures the plant interface and the controller, then activates (arms) the controller and the plant,
before the first sample, so a standalone host runs as before; with ``--lifecycle managed`` both stay unconfigured
and a manager drives them through their standard services (``/<ns>/<node>/change_state``): the launcher
(``hybrid-testbed --arm auto|manual``) or an operator with ``ros2 lifecycle set``.  The ``autostart`` parameter of
the two nodes is not used here: the host decides.

Parameters: one ``--params-file`` with a section per node (``/<ns>/testbed_bridge`` or ``/<ns>/structure_sim``, and
``/<ns>/active_controller``), each node's own table (``docs/parameters.md``).

Usage: ``hybrid-control-host --plant {bridge,sim} [--lifecycle {auto,managed}] --ros-args --params-file FILE
[-r __ns:=/NS ...]``.
Exit codes: 0 on SIGINT/SIGTERM or the plant's normal end, 2 when a node cannot start.
"""

from __future__ import annotations

import argparse
import gc
import sys
from typing import Any

from active_controller.node import ActiveControllerNode
from hybrid_common.errors import StartupError
from hybrid_common.hot_path_thread import HOT_PATH_SWITCH_INTERVAL_S
from hybrid_common.model import ModelError
from hybrid_common.ros_runtime import run_nodes
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from structure_sim.daq_channels import ChannelMapError
from structure_sim.ground_motion import GroundMotionError

from structure_sim import bridge, node

#: The plant interfaces the host can compose with the controller.
PLANTS = ("bridge", "sim")
#: ``--lifecycle``: the host configures and arms both nodes itself, or a manager does over the services.
LIFECYCLE_MODES = ("auto", "managed")


def link(plant: Any, controller: ActiveControllerNode) -> None:
    """Connect the hot path in-process: plant samples -> controller, controller commands -> plant.  The plant's
    lock becomes the controller's, so the controller's executor callbacks (stale check, status, parameters) never
    run while a sample is being answered on the plant's hot-path thread (the bridge's reader, the sim's clock)."""
    if not (getattr(plant, "composed", False) and getattr(controller, "composed", False)):
        raise ValueError("link: both nodes must be built with composed=True")
    lock = getattr(plant, "lock", None)
    if lock is not None:
        controller.lock = lock
    controller.local_plant = plant.on_local_command
    plant.local_controller = controller.on_local_sample


def make_nodes(plant: str, lifecycle: str = "auto") -> list[Node]:
    """The plant interface then the controller, linked, and (``lifecycle`` auto) configured and armed: the plant
    configured first, the controller armed before the plant, so the first sample is answered armed.  The nodes made
    are destroyed if a later step fails."""
    if plant not in PLANTS:
        raise StartupError(f"--plant: {plant!r} is not one of {', '.join(PLANTS)}")
    plant_node: Any = bridge.TestbedBridgeNode(composed=True) if plant == "bridge" else node.StructureSimNode(
        composed=True)
    try:
        controller = ActiveControllerNode(composed=True)
    except BaseException:
        plant_node.close()
        plant_node.destroy_node()
        raise
    link(plant_node, controller)
    if lifecycle == "auto":
        try:
            plant_node.configure_and_arm(arm=False)
            controller.configure_and_arm()
            plant_node.configure_and_arm()
        except BaseException:
            _destroy([plant_node, controller])
            raise
    gc.freeze()  # start-up objects out of the collector's reach: no multi-ms full collections mid-run
    return [plant_node, controller]


def _destroy(nodes: list[Any]) -> None:
    """Destroy nodes that were made (the bridge's socket and reader thread, the sim's clock thread closed first)."""
    for n in nodes:
        if isinstance(n, bridge.TestbedBridgeNode | node.StructureSimNode):
            n.close()
        n.destroy_node()


def _plant_and_controller(nodes: list[Node]) -> tuple[bridge.TestbedBridgeNode | node.StructureSimNode,
                                                      ActiveControllerNode]:
    """The two nodes :func:`make_nodes` built, with their types."""
    plant_node, controller = nodes
    assert isinstance(plant_node, bridge.TestbedBridgeNode | node.StructureSimNode)
    assert isinstance(controller, ActiveControllerNode)
    return plant_node, controller


def _close(nodes: list[Node]) -> None:
    """The plant first (its hot-path thread stops: no sample reaches the controller afterwards), then the
    controller's summary."""
    plant_node, controller = _plant_and_controller(nodes)
    if isinstance(plant_node, bridge.TestbedBridgeNode):
        bridge.close_at_exit(plant_node)
    else:
        node.close_at_exit(plant_node)
    controller.write_summary()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``hybrid-control-host``; see the module docstring."""
    argv = list(sys.argv if args is None else ["hybrid-control-host", *args])
    ap = argparse.ArgumentParser(prog="hybrid-control-host", description=__doc__.split("\n\n")[0])
    ap.add_argument("--plant", choices=PLANTS, required=True, help="the plant interface composed with the controller")
    ap.add_argument("--lifecycle", choices=LIFECYCLE_MODES, default="auto",
                    help="auto: configure and arm both nodes at start; managed: leave them unconfigured for a "
                         "manager (the launcher, ros2 lifecycle set) on their ~/change_state services")
    opts = ap.parse_args(remove_ros_args(argv)[1:])
    plant, lifecycle = opts.plant, opts.lifecycle
    # the GIL hand-off interval (Python's default is 5 ms): the hot path gets the interpreter back within it when
    # another thread holds it
    sys.setswitchinterval(HOT_PATH_SWITCH_INTERVAL_S)
    return run_nodes(lambda: make_nodes(plant, lifecycle), "hybrid-control-host", argv,
                     startup_errors=(StartupError, ModelError, ChannelMapError, GroundMotionError, ValueError,
                                     OSError),
                     done=lambda nodes: _plant_and_controller(nodes)[0].exit_requested,
                     linger_s=0.3, on_close=_close,  # the last reliable messages (the final realtime status)
                     events_executor=lambda nodes: _plant_and_controller(nodes)[0].use_events_executor)


if __name__ == "__main__":
    sys.exit(main())
