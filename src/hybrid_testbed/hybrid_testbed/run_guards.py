"""The launcher's guards of a run (issue 18): it is alone in its domain and namespace, and its recording is complete.

* :class:`OtherTestbedWatch`: another testbed in the same ``ROS_DOMAIN_ID`` and namespace (its commands, services
  and design pushes would cross this run's) refuses the start, naming it by its run id.
* :func:`wait_recording` / :func:`check_recording`: with ``--record`` (every contract topic,
  ``hybrid_testbed.mcap_writer.DEFAULT_RECORD_TOPICS``), the MCAP file holds every message the plant counted on its
  topics and every status message its publisher counted (``structure/realtime_status``: the plant's summary
  ``realtime_status_published``; ``controller/status``: the controller's ``status_published``), the recorder's
  summary says no message of any recorded topic was lost (publication sequence numbers without a gap, none before
  the recorder matched the writer: ``hybrid_testbed.record_accounting``) and the finished file holds, per topic,
  what the recorder says it received.  A shortfall is a failure of the run (exit 1).
* :func:`wait_bridge_end`: ``--plant bridge`` ends like a sim run: the bridge ends the run by itself once the fake DAQ,
  done, is silent (its final ``structure/realtime_status`` recorded, its summary written), not by the launcher's stop.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from hybrid_common import contract

from . import facts as run_facts
from .children import ChildFailed, wait_exit
from .graph import OBSERVER_NAME, TESTBED_NODES, other_testbed, spin_once
from .mcap_reader import read_messages, wait_for_messages
from .message_definitions import RecordingError

if TYPE_CHECKING:
    from .run import TestbedRun


def own_nodes(run: TestbedRun) -> dict[str, int]:
    """The run's testbed nodes (name -> how many this launcher started; the observer counts itself)."""
    own = {OBSERVER_NAME: 1, run.plant_node: 1, contract.NODE_CONTROLLER: 1}
    if run.children.design_node is not None:
        own[contract.NODE_DESIGN] = 1
    return own


def own_nodes_missing(run: TestbedRun) -> str:
    """The nodes of :func:`own_nodes` of which the graph shows fewer in the run's namespace than the run started
    (``/name``, comma-separated; empty when all are visible; another testbed's of the same name count too: nothing
    tells them apart)."""
    obs = run._observer()
    names = [n for n, ns in obs.get_node_names_and_namespaces() if ns == obs.get_namespace()]
    return ", ".join(contract.resolve(run.cfg.namespace, n) for n, k in own_nodes(run).items() if names.count(n) < k)


def own_nodes_visible(run: TestbedRun) -> bool:
    """Whether the graph shows (at least) as many nodes of each name of :func:`own_nodes` as the run started."""
    return not own_nodes_missing(run)


def _testbed_nodes_in_graph(run: TestbedRun) -> str:
    """The testbed nodes in the run's namespace, ``/name`` (``x2`` when there are two)."""
    obs = run._observer()
    names = sorted(n for n, ns in obs.get_node_names_and_namespaces()
                   if ns == obs.get_namespace() and n in TESTBED_NODES)
    return ", ".join(contract.resolve(run.cfg.namespace, n) + (f" x{names.count(n)}" if names.count(n) > 1 else "")
                     for n in sorted(set(names)))


