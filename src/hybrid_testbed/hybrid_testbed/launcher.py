"""``hybrid-testbed``: run an earthquake on the ROS 2 node suite and compare uncontrolled / passive / hybrid.

From a testbed config (built-in ``lu-skelton-5story`` (default) or ``lab-5story-si``, or a YAML path) it

1. computes the design with the design engine as a library (cached under ``$XDG_CACHE_HOME/hybrid-testbed``) or
   loads a design file;
2. starts the nodes as child processes through their console scripts -- ``hybrid-design-node`` (when installed),
   the plant, ``active-controller`` and, with ``--record FILE.mcap``, ``hybrid-record`` -- with the caller's
   environment plus ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (``--discovery-range SUBNET`` for a real testbed);
3. waits with the graph API until every node, publisher and subscription of docs/topic_contract.md is there (in
   the testbed's namespace, ``--namespace NS``) and the design node's latched push status reports its pushes
   accepted, then opens the start gate (the plant waits for the launcher's ``structure/sensors`` subscription);
4. follows the run until the plant ends the record (``exit_on_end``), with the plant on one core and the controller
   on another (``--cpu-affinity``, default where there are at least 2 cores);
5. stops the children (SIGINT, wait, SIGKILL after a timeout) and prints the summary table: peak/RMS drift, peak
   absolute acceleration, peak/RMS actuator force for the bare building and the passive-only design (both offline,
   :mod:`hybrid_testbed.testbed_summary`) and the hybrid run from the plant's own full-rate record (the sim's or the
   fake DAQ's ``record_file``; with missing data: no metrics, how much is missing, exit 4), the ``predicted`` row
   (the design model driven by that record's ground acceleration and applied forces, with its drift NRMSE per
   story, :mod:`hybrid_testbed.prediction`) and one line of real-time accounting (``run.realtime``: the plant's
   summary file and the controller's latency and CPU).

The plant (``--plant``, config key ``plant``; the environment variable ``HYBRID_TESTBED_PLANT`` overrides the
config, ``--plant`` overrides both):

* ``sim`` (default): ``structure-sim`` (node ``structure_sim``); the design node pushes ``p`` to it.
* ``bridge``: ``fake-daq`` (a simulated building behind the UDP DAQ protocol of docs/daq_protocol.md, same model,
  design ``p``, ground motion, sample rate and duration as the sim would use; ``--lockstep`` when the run is
  lock-step) and ``testbed-bridge`` (node ``testbed_bridge``) pointing at it over loopback UDP ports chosen free.
  There is no ``/structure_sim`` node: the fake DAQ takes ``p`` from the design file at start and the design node
  runs with ``push_to_sim:=''`` (it pushes K only).  The record ends when the fake DAQ exits (``--exit-on-end``).
  The hybrid row comes from the bridge's own record (``logs/testbed_bridge.record.npz``, the control PC's, as in DAQ
  mode: a real DAQ writes none; its accelerometers read at ``t_k``, with the force held before that sample's command
  acts, docs/daq_protocol.md); the fake DAQ's record (``logs/fake_daq.record.npz``) stays as the tests'
  cross-check.  Free-running, ``run.realtime`` is the bridge's accounting (with ``host_late`` and ``daq_late``);
  lock-step, the fake DAQ's (it waits for every answer).

* ``daq``: ``hybrid-control-host --plant bridge`` against a DAQ the launcher does not start, known by its address
  (``--daq-host``, ``--daq-port``, ``--listen-host``, ``--listen-port``, ``--channel-map``, ``--allow-remote``; config
  keys of the same names, docs/config.md "DAQ mode").  The channel map is checked against the design's model
  first; the bridge then runs the pre-test checks and the tare at rest (zero force) before the controller gets a
  sample (:mod:`structure_sim.daq_session`), publishing its phase (latched ``testbed_bridge/pretest``); the launcher
  arms only once it says they passed (``--arm auto``: then; ``manual``: the operator's go is asked for then, and
  refused before).  A failed check refuses to arm (exit 5, the ``--json`` summary's ``checks`` and ``refused``).
  The run ends when the DAQ is silent for ``--daq-end-gap`` (one zero-force frame) or after ``--duration`` s of
  run phase (ramped out over ``disarm_ramp_s`` first, on the frames that follow).
  The table, the measured ground motion and ``run.realtime`` (``host_late``, ``daq_late``) come from the bridge's
  own record (``logs/testbed_bridge.record.npz``).

``--record FILE.mcap`` (config key ``record``): ``hybrid-record`` writes the run's contract topics (the five of
docs/topic_contract.md plus ``/actuators/tendon_tension``) to a crash-safe MCAP file; the run starts only once its
subscriptions are matched (the plant also waits for its ``/structure/sensors`` subscription), and it is stopped
last, with SIGINT, so that it finishes the file.  The path is printed at the end (and is ``run.recording`` in the
JSON summary).

Exit codes (:class:`hybrid_common.errors.ExitCode`): 0 run complete; 1 a child failed; 2 invalid config or
arguments; 3 ``gamma1`` infeasible (or, passive mode, control is required); 4 design failure, or the plant's record
of the run is incomplete (the table says how much is missing); 5 a pre-test check refused a DAQ-mode run;
130 interrupted by SIGINT (Ctrl-C), 143 by SIGTERM or SIGHUP, once everything is cleaned up (the message says so).

The parts: :mod:`.testbed_config` (configs and overrides), :mod:`.testbed_design` (the design engine as a library,
cached), :mod:`.children` (node processes), :mod:`.graph` (the observer node, graph readiness, signals),
:mod:`.run` (one run), :mod:`.facts` (what the children wrote), :mod:`.prediction` (the predicted row),
:mod:`.report` (summary and table) and
:mod:`.cli` (the command line).  This module is the console script's entry and re-exports the public names.
"""

from __future__ import annotations

import sys

from .children import Child, ChildFailed, child_env, fake_daq_argv, free_udp_ports
from .cli import build_parser, main
from .testbed_config import (
    DEFAULT_CONFIG,
    PLANTS,
    ConfigError,
    TestbedConfig,
    apply_overrides,
    builtin_configs,
    load_config,
    validate_config,
)

__all__ = ["DEFAULT_CONFIG", "PLANTS", "Child", "ChildFailed", "ConfigError", "TestbedConfig", "apply_overrides",
           "build_parser", "builtin_configs", "child_env", "fake_daq_argv", "free_udp_ports", "load_config", "main",
           "validate_config"]

if __name__ == "__main__":
    sys.exit(main())
