"""One testbed run: start the children, configure them, wait for the graph, arm, open the start gate, follow the
run, stop everything.

The plant interface and the controller are lifecycle nodes (``hybrid_common.lifecycle``), started unconfigured
(``autostart:=false``; the control host with ``--lifecycle managed``) and driven through their standard services:
configure both (a failure names the node; its log has the reason), then arm (activate the controller, then the
plant).  ``arm: auto`` arms before the start gate opens, so the first sample is answered armed (lock-step runs
are unchanged); ``arm: manual`` opens the gate first (sensors stream, the controller in shadow: a dry run) and
arms when the operator says so: Enter at the prompt on a TTY, or ``ros2 service call /<ns>/hybrid_testbed_recorder/arm
std_srvs/srv/Trigger`` (:data:`hybrid_testbed.graph.ARM_SERVICE`).

:func:`run_testbed` returns a :class:`RunResult`; a stop signal (SIGINT, SIGTERM, SIGHUP) while the nodes run only
sets a flag (:mod:`hybrid_testbed.graph`), and the run is then cleaned up and marked ``interrupted``.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
import yaml
from hybrid_common.arming import DISARM_RAMP_DEFAULT_S
from hybrid_common.design_io import Design
from hybrid_common.errors import Interrupted
from hybrid_common.lifecycle import ACTIVATE, CONFIGURE, DEACTIVATE, LifecycleClient, LifecycleError
from hybrid_common.ros_runtime import clean_stale_shm
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from structure_sim.pretest import channel_map_check

from hybrid_common import contract

from . import facts as run_facts
from . import run_guards, run_results
from . import testbed_summary as tsum
from .affinity import CpuLatencyRequest, plan_affinity
from .affinity import apply as apply_affinity
from .children import Child, ChildFailed, fake_daq_argv, find_exe, free_udp_ports, installed_p, live_argv, ros_argv
from .graph import Observer, clear_stop, graph_ready, request_stop, spin_for, spin_once, wait_operator, wait_pretest
from .run_guards import (
    OtherTestbedWatch,
    check_recording,
    start_gate_params,
    wait_bridge_end,
    wait_recording,
)
from .testbed_config import TestbedConfig

NODE_SIM = contract.NODE_SIM
NODE_BRIDGE = contract.NODE_BRIDGE
NODE_CTRL = contract.NODE_CONTROLLER
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@dataclass
class RunResult:
    """What a run left: the recorded hybrid run, wall time (s), exit codes, failures and the plant's facts."""

    recorded: tsum.RecordedRun | None
    wall_s: float
    exit_codes: dict[str, int | None]
    failures: list[str]
    interrupted: bool
    facts: dict[str, Any]
    recording: str = ""  # the MCAP file written by hybrid-record ('' = none)
    signum: int = 0  # the stop signal of an interrupted run
    cpu_affinity: dict[str, Any] = field(default_factory=dict)  # affinity.AffinityPlan.to_dict()
    started: bool = False  # the start gate was opened (the plant ran)
    pretest: dict[str, Any] = field(default_factory=dict)  # DAQ mode: facts.PRETEST_SUMMARY_KEYS


@dataclass
class _Executables:
    """Paths of the console scripts a run starts (None: not installed / not used)."""

    controller: str
    plant: dict[str, str]
    design: str | None
    record: str | None
    host: str | None = None  # hybrid-control-host, when composed


@dataclass
class _Children:
    """The child processes of a run, by role (``all`` in start order)."""

    all: list[Child] = field(default_factory=list)
    plant: list[Child] = field(default_factory=list)  # [sim] or [fake_daq, bridge]; composed [host] / [fake_daq, host]
    source: Child | None = None  # the child that ends the record (sim / fake DAQ)
    ctrl: Child | None = None  # composed: the control host (also in ``plant``)
    design_node: Child | None = None  # hybrid-design-node
    recorder: Child | None = None  # hybrid-record
    live: Child | None = None  # hybrid-live


def _find_executables(cfg: TestbedConfig, use_design_node: str) -> _Executables:
    composed = cfg.effective_composition()
    ctrl_name = "hybrid-control-host" if composed else "active-controller"
    ctrl = find_exe(ctrl_name)
    names: tuple[str, ...] = ("fake-daq", "testbed-bridge") if cfg.plant == "bridge" else ("structure-sim",)
    if composed:
        names = ("fake-daq",) if cfg.plant == "bridge" else ()
    if cfg.plant == "daq":  # a DAQ the launcher does not start
        names = ()
    found = {name: find_exe(name) for name in names}
    plant = {name: exe for name, exe in found.items() if exe}
    missing = [name for name in names if name not in plant] + ([] if ctrl else [ctrl_name])
    if missing or not ctrl:
        raise ChildFailed(f"console scripts {' / '.join(missing)} not found (pip install -e src/...)")
    design = find_exe("hybrid-design-node") if use_design_node != "off" else None
    if use_design_node == "on" and not design:
        raise ChildFailed("--design-node on: console script hybrid-design-node not found")
    record = None
    if cfg.record:
        record = find_exe("hybrid-record")
        if not record:
            raise ChildFailed("--record: console script hybrid-record not found (pip install -e src/hybrid_testbed)")
    return _Executables(ctrl, plant, design, record, ctrl if composed else None)