class OtherTestbedWatch:
    """Evidence, while this run starts, of another testbed in its domain and namespace (its commands, services and
    design pushes would cross this run's): more testbed nodes of a name than this run started
    (:func:`hybrid_testbed.graph.other_testbed`); a controller status, a push status or (before this run's plant
    is configured) a ``structure/response`` or ``controller/floor_forces`` message of another run.  Nothing of this
    run publishes before it is configured, and a status carries its run's id (``contract.RUN_ID_KEY``)."""

    def __init__(self, run: TestbedRun) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.run = run
        self.run_ids: set[str] = set()
        self.sub: Any = run._observer().create_subscription(DiagnosticArray, contract.CONTROLLER_STATUS,
                                                            self._on_status, contract.qos())

    def _on_status(self, msg: Any) -> None:
        self.run_ids.update(kv.value for st in msg.status for kv in st.values if kv.key == contract.RUN_ID_KEY)

    def other_runs(self) -> list[str]:
        """The ids of other runs seen (controller status, push status)."""
        obs = self.run._observer()
        ids = self.run_ids | {str((obs.push_status or {}).get(contract.RUN_ID_KEY, ""))}
        return sorted(i for i in ids if i and i != self.run.run_id)

    def evidence(self, configured: bool) -> str:
        """What shows another testbed ('' = nothing); ``configured``: this run's nodes are (they publish then)."""
        obs = self.run._observer()
        other = other_testbed(obs, own_nodes(self.run))
        if other:
            return f"more {', '.join(other)} than this launcher started"
        if self.other_runs():
            return "the status of another run"
        if not configured and (obs.response or obs.floor_forces):
            return "structure/response or controller/floor_forces messages before this run's nodes were configured"
        return ""

    def check(self, deadline: float, configured: bool = False, wait_s: float = 2.5) -> None:
        """Raise :class:`ChildFailed` naming the other testbed if there is evidence of one; first spins (at most
        ``wait_s`` s, never past ``deadline``) for the other run's id (its controller's status comes at 1 Hz)."""
        why = self.evidence(configured)
        if not why:
            return
        run = self.run
        assert run.executor is not None  # made with the observer
        end = min(deadline, time.monotonic() + wait_s)
        while not self.other_runs() and time.monotonic() < end:
            spin_once(run.executor, 0.05)
        which = f"run {', '.join(self.other_runs())}" if self.other_runs() else "its run id not seen"
        self.close()
        raise ChildFailed(
            f"start-up refused: another testbed runs in namespace '/{run.cfg.namespace}' of ROS_DOMAIN_ID "
            f"{run.env.get('ROS_DOMAIN_ID', '0')} ({which}; {why}; testbed nodes in the graph: "
            f"{_testbed_nodes_in_graph(run)}); stop it, or run this one in another namespace (--namespace) or domain")

    def close(self) -> None:
        if self.sub is not None:
            self.run._observer().destroy_subscription(self.sub)
            self.sub = None


#: Recorded topics whose publishers exist from the configure transition on in every run (the launcher waits until
#: hybrid-record subscribes each and a publisher is in the graph: published before the recorder matched, a message
#: would be lost to the recording).
RECORD_WAIT_TOPICS: tuple[str, ...] = (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION,
                                       contract.COMMAND, contract.FLOOR_FORCES, contract.TENDON_TENSION,
                                       contract.SHADOW_COMMAND, contract.CONTROLLER_STATUS, contract.REALTIME_STATUS)


def record_wait_topics(run: TestbedRun) -> tuple[str, ...]:
    """The recorded topics (relative) the launcher waits for before the run starts (:data:`RECORD_WAIT_TOPICS`, and
    ``controller/passive_forces`` with passive emulation).  The latched ones are not waited for: a transient-local
    subscription gets their last value whenever it matches."""
    return RECORD_WAIT_TOPICS + ((contract.PASSIVE_FORCES,) if run.cfg.passive == "emulated" else ())


def status_expected(run: TestbedRun) -> dict[str, int]:
    """The status messages the publishers counted (their summary files, written at exit: hybrid-record is stopped
    last): ``structure/realtime_status`` (the plant interface's ``realtime_status_published``: the sim's, or the
    bridge's with a bridge plant) and ``controller/status`` (the controller's ``status_published``); a count the
    summary does not give is left out."""
    obs = run._observer()
    sources = ((contract.REALTIME_STATUS, run.plant_node, "realtime_status_published"),
               (contract.CONTROLLER_STATUS, contract.NODE_CONTROLLER, "status_published"))
    out = {}
    for topic, node, key in sources:
        value = (run_facts.read_json(run.out_file(node, "summary")) or {}).get(key)
        if isinstance(value, int) and not isinstance(value, bool):
            out[obs.topic(topic)] = value
    return out


def record_expected(run: TestbedRun) -> dict[str, int]:
    """Messages hybrid-record must hold before it is stopped: every sample the plant took on ``structure/sensors``,
    every command it accepted on ``actuators/command`` and (the sim) every due ``structure/response`` and
    ``structure/ground_acceleration`` (its summary file, written when the record ended), else what the observer
    received on ``structure/response``; and every status message counted by its publisher (:func:`status_expected`)."""
    return {**_samples_expected(run), **status_expected(run)}


def _samples_expected(run: TestbedRun) -> dict[str, int]:
    """The sample-indexed part of :func:`record_expected`."""
    obs = run._observer()
    if run.composed:  # structure/sensors and actuators/command are published at the monitoring rate
        return {obs.topic(contract.RESPONSE): len(obs.response)}
    summary = run_facts.read_json(run.out_file(run.plant_source, "summary"))
    counts = run_facts.bridge_facts(summary, run_facts.read_json(run.out_file(contract.NODE_BRIDGE, "summary"))) \
        if run.bridge_mode else run_facts.sim_facts(summary)
    if "sim_samples" not in counts:
        return {obs.topic(contract.RESPONSE): len(obs.response)}
    out = {obs.topic(contract.SENSORS): counts["sim_samples"]}
    if "commands_accepted" in counts:
        out[obs.topic(contract.COMMAND)] = counts["commands_accepted"]
    if not run.bridge_mode:  # the sim's monitoring topics: one per due sample (contract.monitor_due)
        every = contract.monitor_every(run.cfg.effective_monitor_rate(), run.cfg.sample_rate)
        for topic in (contract.RESPONSE, contract.GROUND_ACCELERATION):
            out[obs.topic(topic)] = sum(1 for k in range(counts["sim_samples"])
                                        if contract.monitor_due(k, every, topic))
    return out


def _topic_counts(path: str, topics: list[str]) -> dict[str, int]:
    """Messages per topic in the MCAP file ``path`` (flushed part of an unfinished one too); ``{}`` if unreadable."""
    try:
        msgs = read_messages(path, topics, decode=False).messages
    except (RecordingError, OSError, ValueError):
        return {}
    got = dict.fromkeys(topics, 0)
    for m in msgs:
        got[m.topic] += 1
    return got


def wait_recording(run: TestbedRun, timeout: float = 15.0) -> None:
    """Before hybrid-record is stopped: poll its (flushed, still unfinished) MCAP file until it holds the messages
    of :func:`record_expected` (it may lag behind the run), at most ``timeout`` s; a shortfall is a failure."""
    path, recorder = run.cfg.record, run.children.recorder
    assert recorder is not None  # called only for a recorded run
    short = wait_for_messages(path, record_expected(run), lambda: recorder.poll() is None, timeout)
    if short:
        run.failures.append(f"hybrid-record has {short} messages in {path} when stopped: the recording is "
                            f"incomplete")


def check_recording(run: TestbedRun) -> None:
    """After hybrid-record stopped: its summary file must say that no message of any recorded topic was lost (no
    gap in the publication sequence numbers, none before it matched a publisher, everything written), and the file
    must hold, per topic, the messages the summary says were received."""
    path = run.out_file(contract.NODE_RECORDER, "summary")
    summary = run_facts.read_json(path)
    if summary is None:
        run.failures.append(f"hybrid_record wrote no summary file {path}: the recording is not verified")
        return
    topics = summary.get("topics", {})
    lost = {t: c.get("lost", 0) for t, c in topics.items() if c.get("lost", 0)}
    if summary.get("lost", 0) or summary.get("error"):
        run.failures.append(f"the recording {run.cfg.record} is incomplete: {summary.get('lost', 0)} messages "
                            f"lost {lost or ''} {summary.get('error', '')} (hybrid_record summary {path})")
        return
    got = _topic_counts(run.cfg.record, list(topics))
    short = {t: f"{got.get(t, 0)} of {c.get('received', 0)}" for t, c in topics.items()
             if got.get(t, 0) != c.get("received", 0)}
    if short:
        run.failures.append(f"the recording {run.cfg.record} does not hold what hybrid_record received: {short}")


def wait_bridge_end(run: TestbedRun) -> None:
    """``--plant bridge``: the fake DAQ ended its record; the bridge (or the control host) ends the run by itself
    once the DAQ is silent for ``daq_end_gap`` (its final ``structure/realtime_status``, its summary, exit 0), as
    the sim does at the end of its record.  Not within ``lockstep_timeout + daq_end_gap + 10`` s: it is stopped with
    SIGINT later (its summary complete, its final status missing), and the launcher says so."""
    bridge, cfg = run.children.plant[-1], run.cfg

    def turn() -> None:
        spin_once(run.executor, 0.05)
        run.check_children("end")
    wait_exit(bridge, cfg.lockstep_timeout + cfg.daq_end_gap + 10.0, turn)
    if bridge.poll() is None:
        run.log(f"warning: {bridge.name} did not end the run by itself {cfg.daq_end_gap:g} s after the DAQ's last "
                "frame; stopping it")
    elif bridge.poll() != 0:
        run.failures.append(f"{bridge.name} exited with code {bridge.poll()}:\n{bridge.tail()}")


def start_gate_params(composed: bool, record: bool, live: bool = False) -> dict[str, int | str]:
    """The plant's start parameters: ``wait_for_subscribers``, the subscribers on ``structure/sensors`` before it
    starts (the controller, not when composed: it is called in-process; the launcher's start gate; hybrid-record
    with ``record`` and hybrid-live with ``live``, which subscribe ``structure/sensors`` too), and ``start_gate``,
    the launcher's observer: among them its gate, opened once the nodes are armed, so that a recorder or a live
    feed started by hand cannot start the run early."""
    return {"wait_for_subscribers": (1 if composed else 2) + (1 if record else 0) + (1 if live else 0),
            "start_gate": OBSERVER_NAME}