#: Discovery time (s) before the launcher trusts that the graph shows every testbed already running in its domain
#: and namespace, and the 1 Hz controller status of a running one had two chances to arrive (its children start
#: meanwhile, which takes longer: no cost to a run).
DISCOVERY_WINDOW_S = 3.0


class TestbedRun:
    """The state of one run; :meth:`run` does it all."""

    __test__ = False  # not a pytest test class

    def __init__(self, cfg: TestbedConfig, design_path: Path, design: Design, n_samples: int, env: dict[str, str],
                 workdir: Path, log: Callable[[str], None] = print, use_design_node: str = "auto",
                 progress: bool = True, design_pga: float = 0.0) -> None:
        """``design_pga``: the run's ground-motion PGA (model units), the controller's ``plausibility_pga`` (0: the
        controller's default)."""
        self.cfg, self.design_path, self.design, self.n_samples = cfg, design_path, design, n_samples
        self.design_pga = float(design_pga)
        self.env, self.workdir, self.log, self.progress = env, workdir, log, progress
        self.use_design_node = use_design_node
        self.run_id = contract.new_run_id()  # every node of the run gets it (docs/topic_contract.md)
        self.log_dir = workdir / "logs"
        self.daq_mode = cfg.plant == "daq"  # the bridge against a DAQ the launcher does not start
        self.bridge_mode = cfg.plant in ("bridge", "daq")  # testbed_bridge is the plant node
        self.pretest: dict[str, Any] = {}
        self.composed = cfg.effective_composition()  # plant interface + controller in hybrid-control-host
        self.plant_node = NODE_BRIDGE if self.bridge_mode else NODE_SIM
        # the recorded topics the launcher waits for (relative, in the testbed's namespace): those this run publishes
        self.record_topics: tuple[str, ...] = run_guards.record_wait_topics(self) if cfg.record else ()
        self.children = _Children()
        self.lc_plant: LifecycleClient | None = None  # the plant interface's and the controller's lifecycle
        self.lc_ctrl: LifecycleClient | None = None
        self.armed = False
        self.failures: list[str] = []
        self.interrupted = False
        self.signum = 0
        self.recorder_lost = False
        self.observer: Observer | None = None
        self.ros_started = False
        self.t_ros = 0.0  # when the observer joined the graph
        self.other_watch: OtherTestbedWatch | None = None
        self.executor: SingleThreadedExecutor | None = None
        self.t_start = time.monotonic()
        self.t_run: float | None = None
        self.affinity = plan_affinity(cfg.cpu_affinity)
        self.affinity.realtime_priority = cfg.effective_realtime_priority()
        # with real-time scheduling, idle cores must not halt either (held from the start gate to the stop)
        self.cpu_latency = CpuLatencyRequest(0) if self.affinity.realtime_priority > 0 else None

    # -- children ------------------------------------------------------------------------------

    def _child(self, name: str, exe: str, params: dict[str, Any], argv: list[str] | None = None) -> Child:
        if argv is None:  # a node: it gets the run id (the fake DAQ and the control host take argv)
            params = {**params, contract.RUN_ID_KEY: self.run_id}
        return Child(name, exe, params, self.env, self.log_dir, argv=argv, namespace=self.cfg.namespace)

    @property
    def clock_is_daqs(self) -> bool:
        """The bridge stamps its samples with the DAQ's sample time (``clock: sim``), not the wall clock."""
        return self.bridge_mode and not self.daq_mode and self.sim_clock

    @property
    def sim_clock(self) -> bool:
        """The nodes run on the simulation clock (lock-step, or a free-running sim off real time)."""
        return self.cfg.lockstep or self.cfg.real_time_factor != 1.0

    def _gate(self) -> dict[str, Any]:
        return start_gate_params(self.composed, bool(self.cfg.record), bool(self.cfg.live))

    def _start_bridge_plant(self, executables: _Executables) -> None:
        cfg = self.cfg
        model_path = self.log_dir / "fake_daq_model.yaml"
        model_path.write_text(yaml.safe_dump(self.design.model.to_dict(), sort_keys=False))
        bridge_port, daq_port = free_udp_ports(2)
        params: dict[str, Any] = {
            "design_file": str(self.design_path), "sample_rate": float(cfg.sample_rate),
            "listen_host": "127.0.0.1", "listen_port": bridge_port, "daq_host": "127.0.0.1",
            "daq_port": daq_port, **self._gate(), "clock": "sim" if self.sim_clock else "wall",
            "lockstep": bool(cfg.lockstep), "summary_file": str(self.out_file(NODE_BRIDGE, "summary")),
            "monitor_rate": cfg.effective_monitor_rate(), "record_file": str(self.out_file(NODE_BRIDGE, "record")),
            "autostart": False, "daq_key_file": cfg.daq_key_file,
            "end_gap_s": cfg.daq_end_gap}  # the fake DAQ ends its record: the bridge ends the run (follow_run)
        if cfg.lockstep:  # a lock-step DAQ is silent while it waits: stale only after a lock-step timeout
            params["stale_periods"] = max(5.0, float(cfg.lockstep_timeout) * float(cfg.sample_rate))
        bridge = (self._start_host(executables, "bridge", NODE_BRIDGE, params) if self.composed
                  else self._child(NODE_BRIDGE, executables.plant["testbed-bridge"], params))
        daq = self._child("fake_daq", executables.plant["fake-daq"], {},
                          argv=fake_daq_argv(cfg, self.design, model_path, daq_port, bridge_port)
                          + ["--summary-file", str(self.out_file("fake_daq", "summary")),
                             "--record-file", str(self.out_file("fake_daq", "record"))])
        self.children.plant, self.children.source = [daq, bridge], daq  # the fake DAQ is stopped after the bridge

    def _start_daq_plant(self, executables: _Executables) -> None:
        """DAQ mode: the control host's bridge at the DAQ's address, with the pre-test checks and the tare; the run
        ends when the bridge says so (``run_s`` = the config's duration, ``end_gap_s``)."""
        cfg = self.cfg
        params: dict[str, Any] = {
            "design_file": str(self.design_path), "sample_rate": float(cfg.sample_rate),
            "listen_host": cfg.listen_host, "listen_port": cfg.listen_port, "daq_host": cfg.daq_host,
            "daq_port": cfg.daq_port, "allow_remote": cfg.allow_remote, "channel_map": cfg.channel_map,
            **self._gate(), "clock": "wall",
            "summary_file": str(self.out_file(NODE_BRIDGE, "summary")), "monitor_rate": cfg.effective_monitor_rate(),
            "record_file": str(self.out_file(NODE_BRIDGE, "record")), "pretest": True, "check_s": cfg.check_s,
            "tare_s": cfg.tare_s, "tare_limit_position": cfg.tare_limit_position,
            "tare_limit_velocity": cfg.tare_limit_velocity, "tare_limit_acceleration": cfg.tare_limit_acceleration,
            "run_s": float(cfg.ground_motion.get("duration", 0.0) or 0.0), "end_gap_s": cfg.daq_end_gap,
            "daq_key_file": cfg.daq_key_file}
        host = self._start_host(executables, "bridge", NODE_BRIDGE, params)
        self.children.plant, self.children.source = [host], host  # the host exits when the bridge ends the run

    def _start_sim_plant(self, executables: _Executables) -> None:
        cfg = self.cfg
        params: dict[str, Any] = {"design_file": str(self.design_path), "sample_rate": float(cfg.sample_rate),
                                  **cfg.sim_ground_params(), "exit_on_end": True,
                                  **self._gate(), "wait_timeout": 3600.0,
                                  "summary_file": str(self.out_file(NODE_SIM, "summary")),
                                  "record_file": str(self.out_file(NODE_SIM, "record")),
                                  "monitor_rate": cfg.effective_monitor_rate(), "autostart": False}
        if cfg.evaluation_model:
            params["evaluation_model"] = cfg.evaluation_model
        if cfg.passive == "emulated":  # a bare building: the controller emulates the devices
            params.update({f"p.{n}": float(v) for n, v in
                           self.design.model.p_to_dict(installed_p(cfg, self.design)).items()})
        if cfg.lockstep:
            params.update(lockstep=True, lockstep_timeout=float(cfg.lockstep_timeout), clock="sim")
        elif cfg.real_time_factor != 1.0:
            params.update(clock="sim", real_time_factor=float(cfg.real_time_factor))
        sim = (self._start_host(executables, "sim", NODE_SIM, params) if self.composed
               else self._child(NODE_SIM, executables.plant["structure-sim"], params))
        self.children.plant, self.children.source = [sim], sim

    def _start_host(self, executables: _Executables, plant: str, plant_node: str,
                    plant_params: dict[str, Any]) -> Child:
        """``hybrid-control-host --plant PLANT``: the plant interface and the controller in one process, their
        parameters in one file with a section per node (fully qualified names in the testbed's namespace)."""
        ns = self.cfg.namespace
        sections = {contract.resolve(ns, plant_node): {"ros__parameters": {**plant_params,
                                                                           contract.RUN_ID_KEY: self.run_id}},
                    contract.resolve(ns, NODE_CTRL): {"ros__parameters": self._controller_params()}}
        path = self.log_dir / "control_host.params.yaml"
        path.write_text(yaml.safe_dump(sections, sort_keys=False))
        host = executables.host
        assert host is not None  # _find_executables sets it for a composed run
        argv = ["--plant", plant, "--lifecycle", "managed", *ros_argv(host, {}, ns)[1:], "--params-file", str(path)]
        self.children.ctrl = self._child("control_host", host, {}, argv=argv)
        return self.children.ctrl

    def _start_controller(self, executables: _Executables) -> None:
        if self.composed:
            return  # in the control host, started with the plant
        self.children.ctrl = self._child("active_controller", executables.controller, self._controller_params())
        self.children.all.append(self.children.ctrl)

    def _controller_params(self) -> dict[str, Any]:
        params: dict[str, Any] = {"design_file": str(self.design_path), "sample_rate": float(self.cfg.sample_rate),
                                  "discretisation": self.cfg.discretisation,
                                  "summary_file": str(self.out_file(NODE_CTRL, "summary")),
                                  "monitor_rate": self.cfg.effective_monitor_rate(), "autostart": False,
                                  contract.RUN_ID_KEY: self.run_id}
        if self.cfg.passive == "emulated":
            params["passive_emulation"] = True
        if self.design_pga > 0:  # the plausibility limits are a small multiple of the response at the run's PGA
            params["plausibility_pga"] = self.design_pga
        if self.sim_clock:
            params["use_sim_time"] = True  # staleness is judged on the simulation clock
        if self.cfg.evaluation_model:  # a K its actuators and delay make unstable is refused
            params["evaluation_model"] = self.cfg.evaluation_model
        return params

    def _start_design_node(self, executables: _Executables) -> None:
        if not executables.design:
            return
        ns = self.cfg.namespace
        # the push targets in the testbed's namespace; with the bridge there is no structure_sim: the fake DAQ has
        # the design's p already
        params: dict[str, Any] = {"design_file": str(self.design_path),
                                  "push_to_sim": "" if self.bridge_mode or self.cfg.passive == "emulated"
                                  else contract.resolve(ns, NODE_SIM),
                                  "push_to_controller": contract.resolve(ns, NODE_CTRL), "autostart": False}
        self.children.design_node = self._child("hybrid_design_node", executables.design, params)
        self.children.all.append(self.children.design_node)

    def start_children(self) -> None:
        """hybrid-record (stopped last, so started first), the plant, the controller, the design node."""
        executables = _find_executables(self.cfg, self.use_design_node)
        if self.cfg.record:
            assert executables.record is not None  # _find_executables raises when hybrid-record is missing
            self.children.recorder = self._child("hybrid_record", executables.record,  # its default queue_depth
                                                 {"output": self.cfg.record, "summary_file": str(
                                                     self.out_file(contract.NODE_RECORDER, "summary"))})
            self.children.all.append(self.children.recorder)
        if self.cfg.live:  # hybrid-live (docs/live.md): its own process, subscribing over DDS like any observer
            exe, argv, addr = live_argv(self.cfg)
            self.children.live = self._child("hybrid_live", exe, {}, argv=argv)
            self.children.all.append(self.children.live)
            self.log(f"live feed {addr['feed']} ({addr['subprotocol']}), page {addr['page']} (docs/live.md)")
        start = (self._start_daq_plant if self.daq_mode else self._start_bridge_plant if self.bridge_mode
                 else self._start_sim_plant)
        start(executables)
        self.children.all += self.children.plant
        self._start_controller(executables)
        self._start_design_node(executables)
        self.pin_hot_path()
        design_node = self.children.design_node
        started = ", ".join(f"{c.args[0].rsplit('/', 1)[-1]} (pid {c.pid})" for c in self.children.all
                            if c is not design_node)
        self.log(f"started {started}"
                 + (f", hybrid-design-node (pid {design_node.pid})" if design_node
                    else " (no hybrid-design-node installed: p and K from the design file)")
                 + f"; plant {self.cfg.plant}; run {self.run_id}"
                 + (f"; namespace /{self.cfg.namespace}" if self.cfg.namespace else "") + f"; logs in {self.log_dir}")

    def pin_hot_path(self, realtime: bool = False) -> None:
        """The plant's processes on the plant's core, the controller on its own (:mod:`hybrid_testbed.affinity`);
        with ``realtime`` (once the graph is ready: real-time threads would starve the start-up) also their
        ``SCHED_FIFO`` priority when requested."""
        ctrl = self.children.ctrl
        assert ctrl is not None  # started with (composed) or after the plant
        apply_affinity(self.affinity, [c.pid for c in self.children.plant if c is not ctrl], [ctrl.pid],
                       realtime=realtime)
        if realtime and self.cpu_latency is not None:
            self.cpu_latency.open()
            self.affinity.cpu_latency = self.cpu_latency.to_dict()

    def check_children(self, phase: str) -> None:
        """Raise :class:`ChildFailed` for a child that exited when it should not have (``phase``: start-up/run);
        a recorder lost during the run is a failure of the recording only."""
        k = self.children
        for c in list(k.all):
            rc = c.poll()
            if rc is None or (c is k.source and phase in ("run", "end")) or (c is k.design_node and rc == 0) \
                    or (phase == "end" and c in k.plant):  # the plant ends the run by itself (the bridge)
                continue
            if c is k.recorder and phase in ("run", "end"):
                if not self.recorder_lost:  # the run goes on; the recording ends there (the file stays readable)
                    self.recorder_lost = True
                    self.failures.append(f"hybrid_record exited with code {rc} during the run: the recording "
                                         f"{self.cfg.record} ends there:\n{c.tail()}")
                    self.log(f"warning: hybrid-record exited with code {rc}; the run continues without it")
                continue
            if c is k.live and phase in ("run", "end"):  # watching ends there, the test goes on
                k.all.remove(c)
                self.log(f"warning: hybrid-live exited with code {rc}; the run continues without the live feed")
                continue
            raise ChildFailed(f"{c.name} exited with code {rc} during {phase}:\n{c.tail()}")

    # -- start-up ------------------------------------------------------------------------------

    def _observer(self) -> Observer:
        """The observer node (made by :meth:`start_ros`)."""
        assert self.observer is not None, "start_ros makes the observer"
        return self.observer

    def start_ros(self) -> None:
        """rclpy (no signal handlers of its own), the observer and its executor."""
        self.ros_started = True
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.observer = Observer(self.cfg.namespace)
        self.t_ros = time.monotonic()
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.observer)

    def refuse_other_testbed(self, deadline: float, window: float = DISCOVERY_WINDOW_S) -> None:
        """Before any node is configured: spin until this launcher's nodes are in the graph (else :class:`ChildFailed`
        at ``deadline``) and ``window`` s have passed since the observer joined (discovery shows what ran before), and
        :class:`ChildFailed` if another testbed runs in the domain and namespace (``run_guards.OtherTestbedWatch``)."""
        self.other_watch = OtherTestbedWatch(self)
        while (now := time.monotonic()) < deadline or now - self.t_ros < window:
            spin_once(self.executor, 0.05)
            self.check_children("start-up")
            self.other_watch.check(deadline)
            if time.monotonic() - self.t_ros >= window and run_guards.own_nodes_visible(self):
                return
        raise ChildFailed(f"start-up: not in the graph after {self.cfg.startup_timeout:g} s: "
                          f"{run_guards.own_nodes_missing(self)}")

    def wait_graph(self, deadline: float) -> None:
        """Spin until every endpoint of the run is in the graph."""
        obs = self._observer()
        while True:
            spin_once(self.executor, 0.05)
            self.check_children("start-up")
            ok, missing = graph_ready(obs, plant_node=self.plant_node, record_topics=self.record_topics,
                                      composed=self.composed, live=bool(self.cfg.live))
            if self.other_watch is not None:  # again, now that every node of this run is in the graph
                self.other_watch.check(deadline, configured=True)
            if ok:
                if self.other_watch is not None:
                    self.other_watch.close()
                return
            if time.monotonic() > deadline:
                raise ChildFailed(f"start-up: not ready after {self.cfg.startup_timeout:g} s, missing: {missing}")

    def wait_design_node(self, deadline: float) -> None:
        """With a design node: wait until its latched push status (``hybrid_design/push_status``) reports both
        start-up pushes (p to the sim, K to the controller) accepted, so that they land before the first sample (a K
        switch mid-run would change the trajectory) and the controller's status the switch made (``switch``: composed,
        it answers "accepted, switching" and prepares it after the answer).  Bridge plant: only the K push."""
        design_node, obs = self.children.design_node, self._observer()
        push_p = not (self.bridge_mode or self.cfg.passive == "emulated")
        assert design_node is not None  # called only when one was started
        while time.monotonic() < deadline:
            spin_once(self.executor, 0.05)
            if design_node.poll() not in (None, 0):
                raise ChildFailed(f"hybrid_design_node exited with code {design_node.poll()}:\n{design_node.tail()}")
            bad, done = run_facts.push_outcome(obs.push_status, self.design.design_id, push_p)
            if bad:
                raise ChildFailed(f"hybrid_design_node: {bad}")
            if done:  # accepted; then the controller's status says when its switch is made (or refused)
                switch = obs.controller_switch
                if switch.get("switch_design_id") != self.design.design_id or switch.get("switch") == "preparing":
                    continue
                if switch.get("switch") != "switched":
                    raise ChildFailed(f"{NODE_CTRL}: the switch to design {self.design.design_id} was refused: "
                                      f"{switch.get('switch_reason', '')}")
                self.log("design node pushed " + ("p to the sim and " if push_p else "")
                         + "K to the controller (accepted, running)")
                return
        raise ChildFailed(f"start-up: the design node published no push status of design {self.design.design_id} "
                          f"on {obs.topic(contract.PUSH_STATUS)}:\n{design_node.tail()}")

    # -- lifecycle -----------------------------------------------------------------------------

    def _lifecycle(self, node_name: str) -> LifecycleClient:
        return LifecycleClient(self.observer, contract.resolve(self.cfg.namespace, node_name),
                               lambda t: spin_once(self.executor, t))

    def _transition(self, client: LifecycleClient, transition: str, deadline: float) -> None:
        """One transition through the node's ``change_state`` service; a failure is a :class:`ChildFailed` with
        the log of the child that hosts the node."""
        try:
            client.change(transition, timeout_s=max(1.0, deadline - time.monotonic()))
        except LifecycleError as exc:
            self.check_children("start-up")
            host = (self.children.ctrl if client is self.lc_ctrl or (self.composed and client is self.lc_plant)
                    else self.children.plant[-1] if client is self.lc_plant else self.children.design_node)
            raise ChildFailed(f"{exc}:\n{host.tail() if host is not None else ''}") from None

    def configure_nodes(self, deadline: float) -> None:
        """Configure the plant interface, then the controller (each loads and checks the design), then the design
        node (its push lands on configured nodes)."""
        self.lc_plant, self.lc_ctrl = self._lifecycle(self.plant_node), self._lifecycle(NODE_CTRL)
        for client in (self.lc_plant, self.lc_ctrl):
            self._transition(client, CONFIGURE, deadline)
        if self.children.design_node is not None:
            self._transition(self._lifecycle(contract.NODE_DESIGN), CONFIGURE, deadline)
        self.log(f"configured {self.plant_node} and {NODE_CTRL} (inactive: zero force, controller in shadow)")

    def arm(self) -> None:
        """Activate the controller, then the plant interface: both armed."""
        deadline = time.monotonic() + self.cfg.startup_timeout
        for client in (self.lc_ctrl, self.lc_plant):
            if client is None:
                raise ChildFailed("arm: the nodes were not configured")
            self._transition(client, ACTIVATE, deadline)
        self.armed = True
        self.log(f"armed ({NODE_CTRL} and {self.plant_node} active)")

    def disarm(self) -> None:
        """A run stopped while armed: deactivate the controller (its command ramps to zero over
        ``disarm_ramp_s``, the nodes' default), wait out the ramp, then the plant interface; before the children are
        stopped.  Spins without the stop check (the stop request is why this runs); a failure is logged only."""
        executor = self.executor
        if not self.armed or self.observer is None or executor is None:
            return
        self.armed = False

        def spin(t: float) -> None:
            executor.spin_once(timeout_sec=t)

        try:
            for name in (NODE_CTRL, self.plant_node):
                LifecycleClient(self.observer, contract.resolve(self.cfg.namespace, name), spin).change(DEACTIVATE, 5.0)
                if name == NODE_CTRL:
                    end = time.monotonic() + DISARM_RAMP_DEFAULT_S
                    while time.monotonic() < end:
                        spin(0.05)
            self.log(f"disarmed: force ramped to zero over {DISARM_RAMP_DEFAULT_S:g} s")
        except Exception as exc:  # noqa: BLE001 - the children are stopped next anyway (their watchdogs zero the force)
            self.log(f"warning: disarm failed ({exc}); stopping the nodes")

    # -- the run -------------------------------------------------------------------------------

    def _run_limit(self) -> float:
        cfg = self.cfg
        if self.daq_mode:  # the DAQ's length is its own: the run phase's duration, else no limit
            run_s = float(cfg.ground_motion.get("duration", 0.0) or 0.0)
            return cfg.run_timeout or (60.0 + 3 * (cfg.check_s + cfg.tare_s) + 2 * run_s if run_s > 0 else math.inf)
        sim_dur = (self.n_samples - 1) / cfg.sample_rate
        return cfg.run_timeout or (60.0 + (sim_dur / cfg.real_time_factor if not cfg.lockstep else 0.0)
                                   + self.n_samples * 0.05)

    def follow_run(self) -> None:
        """Spin until the plant ends the record (progress every 5 s); fail after the run timeout."""
        cfg, obs, source = self.cfg, self._observer(), self.children.source
        assert source is not None  # start_children sets the plant's source child
        what = (f"running {self.n_samples} samples ({(self.n_samples - 1) / cfg.sample_rate:g} s of "
                f"{'lock-step sim' if cfg.lockstep else 'wall'} time)" if not self.daq_mode else
                f"DAQ at {cfg.daq_host}:{cfg.daq_port}: check {cfg.check_s:g} s, tare {cfg.tare_s:g} s, then the run "
                f"until the DAQ is silent for {cfg.daq_end_gap:g} s"
                + (f" or for {cfg.ground_motion['duration']:g} s" if cfg.ground_motion.get("duration") else ""))
        self.log(f"graph ready after {time.monotonic() - self.t_start:.1f} s; {what}"
                 + (f"; recording to {cfg.record}" if cfg.record else ""))
        self.t_run = time.monotonic()
        sim_dur, limit = (self.n_samples - 1) / cfg.sample_rate, self._run_limit()
        last_progress = time.monotonic()
        while source.poll() is None:
            spin_once(self.executor, 0.05)
            self.check_children("run")
            now = time.monotonic()
            if now - self.t_run > limit:
                raise ChildFailed(f"run: not finished after {limit:g} wall s")
            if self.progress and now - last_progress > 5.0 and self.daq_mode:
                last_progress = now
                self.log(f"  {now - self.t_run:.1f} wall s since the start gate")
            elif self.progress and now - last_progress > 5.0:
                last_progress = now
                t_sim = obs.sim_time()
                self.log(f"  t = {t_sim:.2f} / {sim_dur:g} s ({len(obs.response)} samples, "
                         f"{t_sim / (now - self.t_run):.2f} x real time)")
        if self.bridge_mode and not self.daq_mode:
            wait_bridge_end(self)
        spin_for(self.executor, 0.5)  # the last reliable messages
        self.check_children("end")
        if source.poll() != 0:
            self.failures.append(f"{source.name} exited with code {source.poll()}:\n{source.tail()}")

    def _channel_map_refused(self) -> bool:
        """DAQ mode, before anything starts: the channel map against the design's model (a failed ``channel_map``
        check refuses the run)."""
        check, _cmap = channel_map_check(self.cfg.channel_map, self.design.model)
        if check.ok:
            return False
        self.pretest = {"checks": [check.to_dict()], "refused": f"pre-test check channel_map failed: {check.reason}",
                        "end_reason": "refused", "tare": {}, "noise_floor": {}}
        self.log(self.pretest["refused"])
        return True

    def _steps(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if self.daq_mode and self._channel_map_refused():
            return
        clean_stale_shm(os.environ)  # Fast DDS's zombie shared memory, once, before any node of the run starts
        self.start_children()
        self.start_ros()
        deadline = time.monotonic() + self.cfg.startup_timeout
        self.refuse_other_testbed(deadline)
        self.configure_nodes(deadline)
        self.wait_graph(deadline)
        if self.children.design_node is not None:
            self.wait_design_node(deadline)
        spin_for(self.executor, 0.5)  # both sides of every endpoint match (discovery is not simultaneous)
        self.pin_hot_path(realtime=True)  # again: the threads the nodes started since
        if self.daq_mode:  # the checks and the tare first: armed only once they passed
            self._observer().open_gate()
            source = self.children.source
            assert source is not None  # start_children sets the plant's source child
            self.log(f"pre-test: checks for {self.cfg.check_s:g} s and tare for {self.cfg.tare_s:g} s at rest, "
                     "zero force (not armed before they pass)")
            if wait_pretest(self.executor, self._observer(), self.log, lambda: self.check_children("run"),
                            lambda: source.poll() is None, self._run_limit()):
                self._arm_when_told()
        elif self.cfg.arm == "auto":  # armed before the first sample
            self.arm()
            self._observer().open_gate()
        else:  # a dry run in shadow until the operator arms
            self._observer().open_gate()
            self._arm_when_told()
        self.follow_run()

    def _arm_when_told(self) -> None:
        """``arm: auto``: arm now; ``manual``: the controller in shadow until the operator's go, then arm (not when
        the plant ended the run first)."""
        source = self.children.source
        assert source is not None  # start_children sets the plant's source child
        if self.cfg.arm == "manual":
            self.log("arm manual: the sensors stream and the controller runs in shadow (zero force)")
            if not wait_operator(self.executor, self._observer(), self.log, lambda: self.check_children("run"),
                                 lambda: source.poll() is None):
                return
        self.arm()

    # -- stop ----------------------------------------------------------------------------------

    def stop_children(self) -> dict[str, int | None]:
        """Stop the children in reverse start order (hybrid-record last: it gets every message in flight)."""
        codes: dict[str, int | None] = {}
        for c in reversed(self.children.all):
            was_dead = c.poll() is not None
            if c is self.children.recorder and not was_dead and not self.interrupted and self.observer is not None:
                wait_recording(self)
            codes[c.name] = c.stop()
            if c.stopped_by_us and codes[c.name] not in (0, -signal.SIGINT):
                self.failures.append(f"{c.name} exited with code {codes[c.name]} after SIGINT:\n{c.tail()}")
            elif c is self.children.recorder and was_dead and not self.recorder_lost and codes[c.name] != 0:
                self.failures.append(f"hybrid_record exited with code {codes[c.name]}:\n{c.tail()}")
            if c is self.children.recorder and not self.recorder_lost and not self.interrupted:
                check_recording(self)
        return codes

    def stop_ros(self) -> None:
        """Shut the observer and rclpy down."""
        if self.executor is not None:
            self.executor.shutdown()
        if self.observer is not None:
            self.observer.destroy_node()
        if self.ros_started:
            rclpy.try_shutdown()

    # -- results -------------------------------------------------------------------------------

    def out_file(self, child: str, kind: str) -> Path:
        """Where ``child`` writes its ``summary`` (JSON) or ``record`` (npz), in the run's log directory."""
        return self.log_dir / (f"{child}.summary.json" if kind == "summary" else f"{child}.record.npz")

    @property
    def plant_source(self) -> str:
        """The node whose summary has the plant's counters: ``structure_sim``, ``fake_daq`` (it applies the force)
        or, in DAQ mode, ``testbed_bridge`` (the DAQ writes none)."""
        return NODE_BRIDGE if self.daq_mode else "fake_daq" if self.bridge_mode else NODE_SIM

    @property
    def record_source(self) -> str:
        """The node whose full-rate record the table is made of: ``structure_sim``, or with the bridge (bridge and
        DAQ mode) ``testbed_bridge``: the control PC's own record, as a real DAQ writes none (the fake DAQ's record
        is a cross-check in the tests)."""
        return NODE_BRIDGE if self.bridge_mode else NODE_SIM

    def facts(self) -> dict[str, Any]:
        """The plant's, the controller's and the run's facts (:func:`hybrid_testbed.run_results.collect_facts`)."""
        return run_results.collect_facts(self)

    def recorded(self) -> tsum.RecordedRun:
        """The hybrid run from the full-rate record (:func:`hybrid_testbed.run_results.recorded_run`)."""
        return run_results.recorded_run(self)

    def run(self) -> RunResult:
        """Start, run, stop; never raises for a failed child or a stop signal (see :class:`RunResult`)."""
        clear_stop()
        old = {sig: signal.signal(sig, request_stop) for sig in STOP_SIGNALS}
        codes: dict[str, int | None] = {}
        try:
            self._steps()
        except (KeyboardInterrupt, ExternalShutdownException) as exc:
            self.interrupted = True
            self.signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
            self.log("interrupted: stopping the nodes")
            self.disarm()
        except ChildFailed as exc:
            self.failures.append(str(exc))
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the clean-up short
                signal.signal(sig, signal.SIG_IGN)
            wall = time.monotonic() - (self.t_run or self.t_start)
            codes = self.stop_children()
            if self.cpu_latency is not None:
                self.cpu_latency.close()
            self.stop_ros()
            for sig, handler in old.items():
                signal.signal(sig, handler)
        recording = self.cfg.record if self.children.recorder is not None and Path(self.cfg.record).is_file() else ""
        facts = self.facts()
        return RunResult(self.recorded(), wall, codes, self.failures, self.interrupted, facts, recording,
                         self.signum, self.affinity.to_dict(), self.t_run is not None, self.pretest)


def run_testbed(cfg: TestbedConfig, design_path: Path, design: Design, n_samples: int, env: dict[str, str],
                workdir: Path, log: Callable[[str], None] = print, use_design_node: str = "auto",
                progress: bool = True, design_pga: float = 0.0) -> RunResult:
    """Start the children, record the run, stop everything.  Catches Ctrl-C (``interrupted``).  ``design_pga``:
    the run's ground-motion PGA (model units; the controller's plausibility limits follow it)."""
    return TestbedRun(cfg, design_path, design, n_samples, env, workdir, log, use_design_node, progress,
                      design_pga).run()
